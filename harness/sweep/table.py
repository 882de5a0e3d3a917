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

Damage. What a previous invocation left is read strictly before anything runs: a
``results.jsonl`` or ``superseded.jsonl`` line that is not UTF-8, not a JSON object, or a row
without an integer ``index`` or a string ``key`` (in the table also a known ``status``), a
``results.csv`` that is not a sweep table, a manifest that does not parse, or a directory (any
other non-file) where one of these files belongs, is a one-line ``InputError`` naming the file and
line, and the damaged file is left as it is (the sweep would otherwise rewrite it without the
rows it could not read). One exception: a row cut short (a prefix of a JSON object, what a kill
during a write leaves) is skipped and its run run again.

Lock. A sweep holds ``OUT/.sweep.lock`` (``fcntl.flock``) for its whole life, so a second sweep
into the same OUT refuses in one line naming the holder (pid, host, start time, written into the
file) instead of running the same runs again. The kernel drops the lock when its holder dies
however it dies, so a crashed sweep leaves none behind; the holder removes the file on release.

Columns: ``index``, ``key`` (see above), one column per varied parameter (its dotted key),
``status`` (completed | diverged | boundary | interrupted | error), ``message``, ``t_end`` [s],
``steps``, ``wall_time_share`` [s], ``batch_size``, ``log`` (the run's MCAP) and the collected
metrics, a list flattened to one column per output (``max_abs_error[0]``). JSON lines also carry
``final``. CSV cells: floats as ``repr``, None empty, lists as JSON.

``wall_time_share`` is the run's share of the wall time spent stepping it: a run stepped alone
(``batch_size`` 1) has its own; the ``batch_size`` runs of one ``mujoco.batch`` are stepped
together, so each gets the batch's time divided by ``batch_size`` (equal for all of them, a
run that stopped early included); the batch's time is ``wall_time_share × batch_size``. It
covers the stepping loop only (not loading the plants or writing the table), but the first run
or batch a worker process steps also pays for numba loading the compiled loop from its cache,
so compare shares across a worker's later tasks. A collected ``wall_time`` metric (and
``steps_per_second``) is the same share. Empty for a run that produced no result.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import fcntl
import io
import json
import math
import os
import re
import socket
import stat
import sys
from pathlib import Path

from el_harness import safeout
from el_harness.errors import InputError
from el_harness.inputs import short
from el_harness.status import Status

MANIFEST = "sweep.json"
SUPERSEDED = "superseded.jsonl"
RESULTS_JSONL = "results.jsonl"
RESULTS_CSV = "results.csv"
LOCK = ".sweep.lock"
FILES = (MANIFEST, RESULTS_JSONL, RESULTS_CSV, SUPERSEDED)
"""What a sweep reads and rewrites in OUT: regular files when present."""
FOLDERS = ("logs", "plots")
MANIFEST_FORMAT = 1
FIXED_COLUMNS = ("index", "key", "status", "message", "t_end", "steps", "wall_time_share", "batch_size", "log")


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


DAMAGED = "a damaged table is never rewritten: repair or move the file, or use another --out"


def read_rows(path: Path, *, table: bool = True) -> dict[str, dict]:
    """key -> the last row of each run in a ``results.jsonl`` (``table``) or ``superseded.jsonl``.

    A row cut short by a kill (see ``is_torn``) is skipped: its run is run again.

    Raises:
      InputError: naming the file and line: not UTF-8, not a JSON object, a row without an
        integer ``index`` or a string ``key`` (in a table also: an unknown ``status``, a ``log``
        that is not a path, a ``final`` that is not true or false); the file is not read further.
    """
    rows: dict[str, dict] = {}
    path = Path(path)
    try:
        fh = open(path, "rb")
    except FileNotFoundError:
        return rows
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    with fh:
        for n, raw in enumerate(fh, 1):
            if not raw.strip():
                continue
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise InputError(f"{path}, line {n}: not UTF-8 text (byte {exc.start + 1} of the line); "
                                 f"{DAMAGED}") from None
            try:
                row = json.loads(text)
            except json.JSONDecodeError as exc:
                if is_torn(text):
                    continue  # a row torn by a kill; its run is run again
                raise InputError(f"{path}, line {n}: not a JSON row ({exc.msg}, column {exc.colno}); "
                                 f"{DAMAGED}") from None
            problem = _row_problem(row, table)
            if problem:
                raise InputError(f"{path}, line {n}: {problem}; {DAMAGED}")
            rows[row["key"]] = row
    return rows


def _row_problem(row, table: bool) -> str | None:
    if not isinstance(row, dict):
        return f"not a JSON object but {type(row).__name__}"
    for name, ok, want in (("index", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
                            "an integer >= 0"),
                           ("key", lambda v: isinstance(v, str) and v != "", "a non-empty string")):
        if name not in row:
            return f"a row without {name}"
        if not ok(row[name]):
            return f"{name} must be {want}, got {_short(row[name])}"
    if table:
        if row.get("status") not in tuple(Status):
            return f"status must be one of {', '.join(Status)}, got {_short(row.get('status'))}"
        if not (row.get("log") is None or isinstance(row["log"], str)):
            return f"log must be a path or null, got {_short(row['log'])}"
        if not isinstance(row.get("final", True), bool):
            return f"final must be true or false, got {_short(row['final'])}"
    return None


def _short(v) -> str:
    """A row's value in a damage message: as the table's JSON holds it, cut short."""
    return short(v, 40, lambda x: json.dumps(x, default=repr))


_PARTIAL_TOKEN = re.compile(r"[-+.\w]+$")


def is_torn(text: str) -> bool:
    """Whether ``text`` is a JSON object cut short: what a kill part-way through a row's write leaves
    (the appender ends such a line before the next row, so it may be anywhere in the file).

    Closed with the quote and brackets it lacks (a number, literal or escape cut in its middle
    dropped first, and a value or key supplied where one is due), it parses as an object. Text
    whose outer object closes is complete: if it did not parse it is damage, not a cut.
    """
    s = text.rstrip()
    if not s.startswith("{"):
        return False
    closers, in_str, esc_start, hex_left = [], False, -1, 0
    for i, ch in enumerate(s):
        if not in_str:
            if ch == '"':
                in_str = True
            elif ch in "{[":
                closers.append("}" if ch == "{" else "]")
            elif ch in "}]":
                if not closers or closers.pop() != ch or not closers:
                    return False
        elif esc_start >= 0:  # inside an escape: one character, or u and four hex digits
            hex_left = (4 if ch == "u" else 0) if i == esc_start + 1 else hex_left - 1
            if hex_left <= 0:
                esc_start = -1
        elif ch == "\\":
            esc_start = i
        elif ch == '"':
            in_str = False
    if in_str:
        if esc_start >= 0:
            s = s[:esc_start]  # an escape cut in its middle
        s += '"'
    elif m := _PARTIAL_TOKEN.search(s):
        s = s[:m.start()].rstrip()  # a number or literal, maybe cut: only ever where a value is due
        if not s.endswith((":", ",", "[")) or (s.endswith(",") and closers[-1] == "}"):
            return False
    tail = "".join(reversed(closers))
    for filler in ("", "null", ":null", '"":null'):
        try:
            if isinstance(json.loads(s + filler + tail), dict):
                return True
        except json.JSONDecodeError:
            pass
    return False


def _describe(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISLNK, "a symbolic link"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device")):
        if test(mode):
            return name
    return "not a regular file"


def check_files(out: Path) -> None:
    """Checks that what a sweep reads and rewrites in ``out`` is of the right kind, before anything runs.

    Raises:
      InputError: a table file that is not a regular file (a directory, a symbolic link: a rename
        would replace the link, not its file), ``logs`` or ``plots`` that is not a folder.
    """
    out = Path(out)
    for name in FILES:
        try:
            st = os.lstat(out / name)
        except FileNotFoundError:
            continue
        except OSError as exc:
            raise InputError(f"{out / name}: {exc.strerror or exc}") from None
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{out / name} is {_describe(st.st_mode)}, not a file: the sweep reads and rewrites "
                             "it; move it away or use another --out")
    for name in FOLDERS:
        p = out / name
        if os.path.lexists(p) and not p.is_dir():
            raise InputError(f"{p} exists and is not a folder (the sweep writes its {name} there); move it away "
                             "or use another --out")


def check_csv(path: Path) -> None:
    """Checks a ``results.csv`` left by a previous invocation (it is rewritten from ``results.jsonl``
    at the end: a damaged one is refused rather than replaced).

    Raises:
      InputError: naming the line: not UTF-8, no ``index`` and ``key`` columns, a row whose
        ``index`` is not an integer or whose ``key`` is empty, a row of another width.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputError(f"{path}, line {line}: not UTF-8 text; {DAMAGED}") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        if header is None:
            return
        if "index" not in header or "key" not in header:
            raise InputError(f"{path}, line 1: not a sweep table (no index and key columns); {DAMAGED}")
        i, k = header.index("index"), header.index("key")
        for row in reader:
            if not row:
                continue
            where = f"{path}, line {reader.line_num}"
            if len(row) != len(header):
                raise InputError(f"{where}: {len(row)} cells under {len(header)} columns; {DAMAGED}")
            if not re.fullmatch(r"\d+", row[i]) or not row[k]:
                raise InputError(f"{where}: index must be an integer and key non-empty, got "
                                 f"{_short(row[i])}, {_short(row[k])}; {DAMAGED}")
    except csv.Error as exc:
        raise InputError(f"{path}, line {reader.line_num}: not CSV ({exc}); {DAMAGED}") from None


def read_manifest(out: Path) -> dict | None:
    """``OUT/sweep.json`` (None: there is none).

    Raises:
      InputError: it does not parse as a manifest of this format (left as it is).
    """
    path = Path(out) / MANIFEST
    if not os.path.lexists(path):
        return None
    try:
        manifest = json.loads(path.read_bytes().decode("utf-8"))
        if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
            raise ValueError(f"not format {MANIFEST_FORMAT}")
        for k in ("params", "collect"):
            if not isinstance(manifest.get(k), list) or not all(isinstance(x, str) for x in manifest[k]):
                raise ValueError(f"{k} must be a list of names")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else " ".join(str(exc).split())
        raise InputError(f"{path} is not a sweep manifest ({why}); use another --out") from None
    return manifest


def _names(keys) -> str:
    return "[" + ", ".join(sorted(keys)) + "]"


def check_identity(out: Path, param_keys, collect) -> dict | None:
    """Checks that ``out`` holds no other sweep table, and nothing damaged; reads only.

    Returns:
      The manifest found (None: ``out`` holds no row of any table yet).

    Raises:
      InputError: one line naming what differs (columns, a missing or unreadable manifest) or
        what is damaged (``check_files``, ``read_rows``, ``check_csv``, ``read_manifest``).
    """
    out = Path(out)
    check_files(out)
    manifest = read_manifest(out)
    has_rows = bool(read_rows(out / RESULTS_JSONL)) | bool(read_rows(out / SUPERSEDED, table=False))
    check_csv(out / RESULTS_CSV)
    if not has_rows:
        return None  # no row of any table (a sweep stopped before its first row): nothing to mix with
    if manifest is None:
        raise InputError(f"{out} holds sweep rows but no {MANIFEST} beside them (written by an older harness, whose "
                         "rows are not keyed on the resolved scenario and sources): they cannot be matched "
                         "to this sweep's runs; use another --out")
    old_params, old_collect = manifest["params"], manifest["collect"]
    hint = "use another --out (rows of different tables are never mixed)"
    if set(old_params) != set(param_keys):
        raise InputError(f"{out} holds a sweep table varying {_names(old_params)}; this sweep varies "
                         f"{_names(param_keys)}: {hint}")
    if set(old_collect) != set(collect):
        raise InputError(f"{out} holds a sweep table collecting {_names(old_collect)}; this sweep collects "
                         f"{_names(collect)}: {hint}")
    return manifest


class OutLock:
    """``OUT/.sweep.lock`` held with ``fcntl.flock`` while a sweep uses OUT (see the module docstring).

    Releasing removes the file while still holding the lock; a sweep that opened the old file
    meanwhile finds, once it holds that file's lock, that the name no longer points to it, and
    tries again on the current one, so two sweeps never both believe they hold OUT.
    """

    def __init__(self, out: Path):
        self.path = Path(out) / LOCK
        self._fd = None

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()
        return False

    def acquire(self) -> None:
        """Raises InputError naming the holder when another sweep holds OUT."""
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise InputError(f"{self.path}: cannot create the sweep's lock: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder(fd)
                os.close(fd)
                raise InputError(f"{self.path.parent} is in use by another sweep ({holder}): wait for it to finish "
                                 "or use another --out") from None
            except OSError:
                os.close(fd)  # a file system without locks: nothing to hold, nothing to stop a second sweep
                with contextlib.suppress(OSError):
                    if os.path.getsize(self.path) == 0:
                        os.unlink(self.path)
                return
            try:
                here = os.stat(self.path)
                mine = os.fstat(fd)
                current = (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino)
            except FileNotFoundError:
                current = False
            if current:
                break
            os.close(fd)  # released and removed by its holder while we waited: lock the current file
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                "command": " ".join(sys.argv)}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)  # still held: see the class docstring
        os.close(self._fd)
        self._fd = None


def _holder(fd: int) -> str:
    """Who holds a lock, from what it wrote into the file."""
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode("utf-8"))
        return f"pid {info['pid']} on {info['host']}, started {info['started']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "its details not written yet"


def write_manifest(out: Path, param_keys, collect, **info) -> Path:
    """Records the table's identity (its columns) and, for people, what produced it (``info``)."""
    path = Path(out) / MANIFEST
    data = {"format": MANIFEST_FORMAT, "params": list(param_keys), "collect": list(collect), **info}
    text = json.dumps(data, indent=2, default=repr) + "\n"
    safeout.write_new(path, lambda fh: fh.write(text.encode()), force=True)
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
    """Rewrites ``results.jsonl`` and writes ``results.csv`` (each published whole: an exclusive
    temporary file beside it, fsynced, renamed over it; never over anything but a regular file)."""
    out = Path(out)
    rows = sorted(rows, key=lambda r: r["index"])
    cols = columns(rows, param_keys)
    jsonl, csv_path = out / RESULTS_JSONL, out / RESULTS_CSV

    def jsonl_rows(fh):
        for row in rows:
            fh.write((json.dumps({**{c: row.get(c) for c in cols}, "final": row.get("final", True)}) + "\n").encode())

    def csv_rows(fh):
        text = io.TextIOWrapper(fh, encoding="utf-8", newline="")
        w = csv.writer(text)
        w.writerow(cols)
        for row in rows:
            w.writerow([_cell(row.get(c)) for c in cols])
        text.flush()
        text.detach()

    safeout.write_new(jsonl, jsonl_rows, force=True)  # the rename replaces the only copy of the rows kept
    safeout.write_new(csv_path, csv_rows, force=True)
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
