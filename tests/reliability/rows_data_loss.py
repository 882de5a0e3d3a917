"""Reliability rows for data loss and verification (issue #14, second round).

Each row generates seeded inputs of its class, not only the examples the issue names:

  recover-outputs  existing outputs of every kind (regular file, directory, symlinks, FIFO, a
                   device node, the input itself, a hard link to it), inputs named like
                   temporary files, a write that fails part-way: refused exactly when the rules
                   say, nothing it did not write touched, no temporary file left
  salvage-holes    synthetic logs with 1-3 damaged chunks at random places (and some
                   truncated): every lost message lies in a reported gap or after the last kept
                   one, no gap holds a kept message, counts and status match what was lost
  verify-tamper    a real run log tampered 14 ways (tests/tamper.py) at random, recorded
                   with the same or other versions: every one FAILs; untouched copies PASS
  horizons         random timesteps, control periods and durations: the engine stops at the
                   last whole step not past the duration, and says so when it is short of it
  max-period-horizon  random horizons and period bounds: a horizon shorter than the upper
                   bound is refused before any probe; otherwise no probe runs zero steps
"""

from __future__ import annotations

import contextlib
import io
import os
import random
import stat
import struct
import sys
import time
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parents[1]
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))


def _result(row: str, ok: bool, figure: str, **details) -> dict:
    return {"row": row, "ok": bool(ok), "figure": figure, **details}


DT = 1e-3
TOPICS = {"/state": {"q": 2, "qvel": 2}, "/control": {"u": 2}, "/tracking": {"e": 2}}


def synthetic_log(path: Path, n: int, block: int, run_record: bool = True) -> Path:
    import tamper

    return tamper.synthetic_log(path, TOPICS, n, block, run_record)


def _chunks(blob: bytes) -> list[tuple[int, int]]:
    from mcap.opcode import Opcode

    from el_harness.log.format import iter_records

    return [(pos, end) for pos, op, _, end in iter_records(blob, 8, len(blob) - 8) if op == Opcode.CHUNK]


# --- recover-outputs ------------------------------------------------------------------------------

TARGET_KINDS = ("absent", "regular", "empty", "directory", "symlink", "dangling-symlink", "fifo", "device",
                "input", "hardlink-to-input")


def _snapshot(folder: Path) -> dict:
    out = {}
    for p in sorted(folder.iterdir()):
        st = os.lstat(p)
        body = p.read_bytes() if stat.S_ISREG(st.st_mode) else (os.readlink(p) if stat.S_ISLNK(st.st_mode) else None)
        out[p.name] = (stat.S_IFMT(st.st_mode), st.st_ino, body)
    return out


def row_recover_outputs(workdir: Path, n: int = 200, seed: int = 0) -> dict:
    """Each trial: a folder with an input log (named at random, sometimes like a temporary file
    of the output) and an output of a random kind; recover with or without force, sometimes with
    a write failing (ENOSPC) part-way. Allowed: output absent, or force and a regular file other
    than the input. Then the output reads back and nothing else changed; otherwise an
    InputError and nothing at all changed. Either way no temporary file is left."""
    import el_harness.safeout as safeout
    from el_harness.errors import HarnessError, InputError
    from el_harness.log import read_log, recover

    workdir = Path(workdir) / "recover-outputs"
    workdir.mkdir(parents=True, exist_ok=True)
    src_log = synthetic_log(workdir / "source.mcap", 200, 20)
    blob = src_log.read_bytes()
    rng = random.Random(seed)
    can_mknod = os.geteuid() == 0
    counts = {"allowed": 0, "refused": 0, "write-failed": 0}
    failures = []
    t0 = time.perf_counter()
    for i in range(n):
        d = workdir / f"t{i}"
        d.mkdir()
        out = d / rng.choice(["out.mcap", "salvaged.mcap", "x"])
        in_name = rng.choice([out.name + ".recover.partial", out.name + ".partial", f".{out.name}.abc.tmp",
                              "in.mcap.partial", "in.mcap"])
        src = d / in_name
        cut = rng.choice([len(blob), rng.randrange(200, len(blob))])
        src.write_bytes(blob[:cut])
        kind = rng.choice(TARGET_KINDS if can_mknod else [k for k in TARGET_KINDS if k != "device"])
        if kind == "regular":
            out.write_bytes(os.urandom(rng.randrange(1, 40_000)))
        elif kind == "empty":
            out.write_bytes(b"")
        elif kind == "directory":
            out.mkdir()
            (out / "inside").write_bytes(b"keep")
        elif kind == "symlink":
            (d / "target").write_bytes(b"keep")
            out.symlink_to(d / "target")
        elif kind == "dangling-symlink":
            out.symlink_to(d / "nowhere")
        elif kind == "fifo":
            os.mkfifo(out)
        elif kind == "device":
            os.mknod(out, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        elif kind == "input":
            out = src
        elif kind == "hardlink-to-input":
            os.link(src, out)
        force = rng.random() < 0.5
        fail = rng.random() < 0.2
        allowed = kind == "absent" or (force and kind in ("regular", "empty"))
        before = _snapshot(d)
        rec = {"trial": i, "kind": kind, "force": force, "fail": fail, "input": in_name, "cut": cut}
        real_write = safeout.os.fsync

        def failing(fd):
            raise OSError(28, "No space left on device")

        if fail:
            safeout.os.fsync = failing
        try:
            recover(src, out, force=force)
            outcome = "ok"
        except InputError as e:
            outcome = "refused" if "not replaced" in str(e) or "its own input" in str(e) else "write-failed"
            rec["error"] = str(e)
        except HarnessError as e:  # a prefix too short to hold the header: a LogError, nothing written
            outcome = "log-error"
            rec["error"] = str(e)
        finally:
            safeout.os.fsync = real_write
        after = _snapshot(d)
        rec["outcome"] = outcome
        if outcome == "ok":
            changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
            ok = allowed and not fail and changed == {out.name}
            try:
                read_log(out)
            except HarnessError as e:
                ok = False
                rec["read_error"] = str(e)
            counts["allowed"] += 1
        elif outcome == "refused":
            ok = not allowed and after == before
            counts["refused"] += 1
        elif outcome == "write-failed":
            ok = fail and allowed and after == before
            counts["write-failed"] += 1
        else:
            ok = after == before
        if not ok:
            failures.append(rec)
    # the CLI: one line, exit 2, for a refused output
    from el_harness import cli

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(["recover", str(src_log), str(src_log)])
    cli_ok = code == 2 and len(err.getvalue().strip().splitlines()) == 1
    figure = (f"{n} trials (seed {seed}; outputs {', '.join(TARGET_KINDS)}; half with --force; 1 in 5 with a "
              f"write failing): {counts['allowed']} written where allowed, {counts['refused']} refused with "
              f"nothing changed, {counts['write-failed']} failed writes with nothing changed; "
              f"{len(failures)} wrong; CLI refusal exit {code}, one line: {cli_ok} "
              f"({time.perf_counter() - t0:.0f} s)")
    return _result("recover-outputs", not failures and cli_ok, figure, counts=counts, failures=failures)


# --- salvage-holes --------------------------------------------------------------------------------

def row_salvage_holes(workdir: Path, n: int = 300, seed: int = 0) -> dict:
    """Each trial: a synthetic log (300-1500 rows, chunks of 5-60 rows, run record or not), 1-3
    chunks damaged at a random byte of their records, 1 in 4 also truncated. Checked against
    the rows actually written: every lost row lies inside a reported gap or after the last
    kept row, no gap contains a kept row; with a run record, ``missing`` is exact and the status
    is ``salvaged`` exactly when rows were lost; ``replay.summary`` lists the same problems."""
    from el_harness import replay
    from el_harness.log import read_log, recover

    workdir = Path(workdir) / "salvage-holes"
    workdir.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed)
    failures = []
    holes = 0
    t0 = time.perf_counter()
    for i in range(n):
        rows, block = rng.randrange(300, 1500), rng.randrange(5, 60)
        with_run = rng.random() < 0.7
        src = synthetic_log(workdir / "src.mcap", rows, block, run_record=with_run)
        blob = bytearray(src.read_bytes())
        chunks = _chunks(bytes(blob))
        damaged = rng.sample(range(len(chunks)), k=min(len(chunks), rng.randrange(1, 4)))
        for k in damaged:
            pos, end = chunks[k]
            (length,) = struct.unpack_from("<Q", blob, pos + 1)
            blob[rng.randrange(end - min(length, 40), end)] ^= 1 << rng.randrange(8)
        truncated = rng.random() < 0.25
        if truncated:
            blob = blob[:rng.randrange(len(blob) // 2, len(blob))]
        bad = workdir / "bad.mcap"
        bad.write_bytes(bytes(blob))
        out = workdir / f"out{i}.mcap"
        sv = recover(bad, out)
        data = read_log(out)
        rec = {"trial": i, "rows": rows, "block": block, "damaged": damaged, "truncated": truncated,
               "run_record": with_run}
        ok = True
        lost_any = False
        for topic in TOPICS:
            kept_t = np.round(data.channels[topic]["t"] / DT).astype(int) if topic in data.channels else np.array([], int)
            lost = sorted(set(range(rows)) - set(kept_t.tolist()))
            lost_any |= bool(lost)
            gaps = [(round(a / DT), round(b / DT)) for a, b, _ in sv.gaps.get(topic, [])]
            last = int(kept_t.max()) if kept_t.size else -1
            unexplained = [r for r in lost if r < last and not any(a < r < b for a, b in gaps)]
            false_gap = [g for g in gaps if any(g[0] < k < g[1] for k in kept_t.tolist())]
            if unexplained or false_gap:
                ok = False
                rec.setdefault("wrong", {})[topic] = {"unexplained": unexplained[:5], "false_gap": false_gap[:3]}
        holes += sum(len(g) for g in sv.gaps.values())
        run = data.metadata.get("run")
        if with_run and run is not None:
            expect_missing = {t: rows - len(data.channels[t]["t"]) if t in data.channels else rows for t in TOPICS}
            expect_missing = {t: v for t, v in expect_missing.items() if v}
            ev_missing = 2 - data.message_counts.get("/events", 0)
            if ev_missing:
                expect_missing["/events"] = ev_missing
            ok &= sv.missing == expect_missing
            ok &= (run["status"] == "salvaged") == (bool(expect_missing) or bool(sv.dropped_chunks) or bool(sv.gaps))
            rec.update(missing=sv.missing, expected=expect_missing, status=run["status"])
        elif not with_run:
            ok &= sv.promised is None and not sv.data_complete
        lines = replay.summary(out)["problems"]
        ok &= (not lost_any) or bool(lines)
        out.unlink()
        if not ok:
            failures.append(rec)
    figure = (f"{n} damaged logs (seed {seed}; 1-3 damaged chunks each, 1 in 4 also truncated, 7 in 10 with a "
              f"run record): {n - len(failures)} salvaged with every lost row inside a reported gap or after "
              f"the last kept row, no false gap, exact missing counts and status; {holes} gaps reported "
              f"({time.perf_counter() - t0:.0f} s)")
    return _result("salvage-holes", not failures, figure, failures=failures)


# --- verify-tamper --------------------------------------------------------------------------------

def row_verify_tamper(workdir: Path, per_kind: int = 4, seed: int = 0) -> dict:
    """A real engine run's log tampered ``per_kind`` times by each of tests/tamper.py's kinds
    (random channel, field, rows, key, value), half recorded with other versions (tolerance on;
    not for a one-ulp change, which only bit identity catches):
    every one must FAIL with a named problem; untouched copies with the same and other versions
    (the positive controls) must PASS."""
    import tamper

    from el_harness import replay
    from el_harness.sim import runner, scenario

    workdir = Path(workdir) / "verify-tamper"
    workdir.mkdir(parents=True, exist_ok=True)
    log = Path(runner.run(scenario.load("car-nfctsm-disturbed", duration=0.2), "engine", out_dir=workdir).log)
    rng = np.random.default_rng(seed)
    other = {"mujoco": "3.2.0", "numpy": "1.26.4"}
    failures, trials = [], 0
    t0 = time.perf_counter()
    controls = []
    for versions in (None, other):
        p = workdir / "control.mcap"
        tamper.tampered(log, p, lambda d, r: "", rng, versions=versions)
        v = replay.verify(p)
        controls.append(v["passed"])
        p.unlink()
    for kind in tamper.TAMPERINGS:
        for k in range(per_kind):
            versions = other if k % 2 and kind not in tamper.SAME_VERSIONS_ONLY else None
            p = workdir / f"{kind.__name__}-{k}.mcap"
            what = tamper.tampered(log, p, kind, rng, versions=versions)
            v = replay.verify(p)
            trials += 1
            if v["passed"] or not v["problems"]:
                failures.append({"kind": kind.__name__, "what": what, "versions": versions,
                                 "worst": v["worst_relative_diff"]})
            p.unlink()
    figure = (f"{trials} tampered logs ({len(tamper.TAMPERINGS)} kinds x {per_kind}, half claiming other versions, "
              f"seed {seed}): {trials - len(failures)} FAIL with the problem named, {len(failures)} passed; "
              f"positive controls (same / other versions) {'PASS' if all(controls) else 'FAIL'} "
              f"({time.perf_counter() - t0:.0f} s)")
    return _result("verify-tamper", not failures and all(controls), figure, failures=failures, controls=controls)


# --- horizons ---------------------------------------------------------------------------------

def row_horizons(workdir: Path, n: int = 200, seed: int = 0) -> dict:
    """Seeded (timestep, control period, duration) triples, durations both whole multiples of
    the timestep (computed as m * h, so often not exact in binary) and arbitrary: the engine
    runs exactly floor(duration / h) steps (forgiving the division's rounding), ends at
    t_end = steps * h, never past the duration and less than a step short of it, and carries
    a note exactly when the duration is not a whole number of steps."""
    import dataclasses
    import math

    from el_harness.sim import runner, scenario

    base = scenario.load("arm-computed-torque", ["logging.enabled=false"], 0.01)
    rng = random.Random(seed)
    failures, noted = [], 0
    t0 = time.perf_counter()
    for i in range(n):
        h = rng.choice([1e-4, 2e-4, 2.5e-4, 5e-4, 1e-3, 2e-3])
        k = rng.choice([1, 2, 3, 5])
        m = rng.randrange(1, 120)
        whole = rng.random() < 0.4
        duration = m * h if whole else rng.uniform(h, 120 * h)
        sc = dataclasses.replace(base, timestep=h, control_period=k * h, duration=duration)
        r = runner.run(sc, "engine")
        ratio = duration / h
        expect = math.floor(ratio + 1e-9 * ratio)
        has_note = bool(r.notes)
        noted += has_note
        ok = (r.status == "completed" and r.steps == expect and r.t_end == expect * h
              and r.t_end <= duration * (1 + 1e-12) and duration - r.t_end < h
              and has_note == (abs(ratio - round(ratio)) > 1e-9 * ratio))
        if not ok:
            failures.append({"h": h, "K": k, "duration": duration, "steps": r.steps, "expect": expect,
                             "t_end": r.t_end, "notes": r.notes, "status": r.status})
    figure = (f"{n} engine runs (seed {seed}; timesteps 0.1-2 ms, control every 1-5 steps, durations up to 120 "
              f"steps, 4 in 10 whole multiples computed as m*h): {n - len(failures)} ran floor(duration/h) steps "
              f"and ended at that step, never past the duration; {noted} carried the note (exactly the non-whole "
              f"ones) ({time.perf_counter() - t0:.0f} s)")
    return _result("horizons", not failures, figure, failures=failures)


def row_max_period_horizon(workdir: Path, n: int = 30, seed: int = 0) -> dict:
    """Seeded horizons and period bounds for ``find_max_period``: a horizon shorter than the
    upper bound is an InputError before any probe; otherwise every probe ran at least one
    control period (probes are recorded by wrapping ``runner.run``)."""
    import dataclasses

    from el_harness.sim import periods, runner, scenario
    from el_harness.errors import InputError

    base = scenario.load("arm-computed-torque", ["logging.enabled=false"], 0.01)
    rng = random.Random(seed)
    failures, refused = [], 0
    real_run = runner.run
    t0 = time.perf_counter()
    for i in range(n):
        duration = 10 ** rng.uniform(-4, -1.5)
        low = 10 ** rng.uniform(-6, -4.5)
        high = 10 ** rng.uniform(-4.2, -1.8)
        sc = dataclasses.replace(base, duration=duration)
        probes = []

        def recording(probe, backend="engine", **kw):
            r = real_run(probe, backend, **kw)
            probes.append((probe.timestep, r.steps, r.status))
            return r

        periods.runner.run = recording
        try:
            res = periods.find_max_period(sc, low, high)
        except InputError as e:
            ok = duration < high and not probes and "horizon" in str(e)
            refused += 1
        else:
            ok = duration >= high and all(steps >= 1 for _, steps, _ in probes)
            ok &= res["max_stable_period"] is None or res["max_stable_period"] <= duration
        finally:
            periods.runner.run = real_run
        if not ok:
            failures.append({"duration": duration, "low": low, "high": high, "probes": probes[:5]})
    figure = (f"{n} bisections (seed {seed}; horizons 0.1-30 ms, bounds 1 us-16 ms): {refused} refused before any "
              f"probe (horizon shorter than the upper bound), {n - refused - len(failures)} with every probe running "
              f"at least one period; {len(failures)} wrong ({time.perf_counter() - t0:.0f} s)")
    return _result("max-period-horizon", not failures, figure, failures=failures)
