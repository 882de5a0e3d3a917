"""A sweep's results table: one row per run, appended as runs finish, read back to resume.

``OUT/results.jsonl`` is appended and flushed row by row while the sweep runs, so an
interrupted or killed sweep keeps every finished run; a rerun skips the rows that are
final (``final``: not interrupted and not lost with a worker) and appends the rest. At the
end the sweep rewrites it (one row per run, last row of a run wins, in run order) and
writes the same table as ``OUT/results.csv``.

Columns: ``index``, ``key`` (hash of the run's resolved overrides), one column per varied
parameter (its dotted key), ``status`` (completed | diverged | boundary | interrupted |
error), ``message``, ``t_end`` [s], ``steps``, ``wall_time`` [s], ``log`` (the run's MCAP)
and the collected metrics, a list flattened to one column per output (``max_abs_error[0]``).
JSON lines also carry ``final``. CSV cells: floats as ``repr``, None empty, lists as JSON.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

FIXED_COLUMNS = ("index", "key", "status", "message", "t_end", "steps", "wall_time", "log")
STATUSES = ("completed", "diverged", "boundary", "interrupted", "error")


def flatten_metrics(metrics: dict, collect) -> dict:
    """Collected metrics as table columns: nested names dotted, lists one column per entry."""
    out = {}
    for name in collect:
        value = metrics
        for part in name.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        if isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                out[f"{name}[{i}]"] = _plain(v)
        else:
            out[name] = _plain(value)
    return out


def _plain(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else v
    if hasattr(v, "item"):
        return v.item()
    return v


class Appender:
    """Appends rows to ``results.jsonl``, one flushed line each (a crash loses no finished row)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        torn = False
        if self.path.is_file() and self.path.stat().st_size:
            with open(self.path, "rb") as fh:
                fh.seek(-1, os.SEEK_END)
                torn = fh.read(1) != b"\n"
        self._fh = open(self.path, "a", encoding="utf-8")
        if torn:  # a line cut by a kill: end it, so the next row starts a line of its own
            self._fh.write("\n")

    def write(self, row: dict) -> None:
        self._fh.write(json.dumps(row, allow_nan=True) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def read_rows(path: Path) -> dict[str, dict]:
    """key -> the last row of each run in a ``results.jsonl`` (a torn last line is skipped)."""
    rows: dict[str, dict] = {}
    path = Path(path)
    if not path.is_file():
        return rows
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line torn by a kill; its run is run again
            if isinstance(row, dict) and "key" in row:
                rows[row["key"]] = row
    return rows


def columns(rows: list[dict], param_keys) -> list[str]:
    """Table columns: fixed ones, the varied parameters, then every metric column in first-seen order."""
    cols = ["index", "key", *param_keys, *FIXED_COLUMNS[2:]]
    seen = set(cols) | {"final"}
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    return cols


def write_tables(out: Path, rows: list[dict], param_keys) -> tuple[Path, Path]:
    """Rewrites ``results.jsonl`` and writes ``results.csv`` (atomically: temporary file, rename)."""
    out = Path(out)
    rows = sorted(rows, key=lambda r: r["index"])
    cols = columns(rows, param_keys)
    jsonl, csv_path = out / "results.jsonl", out / "results.csv"
    tmp = jsonl.with_name(jsonl.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        for row in rows:
            fh.write(json.dumps({**{c: row.get(c) for c in cols}, "final": row.get("final", True)}) + "\n")
    os.replace(tmp, jsonl)
    tmp = csv_path.with_name(csv_path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for row in rows:
            w.writerow([_cell(row.get(c)) for c in cols])
    os.replace(tmp, csv_path)
    return csv_path, jsonl


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def read_csv(path: Path) -> list[dict]:
    """The CSV table back as dicts of strings (tests, quick looks)."""
    with open(path, encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))
