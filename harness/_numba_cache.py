"""Points numba's on-disk cache at folders keyed by the sources each compiled function can contain.

numba invalidates a cached function only when *its own* file changes, not when a function
it calls (a law kernel inside the dispatch, a helper of another module inlined into a loop)
does: a stale kernel would run silently. Here every cached function of the harness's own
files is stored under a folder named by the hash of its file's *source closure*: the file
and every harness module it imports, transitively (``closure_sha256``). A compiled loop
reaches a plant's or a law's kernels only through their tags (``el_harness._tags``), whose
type names carry the hash of that plant's or law's own closure. So an edit of one law
recompiles the loops of the pairs with that law and nothing else; an edit of a module the
loops import (closedloop, the bundles, capi) recompiles every loop; no edit leaves a stale
kernel. Functions cached from files outside the harness (a plug-in's own kernels) stay keyed
on all of the harness's sources, as they can call any of it.

Imported first by each package, before numba is.

``sources_sha256`` is the hash of all of the harness's sources, and the one place that says
which files they are: a resumed sweep keys its rows on it (``el_harness.sweep.spec.run_key``),
so a file that can change a run's result can never leave a stale row behind.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import sys
import tempfile
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]
_SOURCES = (("models", ("*.py", "*.xml")), ("controllers", ("*.py",)), ("harness", ("*.py",)))
"""Folder and file patterns of the sources; the models' MJCF is there because the plant (and
its analytic twin's parameters) is read from it, so an edit of it changes results."""
_PACKAGES = {"harness": "el_harness", "models": "el_harness.models", "controllers": "el_harness.controllers"}
"""Each source folder's import name (pyproject.toml's package-dir)."""


@functools.cache
def snapshot() -> dict[Path, bytes]:
    """Every source file of ``_SOURCES`` (relative path -> bytes), read once per process, when
    the package is first imported: the code this process runs, even if the files are edited
    while it runs."""
    files = {}
    for pkg, patterns in _SOURCES:
        # recursive: a kernel in a subpackage left out of the key would run stale
        paths = sorted({p for pattern in patterns for p in (_ROOT / pkg).rglob(pattern)
                        if "__pycache__" not in p.parts})
        for path in paths:
            files[path.relative_to(_ROOT)] = path.read_bytes()
    return files


@functools.cache
def sources_sha256() -> str:
    """SHA-256 (hex) of the harness's sources: every file of ``_SOURCES``, names and bytes."""
    h = hashlib.sha256()
    for rel, data in snapshot().items():
        h.update(rel.as_posix().encode())
        h.update(data)
    return h.hexdigest()


def _module_name(rel: Path) -> str | None:
    """The import name of a source file (relative to the repository root); None for MJCF."""
    if rel.suffix != ".py":
        return None
    parts = [_PACKAGES[rel.parts[0]], *rel.parts[1:-1]]
    if rel.stem != "__init__":
        parts.append(rel.stem)
    return ".".join(parts)


@functools.cache
def modules() -> dict[str, Path]:
    """Import name -> relative path of every Python source file."""
    return {name: rel for rel in snapshot() if (name := _module_name(rel)) is not None}


def module_of_file(path) -> str | None:
    """The import name of a harness source file at ``path``, or None for any other file."""
    try:
        rel = Path(path).resolve().relative_to(_ROOT)
    except ValueError:
        return None
    return _module_name(rel) if rel in snapshot() else None


_IMPORT = re.compile(r"^[ \t]*(?:from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#]*)|import[ \t]+([^\n#]*))",
                     re.MULTILINE)


def _imports(name: str, text: str) -> set[str]:
    """The harness modules a source file names in its import statements, anywhere in the file
    (a superset of what its compiled functions can reach: those read module globals only)."""
    known = modules()
    package = name if known[name].stem == "__init__" else name.rpartition(".")[0]
    found = set()
    text = text.replace("\\\n", " ")  # continuation lines
    for m in _IMPORT.finditer(text):
        source, names, plain = m.groups()
        if plain is not None:
            for item in plain.split(","):
                parts = item.split()[0].split(".") if item.split() else []
                found.update(".".join(parts[:k]) for k in range(1, len(parts) + 1))
            continue
        dots = len(source) - len(source.lstrip("."))
        base = source[dots:]
        if dots:
            anchor = package.split(".")[: len(package.split(".")) - (dots - 1)]
            base = ".".join(anchor + ([base] if base else []))
        found.add(base)
        for item in re.sub(r"#[^\n]*", "", names).strip("()").split(","):
            if item.split():
                found.add(f"{base}.{item.split()[0]}")
    return {f for f in found if f in known and f != name}


@functools.cache
def closure(name: str) -> tuple[str, ...]:
    """``name`` and every harness module it imports, transitively (sorted import names)."""
    files, mods = snapshot(), modules()
    seen, todo = {name}, [name]
    while todo:
        current = todo.pop()
        for dep in _imports(current, files[mods[current]].decode("utf-8", "replace")):
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return tuple(sorted(seen))


@functools.cache
def closure_sha256(name: str) -> str:
    """SHA-256 (hex) of the source closure of harness module ``name`` (``closure``): names and
    bytes of its files, and of each MJCF file a model module among them names (a module may
    read constants from its MJCF at import, and a compiled kernel freezes module globals)."""
    files, mods = snapshot(), modules()
    if name not in mods:
        return sources_sha256()  # not one of the source files (a module made at run time): all of them
    h = hashlib.sha256()
    for mod in closure(name):
        rel = mods[mod]
        h.update(rel.as_posix().encode())
        h.update(files[rel])
        if rel.parts[0] == "models":
            for xml in sorted(r for r in files if r.suffix == ".xml" and r.name.encode() in files[rel]):
                h.update(xml.as_posix().encode())
                h.update(files[xml])
    return h.hexdigest()


def _cache_subfolder(py_file: str) -> str:
    """The folder, under numba's cache folder, of the functions cached from ``py_file``."""
    name = module_of_file(py_file)
    if name is None:
        return f"ext-{sources_sha256()[:16]}"  # a plug-in's own kernels, which can call any harness code
    return f"src-{closure_sha256(name)[:16]}"


def __getattr__(name: str):
    # The locator class subclasses numba's, so it is made when numba asks for it (by the name
    # in NUMBA_CACHE_LOCATOR_CLASSES), not when the harness is imported.
    if name != "SourceClosureLocator":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from numba.core import caching, config

    class SourceClosureLocator(caching.UserProvidedCacheLocator):
        """numba's user-folder locator, one level down: ``<cache>/<_cache_subfolder>/...``."""

        def __init__(self, py_func, py_file):
            super().__init__(py_func, py_file)
            self._cache_path = os.path.join(config.CACHE_DIR, _cache_subfolder(py_file),
                                            self.get_suitable_cache_subpath(py_file))

    globals()[name] = SourceClosureLocator
    return SourceClosureLocator


_LOCATORS = ",".join([f"{__name__}.SourceClosureLocator", "UserProvidedCacheLocator", "InTreeCacheLocator",
                      "UserWideCacheLocator", "IPythonCacheLocator", "ZipCacheLocator"])
"""numba's locator list with this module's first (the others are numba's defaults, for a
cache folder that is unset or unwritable)."""


def _writable(path: Path) -> str | None:
    """None if ``path`` is (or could be made) a folder numba can write into; else why not."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        return e.strerror or str(e)
    return None


def configure() -> None:
    """Chooses numba's cache folder (``NUMBA_CACHE_DIR``, else under ``XDG_CACHE_HOME``; a
    temporary one when that is not writable) and puts this module's locator first."""
    sources_sha256()  # now, at the first import: the code this process runs
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen is None:
        chosen = str(Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "el-harness" / "numba")
    why = _writable(Path(chosen))
    if why is not None:
        # numba would fail at the first cached kernel ("no locator available"), a traceback
        # from deep inside the import; a private temporary folder keeps the harness working.
        fallback = Path(tempfile.gettempdir()) / f"el-harness-numba-{os.getuid()}"
        _writable(fallback)  # made now; if even that fails, numba's own error is all that is left
        sys.stderr.write(f"harness: note: numba's cache folder {chosen} is not writable ({why}); compiling into "
                         f"{fallback} instead (set XDG_CACHE_HOME or NUMBA_CACHE_DIR to choose)\n")
        chosen = str(fallback)
    os.environ["NUMBA_CACHE_DIR"] = chosen  # also for worker processes, which inherit it
    theirs = os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES", "")
    locators = _LOCATORS if not theirs else f"{__name__}.SourceClosureLocator,{theirs}"
    if not theirs.startswith(f"{__name__}.SourceClosureLocator"):
        os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = locators
    if "numba" in sys.modules:
        # numba read its configuration when it was imported, before this: a script that imports
        # numba first would have every kernel decorated from now on cache beside its source
        # (``__pycache__``), keyed on that one file's stamp (stale kernels, and entries of a
        # former layout that no longer import), and without this module's locator. The
        # compiler rereads the environment only when it compiles, after the decorations chose
        # their cache folders.
        from numba.core import config

        config.CACHE_DIR = chosen
        config.CACHE_LOCATOR_CLASSES = os.environ["NUMBA_CACHE_LOCATOR_CLASSES"]


configure()
