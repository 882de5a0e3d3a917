"""A sweep's results table: one row per run, appended as runs finish, read back to resume.

``OUT/results.jsonl`` is appended and flushed row by row while the sweep runs, so an
interrupted or killed sweep keeps every finished run; at the end the sweep rewrites it (one
row per run, last row of a run wins, in run order) and writes the same table as
``OUT/results.csv``.

Resume. A row is reused only when its ``key`` is a current run's key (``SweepSpec.run_key``:
the run's resolved scenario, backend and the harness's sources, so an edited base scenario or
harness reruns it), it is final (``final``: not interrupted and not lost with a worker) and its
log still exists; it then takes the current run's ``index`` (a grid value inserted before it
moves it). Every other run is run again.

Identity. ``OUT/sweep.json`` (the manifest, written before the first row) records the table's
columns: the varied parameters and the collected metrics. A sweep whose columns differ is a
different table: it is refused in one line (``InputError``, naming what differs), before
anything in OUT is touched, rather than mixed with rows that lack its columns or carry others.
A ``results.jsonl`` with rows and no manifest (written before rows were keyed this way) is
refused the same way. Rows of the same table whose key no longer matches any current run (a
superseded configuration: the base scenario, ``[set]``, a grid or the code changed) are never
dropped: they are appended to ``OUT/superseded.jsonl`` (each with ``superseded_at``, UTC)
before the table is rewritten without them, and the sweep's summary counts them. Their logs stay
in ``OUT/logs/``.

Columns: ``index``, ``key`` (see above), one column per varied parameter (its dotted key),
``status`` (completed | diverged | boundary | interrupted | error), ``message``, ``t_end`` [s],
``steps``, ``wall_time`` [s], ``log`` (the run's MCAP) and the collected metrics, a list
flattened to one column per output (``max_abs_error[0]``). JSON lines also carry ``final``.
CSV cells: floats as ``repr``, None empty, lists as JSON.
"""

from __future__ import annotations

import csv
import datetime
import json
import math
import os
from pathlib import Path

from harness.errors import InputError

MANIFEST = "sweep.json"
SUPERSEDED = "superseded.jsonl"
MANIFEST_FORMAT = 1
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

    def sync(self) -> None:
        """Forces the rows to disk (before a step that relies on them, such as dropping them elsewhere)."""
        self._fh.flush()
        os.fsync(self._fh.fileno())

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


def _names(keys) -> str:
    return "[" + ", ".join(sorted(keys)) + "]"


def check_identity(out: Path, param_keys, collect) -> dict | None:
    """Checks that ``out`` holds no other sweep table; reads only.

    Returns:
      The manifest found (None: ``out`` holds no row of any table yet).

    Raises:
      InputError: one line naming what differs (columns, a missing or unreadable manifest).
    """
    out = Path(out)
    path = out / MANIFEST
    if not (read_rows(out / "results.jsonl") or read_rows(out / SUPERSEDED)):
        return None  # no row of any table (a sweep stopped before its first row): nothing to mix with
    if not path.exists():
        raise InputError(f"{out} holds sweep rows but no {MANIFEST} beside them (written by an older harness, whose "
                         "rows are not keyed on the resolved scenario and sources): they cannot be matched "
                         "to this sweep's runs; use another --out")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
            raise ValueError(f"not format {MANIFEST_FORMAT}")
        old_params, old_collect = list(manifest["params"]), list(manifest["collect"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path} is not a sweep manifest ({' '.join(str(exc).split())}); use another --out") from None
    hint = "use another --out (rows of different tables are never mixed)"
    if set(old_params) != set(param_keys):
        raise InputError(f"{out} holds a sweep table varying {_names(old_params)}; this sweep varies "
                         f"{_names(param_keys)}: {hint}")
    if set(old_collect) != set(collect):
        raise InputError(f"{out} holds a sweep table collecting {_names(old_collect)}; this sweep collects "
                         f"{_names(collect)}: {hint}")
    return manifest


def write_manifest(out: Path, param_keys, collect, **info) -> Path:
    """Records the table's identity (its columns) and, for people, what produced it (``info``)."""
    path = Path(out) / MANIFEST
    data = {"format": MANIFEST_FORMAT, "params": list(param_keys), "collect": list(collect), **info}
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(data, indent=2, default=repr) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def supersede(out: Path, rows: list[dict]) -> Path:
    """Appends rows that no current run matches to ``OUT/superseded.jsonl``, on disk before it
    returns (the table is rewritten without them next)."""
    path = Path(out) / SUPERSEDED
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    with Appender(path) as sink:
        for row in rows:
            sink.write({**row, "superseded_at": now})
        sink.sync()
    return path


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
        fh.flush()
        os.fsync(fh.fileno())  # the rename replaces the only copy of the rows kept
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
