"""Reliability rows for the inputs and outputs that used to end in a traceback (issue #14).

Every command is called through ``el_harness.cli.main`` in this process, so an exception that
escapes it is a traceback the user would have seen; each outcome must be exit 0/1 with
output, or exit 2 with exactly one stderr line ``harness: error: ...``.

  bad-files    seeded scenario and sweep files: random bytes, the valid file in UTF-16/32,
               with a BOM, truncated, deeply nested, with control characters in strings, and
               special paths (/dev/zero, a FIFO, a folder, a missing file)
  bad-outputs  --out / --plot naming a regular file, a path under a file, under /proc, a
               name over 255 bytes, for run, sweep, reproduce and replay: exit 2, one line,
               nothing created
  bad-metadata a real log whose run, metrics, scenario and versions records have keys
               removed or values of another type: replay, --plot and --verify answer without
               a traceback, and --verify never passes a changed record
"""

from __future__ import annotations

import codecs
import contextlib
import io
import os
import random
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))


def _result(row: str, ok: bool, figure: str, **details) -> dict:
    return {"row": row, "ok": bool(ok), "figure": figure, **details}


def call(argv: list[str]) -> dict:
    """``harness ARGV`` in this process: exit code, stdout, stderr, or the exception that escaped."""
    from el_harness import cli

    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(argv)
    except SystemExit as e:  # argparse
        code = e.code
    except BaseException as e:  # noqa: BLE001 - a traceback the user would have seen
        return {"code": None, "escaped": f"{type(e).__name__}: {e}", "stderr": err.getvalue()}
    return {"code": code, "stdout": out.getvalue(), "stderr": err.getvalue()}


def one_line(res: dict) -> bool:
    lines = res["stderr"].strip().splitlines()
    return res["code"] == 2 and len(lines) == 1 and lines[0].startswith("harness: error:")


# --- bad-files ---------------------------------------------------------------------------------

SWEEP = "base = 'arm-computed-torque'\nduration = 0.01\n[params]\n'controller.kp' = [10.0, 20.0]\n"


def _mutant(rng: random.Random, valid: bytes) -> tuple[str, bytes]:
    kind = rng.choice(["bytes", "utf16", "utf32", "bom", "truncated", "nested", "control", "nul"])
    if kind == "bytes":
        return kind, bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400)))
    if kind in ("utf16", "utf32"):
        enc = rng.choice({"utf16": ["utf-16", "utf-16-le", "utf-16-be"], "utf32": ["utf-32", "utf-32-le"]}[kind])
        return f"{kind} ({enc})", valid.decode().encode(enc)
    if kind == "bom":
        return kind, codecs.BOM_UTF8 + valid
    if kind == "truncated":
        return kind, valid[:rng.randrange(len(valid))]
    if kind == "nested":
        depth = rng.choice([10, 100, 1000, 5000, 20000])
        opener, closer = rng.choice([("[", "]"), ("{a=", "}")])
        return f"nested {depth}", b"x = " + (opener * depth + closer * depth).encode()
    if kind == "control":
        ch = chr(rng.choice([0, 1, 7, 8, 11, 12, 27, 127]))
        return kind, valid + f'\n[meta]\ndescription = "a{ch}b"\n'.encode()
    return kind, valid.replace(b"=", b"=\x00", 1)


def row_bad_files(workdir: Path, n: int = 300, seed: int = 0) -> dict:
    """Each mutant as a scenario (``run FILE --show-config``) and as a sweep file (``sweep FILE``
    with an --out that must stay empty): exit 0 (a valid file) or 2 with one line."""
    from el_harness.sim import scenario

    workdir = Path(workdir) / "bad-files"
    workdir.mkdir(parents=True, exist_ok=True)
    valid = {"scenario": scenario.registered()["arm-computed-torque"].read_bytes(), "sweep": SWEEP.encode()}
    rng = random.Random(seed)
    fifo = workdir / "fifo.toml"
    if not fifo.exists():
        os.mkfifo(fifo)
    (workdir / "folder.toml").mkdir(exist_ok=True)
    special = ["/dev/zero", str(fifo), str(workdir / "folder.toml"), str(workdir / "missing.toml")]
    failures, counts = [], {"accepted": 0, "rejected": 0}
    t0 = time.perf_counter()
    cases = [(k, p, None) for p in special for k in valid]
    cases += [(k, None, _mutant(rng, valid[k])) for _ in range(n) for k in [rng.choice(list(valid))]]
    for i, (what, path, mutant) in enumerate(cases):
        if path is None:
            path = str(workdir / f"m{i}.toml")
            Path(path).write_bytes(mutant[1])
        out = workdir / f"out{i}"
        argv = (["run", path, "--show-config"] if what == "scenario"
                else ["sweep", path, "--out", str(out), "--workers", "1"])
        res = call(argv)
        ok = res["code"] in (0, 1) or one_line(res)
        if res["code"] == 2 and what == "sweep":
            ok &= not out.exists()
        counts["accepted" if res["code"] in (0, 1) else "rejected"] += 1
        if not ok:
            failures.append({"file": what, "mutant": mutant[0] if mutant else path, "result": res})
        if mutant:
            Path(path).unlink()
    figure = (f"{len(cases)} files (seed {seed}; random bytes, UTF-16/32, BOM, truncated, nested to 20000, "
              f"control characters, NUL; /dev/zero, a FIFO, a folder, a missing file; as scenarios and as sweep "
              f"files): {counts['accepted']} read, {counts['rejected']} refused in one line, {len(failures)} "
              f"tracebacks or other outcomes ({time.perf_counter() - t0:.0f} s)")
    return _result("bad-files", not failures, figure, counts=counts, failures=failures)


# --- bad-outputs -------------------------------------------------------------------------------

def row_bad_outputs(workdir: Path, n: int = 40, seed: int = 0) -> dict:
    """Each trial: a command and an unusable output folder; exit 2, one line, nothing created
    (beyond the fixture files), before any run."""
    from el_harness.sim import runner, scenario

    workdir = Path(workdir) / "bad-outputs"
    workdir.mkdir(parents=True, exist_ok=True)
    log = runner.run(scenario.load("arm-computed-torque", duration=0.02), "engine", out_dir=workdir / "log").log
    spec = workdir / "spec.toml"
    spec.write_text(SWEEP)
    (workdir / "afile").write_text("keep")
    kinds = {"a regular file": str(workdir / "afile"), "under a file": str(workdir / "afile" / "x"),
             "under /proc": "/proc/harness-bad-output/x", "name over 255 bytes": str(workdir / ("n" * 300)),
             "deep under a long name": str(workdir / "new" / ("n" * 300) / "x")}
    commands = {"run": lambda o: ["run", "arm-computed-torque", "--duration", "0.01", "--out", o],
                "sweep": lambda o: ["sweep", str(spec), "--out", o, "--workers", "1"],
                "reproduce": lambda o: ["reproduce", "--quick", "--out", o],
                "replay --plot": lambda o: ["replay", log, "--plot", o]}
    rng = random.Random(seed)
    failures = []
    t0 = time.perf_counter()
    trials = [(c, k) for c in commands for k in kinds] + [
        (rng.choice(list(commands)), rng.choice(list(kinds))) for _ in range(max(0, n - len(commands) * len(kinds)))]
    before = sorted(str(p) for p in workdir.rglob("*"))
    for command, kind in trials:
        res = call(commands[command](kinds[kind]))
        after = sorted(str(p) for p in workdir.rglob("*"))
        if not (one_line(res) and after == before):
            failures.append({"command": command, "kind": kind, "result": res,
                             "created": sorted(set(after) - set(before))[:5]})
    figure = (f"{len(trials)} trials ({', '.join(commands)} x {', '.join(kinds)}, seed {seed}): "
              f"{len(trials) - len(failures)} exit 2 with one line and nothing created, {len(failures)} not "
              f"({time.perf_counter() - t0:.0f} s)")
    return _result("bad-outputs", not failures, figure, failures=failures)


# --- bad-metadata ------------------------------------------------------------------------------

def _other_type(rng: random.Random, v):
    choices = ["text", None, 3, 2.5, [1, "a"], {"k": 1}, True]
    return rng.choice([c for c in choices if type(c) is not type(v)])


def row_bad_metadata(workdir: Path, n: int = 60, seed: int = 0) -> dict:
    """Each trial: 1-3 random edits (a key removed, a value of another type, a nested value
    replaced) in the run, metrics, scenario or versions record of a real log, written as a
    valid MCAP. ``replay``, ``replay --plot`` and ``replay --verify`` must end with exit 0/1
    or one line of exit 2, never a traceback; ``--verify`` must not pass unless every edit
    touched only a volatile entry (wall time, pid) or the versions record (which decides
    between bit identity and the cross-version tolerance; the results are still compared)."""
    import tamper
    from el_harness import replay
    from el_harness.sim import runner, scenario
    from el_harness.log import read_log

    workdir = Path(workdir) / "bad-metadata"
    workdir.mkdir(parents=True, exist_ok=True)
    log = runner.run(scenario.load("arm-nfctsm", duration=0.05), "engine", out_dir=workdir / "log").log
    base = read_log(log)
    rng = random.Random(seed)
    failures, passed_verify = [], 0
    t0 = time.perf_counter()
    volatile = set(replay.VOLATILE_RUN_KEYS) | set(replay.VOLATILE_METRICS)
    for i in range(n):
        d = tamper.copy_of(base)
        edits = []
        for _ in range(rng.randrange(1, 4)):
            name = rng.choice(["run", "metrics", "scenario", "versions"])
            rec = d.metadata.get(name)
            if not isinstance(rec, dict) or not rec:
                continue
            key = rng.choice(sorted(rec))
            how = rng.choice(["remove", "retype", "nested"])
            if how == "remove":
                del rec[key]
            elif how == "retype":
                rec[key] = _other_type(rng, rec[key])
            elif isinstance(rec[key], dict) and rec[key]:
                sub = rng.choice(sorted(rec[key]))
                rec[key][sub] = _other_type(rng, rec[key][sub])
            else:
                rec[key] = {"nested": _other_type(rng, None)}
            edits.append((name, key, how))
        path = tamper.write(d, workdir / f"m{i}.mcap")
        rec = {"trial": i, "edits": edits}
        for argv in (["replay", str(path)], ["replay", str(path), "--plot", str(workdir / f"figs{i}")],
                     ["replay", str(path), "--verify", "--json"]):
            res = call(argv)
            ok = res["code"] in (0, 1) or one_line(res)
            if "--verify" in argv and res["code"] == 0:
                passed_verify += 1
                # a versions record changes the rule (a tolerance instead of bit identity), not a result
                ok &= all(key in volatile or name == "versions" for name, key, _ in edits)
            if not ok:
                failures.append({**rec, "argv": argv[2:], "result": {k: str(v)[:300] for k, v in res.items()}})
        path.unlink()
    figure = (f"{n} logs with 1-3 edits of their run, metrics, scenario or versions records (seed {seed}): replay, "
              f"--plot and --verify answered without a traceback in {3 * n - len(failures)} of {3 * n} calls; "
              f"--verify passed {passed_verify} (each with only volatile entries or versions edited) "
              f"({time.perf_counter() - t0:.0f} s)")
    return _result("bad-metadata", not failures, figure, failures=failures, passed_verify=passed_verify)
