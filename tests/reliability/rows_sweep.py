"""Reliability rows for sweeps (issue #14, second round): tables, resume and stop signals.

Each row generates seeded inputs of its class, not only the examples the issue names:

  sweep-tables   a finished sweep's OUT damaged at random (bytes that are not UTF-8, rows
                 without or with mistyped fields, JSON that is no row, rows cut short at the
                 end or in the middle, blank and repeated lines, a CSV that is no table, a
                 damaged manifest or superseded file, a directory, symlink or FIFO where a file
                 belongs): each is refused in one line (exit 2) naming the file (and line) with
                 OUT untouched, or resumed correctly (exactly the runs whose rows were lost run
                 again); never a traceback
  sweep-resume   a small sweep, then 1-2 seeded edits (base scenario value, [set], grid values
                 added, removed, replaced or reordered, logs deleted, collect list) and the same
                 sweep again: exactly the changed runs run, every other row is reused as it was,
                 indexes follow the grid, no row is lost (table or superseded.jsonl), a changed
                 collect list is refused with OUT untouched
  sweep-signals  SIGINT or SIGTERM at a random moment (start-up, mid-sweep, near the end), to
                 the sweep alone or its process group, sometimes twice: exit 130 / 143 (0 when
                 every run had its row), every finished run's row kept, no process of the sweep
                 left, and a rerun finishes the sweep
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import re
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

import procs  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _result(row: str, ok: bool, figure: str, **details) -> dict:
    return {"row": row, "ok": bool(ok), "figure": figure, **details}


SPEC = """
base = "base.toml"
duration = 0.005
log_rate_hz = 1000.0
collect = {collect}
plots = false
{set}
[params]
"controller.epsilon" = {eps}
"controller.kappa" = {kappa}
"""
COLLECT = ["max_abs_error", "peak_abs_u"]


def _spec_text(eps, kappa, collect=COLLECT, fixed: dict | None = None) -> str:
    s = "[set]\n" + "".join(f'"{k}" = {v!r}\n' for k, v in fixed.items()) if fixed else ""
    return SPEC.format(collect=json.dumps(collect), set=s, eps=json.dumps(eps), kappa=json.dumps(kappa))


def _write(folder: Path, text: str, base_text: str | None = None) -> Path:
    from el_harness.sim import scenario

    folder.mkdir(parents=True, exist_ok=True)
    base = folder / "base.toml"
    if base_text is not None or not base.exists():
        base.write_text(base_text or scenario.registered()["arm-nfctsm"].read_text())
    (folder / "s.toml").write_text(text)
    return folder / "s.toml"


def _snapshot(folder: Path) -> dict:
    """Every entry under ``folder``: kind, and bytes or link target (what "untouched" means)."""
    out = {}
    for dirpath, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(dirpath) / name
            st = os.lstat(p)
            if stat.S_ISREG(st.st_mode):
                body = p.read_bytes()
            elif stat.S_ISLNK(st.st_mode):
                body = os.readlink(p)
            else:
                body = None
            out[str(p.relative_to(folder))] = (stat.S_IFMT(st.st_mode), body)
    return out


def _cli(*args) -> tuple[int | str, str, str]:
    """``harness ARGS`` in this process; (exit code or "traceback: ...", stdout, stderr)."""
    from el_harness import cli

    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main([str(a) for a in args])
    except Exception as exc:  # noqa: BLE001 - what the row exists to catch
        return f"traceback: {type(exc).__name__}: {exc}", out.getvalue(), err.getvalue()
    return code, out.getvalue(), err.getvalue()


def _rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines() if line.strip()]


# --- sweep-tables ------------------------------------------------------------------------------------

EPS3 = [0.002, 0.01, 0.05]


def _damage(out: Path, rng: random.Random) -> tuple[str, dict]:
    """Damages a copy of a finished 3-run OUT; returns (kind, expectation): ``file`` and ``line``
    that a refusal must name, or ``rerun``: the indexes a correct resume runs again."""
    jl, cv = out / "results.jsonl", out / "results.csv"
    lines = jl.read_bytes().splitlines(keepends=True)
    k = rng.randrange(len(lines))

    def put(i, data):
        lines[i] = data
        jl.write_bytes(b"".join(lines))

    def replace_kind(path: Path):
        kind = rng.choice(["directory", "symlink", "fifo"])
        body = path.read_bytes() if path.is_file() else b""
        path.unlink() if path.is_file() else shutil.rmtree(path)
        if kind == "directory":
            path.mkdir()
        elif kind == "symlink":
            (out.parent / f"elsewhere-{path.name}").write_bytes(body)
            path.symlink_to(out.parent / f"elsewhere-{path.name}")
        else:
            os.mkfifo(path)
        return kind

    kinds = ["jsonl-byte", "jsonl-drop-field", "jsonl-bad-type", "jsonl-not-object", "jsonl-not-json",
             "jsonl-torn-tail", "jsonl-torn-middle", "jsonl-blank-repeat", "jsonl-kind", "csv-byte", "csv-header",
             "csv-index", "csv-width", "csv-fewer-rows", "csv-kind", "manifest-byte", "manifest-cut",
             "manifest-format", "manifest-kind", "superseded-byte", "superseded-no-key", "folder-kind", "control"]
    kind = rng.choice(kinds)
    row = json.loads(lines[k])
    if kind == "jsonl-byte":
        body = lines[k][:-1]
        pos = rng.randrange(len(body))
        put(k, body[:pos] + bytes([rng.randrange(0x80, 0x100)]) + body[pos + 1:] + b"\n")
        return kind, {"file": "results.jsonl", "line": k + 1, "words": "not UTF-8"}
    if kind == "jsonl-drop-field":
        field = rng.choice(["index", "key", "status"])
        del row[field]
        put(k, (json.dumps(row) + "\n").encode())
        return kind, {"file": "results.jsonl", "line": k + 1, "words": field}
    if kind == "jsonl-bad-type":
        field, value = rng.choice([("index", "0"), ("index", 1.5), ("index", -1), ("index", True), ("index", None),
                                   ("key", 7), ("key", None), ("key", ""), ("key", ["a"]), ("status", "done"),
                                   ("status", None), ("log", 5), ("log", ["x"]), ("final", "yes"), ("final", 1)])
        row[field] = value
        put(k, (json.dumps(row) + "\n").encode())
        return kind, {"file": "results.jsonl", "line": k + 1, "words": field}
    if kind == "jsonl-not-object":
        put(k, rng.choice([b"[1, 2]\n", b'"row"\n', b"42\n", b"null\n", b"true\n"]))
        return kind, {"file": "results.jsonl", "line": k + 1, "words": "not a JSON object"}
    if kind == "jsonl-not-json":
        body = lines[k][:-1]
        put(k, rng.choice([b"}{\n", b"index,key\n", body + b" trailing\n", body.replace(b", ", b",, ", 1) + b"\n",
                           b"{'index': 0}\n"]))
        return kind, {"file": "results.jsonl", "line": k + 1, "words": "not a JSON row"}
    if kind == "jsonl-torn-tail":  # a kill during the last row's write
        body = lines[-1][:-1]
        lines[-1] = body[:rng.randrange(1, len(body))]
        jl.write_bytes(b"".join(lines))
        return kind, {"rerun": {len(lines) - 1}}
    if kind == "jsonl-torn-middle":  # killed twice: the next appender ended the torn line
        k = rng.randrange(len(lines) - 1)
        body = lines[k][:-1]
        put(k, body[:rng.randrange(1, len(body))] + b"\n")
        return kind, {"rerun": {k}}
    if kind == "jsonl-blank-repeat":
        lines.insert(rng.randrange(len(lines) + 1), rng.choice([b"\n", b"   \n", b"\t\n"]))
        lines.insert(rng.randrange(len(lines) + 1), lines[k] if lines[k].strip() else lines[0])
        jl.write_bytes(b"".join(lines))
        return kind, {"rerun": set()}
    if kind == "jsonl-kind":
        what = replace_kind(jl)
        return f"{kind}-{what}", {"file": "results.jsonl", "line": None, "words": "not a file"}
    csv_lines = cv.read_bytes().splitlines(keepends=True)
    c = rng.randrange(len(csv_lines))
    if kind == "csv-byte":
        body = csv_lines[c][:-1]
        pos = rng.randrange(len(body))
        csv_lines[c] = body[:pos] + bytes([rng.randrange(0x80, 0x100)]) + body[pos + 1:] + b"\n"
        cv.write_bytes(b"".join(csv_lines))
        return kind, {"file": "results.csv", "line": c + 1, "words": "not UTF-8"}
    if kind == "csv-header":
        col = rng.choice(["index", "key"])
        csv_lines[0] = csv_lines[0].replace(col.encode(), b"renamed", 1)
        cv.write_bytes(b"".join(csv_lines))
        return kind, {"file": "results.csv", "line": 1, "words": "not a sweep table"}
    if kind == "csv-index":
        c = rng.randrange(1, len(csv_lines))
        csv_lines[c] = rng.choice([b"x", b"-1", b"1.5", b""]) + csv_lines[c][csv_lines[c].index(b","):]
        cv.write_bytes(b"".join(csv_lines))
        return kind, {"file": "results.csv", "line": c + 1, "words": "index must be an integer"}
    if kind == "csv-width":
        c = rng.randrange(1, len(csv_lines))
        cells = csv_lines[c].rstrip(b"\r\n").split(b",")
        cells = cells[:-1] if rng.random() < 0.5 else cells + [b"extra"]
        csv_lines[c] = b",".join(cells) + b"\r\n"
        cv.write_bytes(b"".join(csv_lines))
        return kind, {"file": "results.csv", "line": c + 1, "words": "cells under"}
    if kind == "csv-fewer-rows":  # the CSV is rewritten from results.jsonl: fewer rows lose nothing
        cv.write_bytes(b"".join(csv_lines[:rng.randrange(1, len(csv_lines))]))
        return kind, {"rerun": set()}
    if kind == "csv-kind":
        what = replace_kind(cv)
        return f"{kind}-{what}", {"file": "results.csv", "line": None, "words": "not a file"}
    mf = out / "sweep.json"
    if kind == "manifest-byte":
        body = bytearray(mf.read_bytes())
        body[rng.randrange(len(body))] = rng.randrange(0x80, 0x100)
        mf.write_bytes(bytes(body))
        return kind, {"file": "sweep.json", "line": None, "words": "not a sweep manifest"}
    if kind == "manifest-cut":
        body = mf.read_bytes()
        mf.write_bytes(body[:rng.randrange(0, len(body) - 2)])
        return kind, {"file": "sweep.json", "line": None, "words": "not a sweep manifest"}
    if kind == "manifest-format":
        m = json.loads(mf.read_text())
        m[rng.choice(["format", "params", "collect"])] = rng.choice([99, "x", None, [1]])
        mf.write_text(json.dumps(m))
        return kind, {"file": "sweep.json", "line": None, "words": "not a sweep manifest"}
    if kind == "manifest-kind":
        what = replace_kind(mf)
        return f"{kind}-{what}", {"file": "sweep.json", "line": None, "words": "not a file"}
    sup = out / "superseded.jsonl"
    if kind == "superseded-byte":
        good = (json.dumps({**row, "superseded_at": "2026-01-01T00:00:00+00:00"}) + "\n").encode()
        n = rng.randrange(1, 3)
        bad = bytearray(good)
        bad[rng.randrange(len(good) - 1)] = rng.randrange(0x80, 0x100)
        sup.write_bytes(good * (n - 1) + bytes(bad))
        return kind, {"file": "superseded.jsonl", "line": n, "words": "not UTF-8"}
    if kind == "superseded-no-key":
        sup.write_bytes((json.dumps({"index": 0, "status": "completed"}) + "\n").encode())
        return kind, {"file": "superseded.jsonl", "line": 1, "words": "without key"}
    if kind == "folder-kind":
        name = rng.choice(["logs", "plots"])
        p = out / name
        if p.exists():
            shutil.rmtree(p)
        p.write_text("a file where a folder belongs")
        return f"{kind}-{name}", {"file": name, "line": None, "words": "not a folder"}
    return kind, {"rerun": set()}


def row_sweep_tables(workdir: Path, n: int = 200, seed: int = 0) -> dict:
    """Each trial: a copy of a finished 3-run sweep's OUT damaged one of 23 ways at a random
    place (``_damage``), then ``harness sweep`` into it. Expected from the damage alone: a
    refusal (exit 2, one line, the file and line named, OUT byte for byte as it was) or a resume
    that runs exactly the runs whose rows were lost and reuses the others as they were."""
    from el_harness.sweep import execute as sweep, spec as sweepspec

    workdir = Path(workdir) / "sweep-tables"
    shutil.rmtree(workdir, ignore_errors=True)
    spec_path = _write(workdir / "base", _spec_text(EPS3, [0.5]))
    sweep.run_sweep(sweepspec.load(spec_path), workdir / "base" / "out", workers=1)
    pristine = {r["index"]: r for r in _rows(workdir / "base" / "out")}
    rng = random.Random(seed)
    counts = {"refused": 0, "resumed": 0}
    kinds, failures = {}, []
    t0 = time.perf_counter()
    for i in range(n):
        trial = workdir / f"t{i}"
        out = trial / "out"
        shutil.copytree(workdir / "base" / "out", out, symlinks=True)
        kind, want = _damage(out, rng)
        kinds[kind] = kinds.get(kind, 0) + 1
        before = _snapshot(out)
        code, stdout, stderr = _cli("sweep", spec_path, "--out", out, "--workers", 1, "--json")
        rec = {"trial": i, "kind": kind, "want": {k: sorted(v) if isinstance(v, set) else v for k, v in want.items()},
               "exit": code, "stderr": stderr.strip()[-400:]}
        if "rerun" in want:
            ok = code == 0
            if ok:
                s = json.loads(stdout)
                rows = _rows(out)
                ok = (s["executed"] == len(want["rerun"]) and s["skipped"] == 3 - len(want["rerun"])
                      and [r["index"] for r in rows] == [0, 1, 2] and all(r["status"] == "completed" for r in rows)
                      and all(r["wall_time_share"] == pristine[r["index"]]["wall_time_share"]
                              for r in rows if r["index"] not in want["rerun"])
                      and all(Path(r["log"]).is_file() for r in rows))
                rec.update(executed=s["executed"], skipped=s["skipped"])
            counts["resumed"] += ok
        else:
            line = stderr.strip()
            named = f"{want['file']}, line {want['line']}" if want["line"] else want["file"]
            ok = (code == 2 and len(line.splitlines()) == 1 and line.startswith("harness: error: ")
                  and named in line and want["words"] in line and _snapshot(out) == before)
            counts["refused"] += ok
        if not ok:
            failures.append(rec)
        shutil.rmtree(trial, ignore_errors=True)
    figure = (f"{n} damaged OUTs (seed {seed}; {len(kinds)} kinds of damage at random places): {counts['refused']} "
              f"refused in one line naming the file and line with OUT untouched, {counts['resumed']} resumed running "
              f"exactly the runs whose rows were lost; {len(failures)} wrong, tracebacks "
              f"{sum(1 for f in failures if str(f['exit']).startswith('traceback'))} "
              f"({time.perf_counter() - t0:.0f} s)")
    return _result("sweep-tables", not failures, figure, counts=counts, kinds=kinds, failures=failures)


# --- sweep-resume ----------------------------------------------------------------------------------

EPS_POOL = [0.002, 0.004, 0.01, 0.02, 0.05]
KAPPA_POOL = [0.4, 0.5, 0.6, 0.7]
EDITS = ("base", "set", "grid-add", "grid-remove", "grid-replace", "grid-reorder", "logs", "collect", "none")


def row_sweep_resume(workdir: Path, n: int = 30, seed: int = 0) -> dict:
    """Each trial: a sweep over 2-3 ε × 1-2 κ (5 ms runs), then 1-2 edits drawn from ``EDITS``
    and the same command again. Expected from the edits alone: the run set is the new grid's
    product in order; a run is reused iff neither the base scenario nor ``[set]`` changed, its
    values were run before and its log is still there; every earlier row is either in the table
    or in ``superseded.jsonl``; a changed ``collect`` is refused (exit 2) with OUT untouched."""
    from el_harness.sweep import execute as sweep, spec as sweepspec

    workdir = Path(workdir) / "sweep-resume"
    shutil.rmtree(workdir, ignore_errors=True)
    rng = random.Random(seed)
    failures, edits_seen = [], {}
    totals = {"reused": 0, "rerun": 0, "superseded": 0, "refused": 0}
    t0 = time.perf_counter()
    for i in range(n):
        trial = workdir / f"t{i}"
        eps = rng.sample(EPS_POOL, rng.randrange(2, 4))
        kappa = rng.sample(KAPPA_POOL, rng.randrange(1, 3))
        spec_path = _write(trial, _spec_text(eps, kappa))
        out = trial / "out"
        sweep.run_sweep(sweepspec.load(spec_path), out, workers=1)
        before = {(r["controller.epsilon"], r["controller.kappa"]): r for r in _rows(out)}
        edits = ["collect"] if rng.random() < 0.1 else rng.sample([e for e in EDITS if e != "collect"],
                                                                   rng.randrange(1, 3))
        for e in edits:
            edits_seen[e] = edits_seen.get(e, 0) + 1
        base_text, fixed, collect, deleted = None, None, COLLECT, set()
        for e in edits:
            if e == "base":
                text = (trial / "base.toml").read_text()
                base_text = text.replace("k1 = 2.0", f"k1 = {rng.choice([1.5, 2.5, 3.0])}")
            elif e == "set":
                fixed = {"controller.k3": rng.choice([0.8, 1.2, 1.5])}
            elif e == "grid-add":
                new = [v for v in EPS_POOL if v not in eps]
                if new:
                    eps.insert(rng.randrange(len(eps) + 1), rng.choice(new))
            elif e == "grid-remove" and len(eps) > 1:
                eps.remove(rng.choice(eps))
            elif e == "grid-replace":
                new = [v for v in KAPPA_POOL if v not in kappa]
                kappa[rng.randrange(len(kappa))] = rng.choice(new)
            elif e == "grid-reorder":
                eps.reverse()
            elif e == "logs":
                for vals in rng.sample(sorted(before), rng.randrange(1, len(before) + 1)):
                    Path(before[vals]["log"]).unlink()
                    deleted.add(vals)
            elif e == "collect":
                collect = COLLECT + ["control_energy"]
        spec_path = _write(trial, _spec_text(eps, kappa, collect, fixed), base_text)
        rec = {"trial": i, "edits": edits, "eps": eps, "kappa": kappa, "deleted": sorted(deleted)}
        if "collect" in edits:
            snap = _snapshot(out)
            code, _, stderr = _cli("sweep", spec_path, "--out", out, "--workers", 1)
            ok = code == 2 and len(stderr.strip().splitlines()) == 1 and "collect" in stderr and _snapshot(out) == snap
            totals["refused"] += ok
            rec["exit"], rec["stderr"] = code, stderr.strip()
        else:
            code, stdout, stderr = _cli("sweep", spec_path, "--out", out, "--workers", 1, "--json")
            rec.update(exit=code, stderr=stderr.strip()[-400:])
            ok = code == 0
            if ok:
                s = json.loads(stdout)
                changed_all = base_text is not None or fixed is not None
                grid = [(e_, k_) for e_ in eps for k_ in kappa]
                reused = {v for v in grid if not changed_all and v in before and v not in deleted}
                superseded = set(before) if changed_all else set(before) - set(grid)
                rows = _rows(out)
                moved = ([json.loads(line) for line in (out / "superseded.jsonl").read_text().splitlines()]
                         if (out / "superseded.jsonl").exists() else [])
                got = [(r["controller.epsilon"], r["controller.kappa"]) for r in rows]
                ok = (got == grid and [r["index"] for r in rows] == list(range(len(grid)))
                      and s["skipped"] == len(reused) and s["executed"] == len(grid) - len(reused)
                      and s["superseded"] == len(superseded)
                      and {r["key"] for r in moved} == {before[v]["key"] for v in superseded}
                      and all(r["status"] == "completed" and r["final"] for r in rows)
                      and all(Path(r["log"]).is_file() and Path(r["log"]).name == f"{r['index']:05d}-{r['key']}.mcap"
                              for r in rows)
                      and all(r["wall_time_share"] == before[v]["wall_time_share"] and r["key"] == before[v]["key"]
                              for r, v in zip(rows, got) if v in reused)
                      and {r["key"] for r in before.values()} <= {r["key"] for r in rows + moved})
                totals["reused"] += len(reused)
                totals["rerun"] += len(grid) - len(reused)
                totals["superseded"] += len(superseded)
                rec.update(summary={k: s[k] for k in ("skipped", "executed", "superseded", "log_missing")},
                           expected={"reused": len(reused), "rerun": len(grid) - len(reused),
                                     "superseded": len(superseded)})
        if not ok:
            failures.append(rec)
        shutil.rmtree(trial, ignore_errors=True)
    figure = (f"{n} edit-and-rerun trials (seed {seed}; edits {', '.join(f'{k} {v}' for k, v in sorted(edits_seen.items()))}"
              f"): {n - len(failures)} ran exactly the changed runs with no row lost ({totals['reused']} rows reused, "
              f"{totals['rerun']} run again, {totals['superseded']} moved to superseded.jsonl, {totals['refused']} "
              f"changed collect lists refused with OUT untouched); {len(failures)} wrong "
              f"({time.perf_counter() - t0:.0f} s)")
    return _result("sweep-resume", not failures, figure, totals=totals, failures=failures)


# --- sweep-signals ----------------------------------------------------------------------------------

SIGNAL_SPEC = """
base = "arm-nfctsm"
duration = 0.3
batch_size = 1
log_rate_hz = 100.0
collect = ["max_abs_error", "peak_abs_u"]
plots = false
[params]
"controller.epsilon" = [0.002, 0.003, 0.004, 0.005, 0.006, 0.007, 0.008, 0.009]
"""
N_SIGNAL_RUNS = 8


def _finished_without_row(out: Path) -> list[str]:
    from el_harness.errors import LogError
    from el_harness.log import read_summary

    path = out / "results.jsonl"
    rows = {r["key"]: r for r in _rows(out)} if path.is_file() else {}
    lost = []
    for log in (out / "logs").glob("*.mcap") if (out / "logs").is_dir() else []:
        try:
            status = read_summary(log)["metadata"]["run"]["status"]
        except (LogError, KeyError, TypeError):
            status = None
        if status == "completed" and rows.get(log.stem.split("-", 1)[1], {}).get("status") != "completed":
            lost.append(log.name)
    return lost


def row_sweep_signals(workdir: Path, n: int = 20, seed: int = 0) -> dict:
    """Each trial: ``harness sweep`` of 8 runs of 0.3 s on 2 workers, signalled (SIGINT or SIGTERM,
    to its pid as ``timeout`` does or its process group as a terminal or batch scheduler does)
    during start-up, after 1-4 rows, or after 7; 1 in 4 trials a second signal abandons the runs in
    flight. Expected: exit 130 / 143 (0 when every run had its row; during the interpreter's own
    start-up, death by the signal), one line on stderr beside the summary, every run whose log
    says completed has its row (single signal), no process of the session left within 15 s
    (forkserver, resource tracker and workers end with the sweep), and the same command again
    finishes the sweep, reusing every finished row."""
    from el_harness import signals
    from el_harness.sweep import execute as sweep, spec as sweepspec

    workdir = Path(workdir) / "sweep-signals"
    shutil.rmtree(workdir, ignore_errors=True)
    workdir.mkdir(parents=True)
    spec_path = workdir / "s.toml"
    spec_path.write_text(SIGNAL_SPEC)
    spec = sweepspec.load(spec_path)
    rng = random.Random(seed)
    failures, trials = [], []
    t0 = time.perf_counter()
    for i in range(n):
        out = workdir / f"out{i}"
        sig = rng.choice([signal.SIGINT, signal.SIGTERM])
        to = rng.choice(["pid", "group"])
        when = rng.choice(["start-up", "running", "running", "late"])
        twice = rng.random() < 0.25
        proc = subprocess.Popen([sys.executable, "-m", "el_harness", "sweep", str(spec_path), "--out", str(out),
                                 "--workers", "2", "--json"], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True,
                                env={**os.environ, "MUJOCO_GL": "disable"})
        want_rows = {"start-up": 0, "running": rng.randrange(1, 5), "late": 7}[when]
        deadline = time.monotonic() + 120
        if when == "start-up":
            time.sleep(rng.uniform(0.3, 3.0))
        else:
            while time.monotonic() < deadline and proc.poll() is None:
                p = out / "results.jsonl"
                if p.is_file() and p.read_text().count("\n") >= want_rows:
                    break
                time.sleep(0.02)
            time.sleep(rng.uniform(0.0, 0.3))
        send = os.kill if to == "pid" else os.killpg
        with contextlib.suppress(ProcessLookupError):
            send(proc.pid, sig)
            if twice:
                time.sleep(rng.uniform(0.05, 0.5))
                send(proc.pid, sig)
        try:
            stdout, stderr = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
        left = procs.wait_until_gone(proc.pid)
        code = proc.returncode
        rows = _rows(out) if (out / "results.jsonl").is_file() else []
        done = {r["key"] for r in rows if r.get("final", True)}
        rec = {"trial": i, "signal": sig.name, "to": to, "when": when, "twice": twice, "exit": code,
               "rows": len(rows), "final_rows": len(done), "left": left, "stderr": stderr.strip()[-300:]}
        expect = signals.EXIT_CODES[sig.name]
        # Death by the signal itself (the shell's 128 + n all the same) only where no handler of
        # the harness can be: before the interpreter has read el_harness.cli, or once the command
        # has printed its summary and the interpreter exits, its handlers gone (a second
        # signal, or a late one when the sweep was done anyway).
        printed = stdout.strip().endswith("}")
        own_end = -sig if (printed or (when == "start-up" and not out.exists())) else None
        ok = not left and "Traceback" not in stderr
        if len(done) == N_SIGNAL_RUNS:
            ok &= code in (0, expect, own_end)
        else:
            ok &= code in (expect, own_end)
        if stdout.strip():  # the summary: interrupted exactly when a run was left without its row
            try:
                summary = json.loads(stdout)
                ok &= summary["interrupted"] == (len(done) < N_SIGNAL_RUNS) and not stderr.strip()
                rec["summary_status"] = summary["status"]
            except ValueError:
                ok = False
        elif code == expect:  # stopped before the sweep's own handler (validation): one line
            ok &= stderr.strip().splitlines() == [f"harness: interrupted ({sig.name})"]
        if not twice:
            rec["finished_without_row"] = lost = _finished_without_row(out)
            ok &= not lost
        # the same command again finishes the sweep and reuses every finished row
        again = sweep.run_sweep(spec, out, workers=2)
        rec["again"] = {k: again[k] for k in ("skipped", "executed")}
        ok &= (again["status"]["completed"] == N_SIGNAL_RUNS and not again["interrupted"]
               and again["skipped"] >= len({r["key"] for r in rows if r.get("final", True) and r["status"] != "error"}))
        rec["ok"] = bool(ok)
        trials.append(rec)
        if not ok:
            failures.append(rec)
        shutil.rmtree(out, ignore_errors=True)
    by = {}
    for r in trials:
        by.setdefault(r["exit"], 0)
        by[r["exit"]] += 1
    exits = ", ".join(f"{k}: {v}" for k, v in sorted(by.items(), key=lambda kv: str(kv[0])))
    if any(isinstance(k, int) and k < 0 for k in by):
        exits += " (negative: ended by the signal itself, before el_harness.cli was read or as the interpreter exited)"
    figure = (f"{n} signalled sweeps (seed {seed}; SIGINT/SIGTERM to pid or group, at start-up / mid-sweep / near "
              f"the end, {sum(r['twice'] for r in trials)} signalled twice): exits {exits}; "
              f"{n - len(failures)} with every finished run's row kept, no process left and a rerun that finished; "
              f"{len(failures)} wrong ({time.perf_counter() - t0:.0f} s)")
    return _result("sweep-signals", not failures, figure, trials=trials, failures=failures)
