"""Benchmark: this checkout against another commit, interleaved A/B pairs, median and spread.

Extracts ``--baseline`` (a commit, default the parent of the first commit of the plug-in
work, af7e435) with ``git archive`` into a temporary folder and runs the same measurement in
both trees, alternating which goes first, ``--pairs`` times:

- ``engine``: each tree's ``bench/engine_bench.py`` (closed-loop engine run, seconds);
- ``batch``: each tree's ``bench/batch_bench.py --repeat 1`` (batched sweep, µs per
  simulation step);
- ``analytic``: a Part 1 run (arm-nfctsm, 2 s) on the analytic backend, the ODE path that
  calls the compiled right-hand side from Python per evaluation (seconds, after a warm-up);
- ``crosscheck``: each tree's ``bench/crosscheck_bench.py --repeat 1`` (the cross-check of
  1e5 states, seconds);
- ``reproduce``: ``harness reproduce --quick`` (wall seconds of the command, warm cache).

Each tree runs with its own sources (a baseline from before the el_harness import root is run
as the top-level ``harness`` package). Prints, per measurement, both medians, their spreads
(min–max) and the ratio of the medians (this checkout / baseline; < 1 is faster).

    .venv/bin/python bench/ab_bench.py [--baseline REV] [--pairs 7] [--what engine,batch,analytic]
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
BOOT = """
import importlib.util, runpy, sys
root, layout = sys.argv[1], sys.argv[2]
if layout == "old":
    sys.path.insert(0, root)
else:
    MAP = {"el_harness": root + "/harness", "el_harness.models": root + "/models",
           "el_harness.controllers": root + "/controllers"}
    class Finder:
        @classmethod
        def find_spec(cls, name, path=None, target=None):
            if name in MAP:
                return importlib.util.spec_from_file_location(name, MAP[name] + "/__init__.py",
                                                              submodule_search_locations=[MAP[name]])
    sys.meta_path.insert(0, Finder)
sys.argv = sys.argv[3:]
if sys.argv[0] == "-m":
    sys.argv = sys.argv[1:]
    runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
else:
    runpy.run_path(sys.argv[0], run_name="__main__")
"""
ANALYTIC = """
import time
try:
    from el_harness.sim import runner, scenario
except ImportError:
    from harness import runner, scenario
sc = scenario.load("arm-nfctsm", ["logging.enabled=false"], 2.0)
runner.run(scenario.load("arm-nfctsm", ["logging.enabled=false"], 0.05), "analytic")
t0 = time.perf_counter()
runner.run(sc, "analytic")
print(f"analytic run: {time.perf_counter() - t0:.4f} s")
"""


def layout(root: Path) -> str:
    return "new" if "el_harness" in (root / "pyproject.toml").read_text() else "old"


def run(root: Path, args: list[str], pattern: str, tmp: Path) -> float:
    cmd = [sys.executable, "-c", BOOT, str(root), layout(root), *args]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{root}: {' '.join(args)} failed: {proc.stderr.strip().splitlines()[-1:]}")
    if pattern == "wall":
        return wall
    m = re.search(pattern, proc.stdout)
    if m is None:
        raise SystemExit(f"{root}: no {pattern!r} in the output of {' '.join(args)}")
    return float(m.group(1))


def extract(rev: str, dest: Path) -> Path:
    """The tree of commit ``rev`` of this repository, unpacked into the new folder ``dest``."""
    dest.mkdir()
    archive = subprocess.run(["git", "archive", rev], cwd=HERE, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="af7e435")
    ap.add_argument("--pairs", type=int, default=7)
    ap.add_argument("--what", default="engine,batch,analytic")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        base = extract(args.baseline, tmp / "baseline")
        script = tmp / "analytic.py"
        script.write_text(ANALYTIC)
        jobs = {
            "engine": (lambda r: [str(r / "bench" / "engine_bench.py"), "--steps", "100000"],
                       r"closed-loop engine run:\s+([\d.]+) s", "s"),
            "batch": (lambda r: [str(r / "bench" / "batch_bench.py"), "--repeat", "1"],
                      r"batched sweep \(run_batch\)\s*:\s*([\d.]+) us", "µs per simulation step"),
            "analytic": (lambda r: [str(script)], r"analytic run: ([\d.]+) s", "s"),
            "crosscheck": (lambda r: [str(r / "bench" / "crosscheck_bench.py"), "--repeat", "1"],
                           r"full cross-check:\s+([\d.]+) s", "s for 1e5 states"),
            "reproduce": (lambda r: ["-m", "el_harness" if layout(r) == "new" else "harness", "reproduce", "--quick",
                                     "--out", str(tmp / "rep")], "wall", "s (wall)"),
        }
        trees = {"this checkout": HERE, f"baseline {args.baseline}": base}
        for what in args.what.split(","):
            make, pattern, unit = jobs[what]
            for root in trees.values():  # warm-up: compile each tree's kernels outside the pairs
                run(root, make(root), pattern, tmp)
            values = {k: [] for k in trees}
            for i in range(args.pairs):
                order = list(trees.items()) if i % 2 == 0 else list(trees.items())[::-1]
                for name, root in order:
                    values[name].append(run(root, make(root), pattern, tmp))
            (na, a), (nb, b) = values.items()
            print(f"{what}: {args.pairs} interleaved pairs ({unit}, lower is faster)")
            for name, v in values.items():
                print(f"  {name:<22} median {statistics.median(v):.4g} (spread {min(v):.4g}–{max(v):.4g})")
            print(f"  ratio {statistics.median(a) / statistics.median(b):.3f} ({na} / {nb})")


if __name__ == "__main__":
    main()
