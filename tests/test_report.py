"""report.html as a reader sees it: no Markdown left raw, every image a file beside it that loads.

``html_problems`` is the check; ``tests/test_reproduce.py`` applies it to the real quick report.
Here it meets the report's own renderer on the strings that tripped the hand-written one
(``\\|e_i\\|`` in a table, marks inside ``<details>``), and a page it must reject.
"""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

from el_harness.reproduce import report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RAW = [
    (re.compile(r"\\[|*_`\[\]<>#\\-]"), "a Markdown backslash escape shown as text"),
    (re.compile(r"\*\*|__"), "bold markers shown as text"),
    (re.compile(r"`"), "a code backtick shown as text"),
    (re.compile(r"!?\[[^\]]*\]\([^)]*\)"), "a Markdown link or image shown as text"),
    (re.compile(r"^\s*\| .* \| .* \|\s*$|\|\s*-{3,}\s*\|", re.M), "a Markdown table row shown as text"),
    (re.compile(r"</?[a-zA-Z][a-zA-Z0-9]*(\s[^<>]*)?/?>"), "an HTML tag shown as text"),
    (re.compile(r"&(lt|gt|amp|quot|#\d+);"), "an entity escaped twice"),
]


class _Page(HTMLParser):
    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.text, self.images, self._skip = [], [], 0

    def handle_starttag(self, tag, attrs):
        if tag in ("style", "script"):
            self._skip += 1
        if tag == "img":
            self.images.append(dict(attrs).get("src", ""))
        if tag in ("p", "td", "th", "li", "h1", "h2", "h3", "summary", "details", "br", "tr"):
            self.text.append("\n")

    def handle_endtag(self, tag):
        if tag in ("style", "script"):
            self._skip -= 1

    def handle_data(self, data):
        if not self._skip:
            self.text.append(data)


def html_problems(page: str, folder: Path) -> list[str]:
    """What a reader of ``page`` (in ``folder``) would trip on: raw markup, images that do not load."""
    p = _Page()
    p.feed(page)
    text = "".join(p.text)
    out = []
    for pattern, what in RAW:
        for m in pattern.finditer(text):
            out.append(f"{what}: {text[max(0, m.start() - 30):m.end() + 30]!r}")
    for src in p.images:
        if not src or re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", src) or src.startswith(("/", "\\")):
            out.append(f"image not referenced relatively: {src[:60]!r}")
            continue
        f = folder / src
        if not f.is_file():
            out.append(f"image file missing: {src}")
        elif not f.read_bytes()[:8] == PNG_MAGIC:
            out.append(f"image is not a PNG: {src}")
    return out


TRICKY = """# Report

| claim | measured | values |
|---|---|---|
| P1 | <details><summary>✔</summary>final \\|e\\| 0.0142 vs rho_T 0.01; T_f=0.5: 3 &lt; 4</details> | max \\|e_i\\| ≥ ρ_T |

- **bold** and `code` and ρ_T, T_f, e_i, x_1 < 2 & 3 > 1

![Figure 2](fig.png)
"""


def test_the_renderer_leaves_nothing_raw(tmp_path):
    (tmp_path / "fig.png").write_bytes(PNG_MAGIC + b"\0" * 32)
    page = report.to_html(TRICKY)
    problems = html_problems(page, tmp_path)
    assert not problems, problems
    assert "<details><summary>✔</summary>" in page and "|e_i|" in page and 'src="fig.png"' in page


def test_the_check_finds_what_a_reader_would_trip_on(tmp_path):
    """Negative control: raw escapes, bold markers, a table row as text, a missing image, an
    absolute one, an embedded one: each is found."""
    bad = ("<html><body><p>max \\|e_i\\| and **bold**</p><p>| a | b |</p><p>&amp;lt;br&amp;gt;</p>"
           '<img src="missing.png"><img src="/abs/fig.png"><img src="data:image/png;base64,AAAA"></body></html>')
    problems = html_problems(bad, tmp_path)
    print("\n".join(problems))
    for what in ("backslash escape", "bold markers", "table row", "entity escaped twice", "image file missing",
                 "not referenced relatively"):
        assert any(what in p for p in problems), what
    assert sum("not referenced relatively" in p for p in problems) == 2


def test_table_headers_with_bars_stay_tables(tmp_path):
    """A header such as "max |e|" once split into extra columns and left the whole table raw."""
    md = "\n".join(report.markdown_table(["run", "max |e|", "peak |u|"], [["a", "1, 2", "|e_i|"]]))
    page = report.to_html(md)
    assert not html_problems(page, tmp_path)
    assert page.count("<th>") == 3 and page.count("<td>") == 3
