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

Each tree runs with its own sources, in every process its command starts (``tree_env``; a
baseline from before the el_harness import root is run as the top-level ``harness`` package). Prints, per measurement, both medians, their spreads
(min–max) and the ratio of the medians (this checkout / baseline; < 1 is faster).

    .venv/bin/python bench/ab_bench.py [--baseline REV] [--pairs 7] [--what engine,batch,analytic]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
SITECUSTOMIZE = """
# Written by bench/ab_bench.py: imports of el_harness resolve to the tree at {root!r}, in this
# process and in every Python process it starts (a pool's forkserver and workers inherit
# PYTHONPATH, not an import hook set in their parent).
import importlib.util, sys
_MAP = {{"el_harness": {root!r} + "/harness", "el_harness.models": {root!r} + "/models",
        "el_harness.controllers": {root!r} + "/controllers"}}


class _TreeFinder:
    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name in _MAP:
            return importlib.util.spec_from_file_location(name, _MAP[name] + "/__init__.py",
                                                          submodule_search_locations=[_MAP[name]])


sys.meta_path.insert(0, _TreeFinder)
"""


def tree_env(root: Path, tmp: Path) -> dict:
    """The environment under which a command imports the tree at ``root`` and only it, it and
    every Python process it starts: the tree on ``PYTHONPATH`` (a baseline from before the
    el_harness import root, whose top-level package is ``harness``), or a ``sitecustomize`` on it
    that maps el_harness onto the tree's folders ahead of the venv's editable install. An import
    hook set in the command alone would not do: a process pool's forkserver and workers are new
    interpreters, which would import the installed checkout."""
    env = dict(os.environ)
    if layout(root) == "old":
        path = str(root)
    else:
        shim = Path(tempfile.mkdtemp(prefix="tree-", dir=tmp))
        (shim / "sitecustomize.py").write_text(SITECUSTOMIZE.format(root=str(root)))
        path = str(shim)
    env["PYTHONPATH"] = path + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


PROBE = """
import concurrent.futures, multiprocessing, sys
package = sys.argv[1]
ctx = multiprocessing.get_context("forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn")
with concurrent.futures.ProcessPoolExecutor(1, mp_context=ctx) as pool:
    print(__import__(package).__file__)
    print(pool.submit(eval, f"__import__({package!r}).__file__").result())
"""


def check_tree(root: Path, tmp: Path) -> None:
    """Stops the bench unless a command under ``tree_env(root)`` and a pool worker it starts
    both import the tree at ``root``."""
    package = "el_harness" if layout(root) == "new" else "harness"
    proc = subprocess.run([sys.executable, "-c", PROBE, package], cwd=tmp, env=tree_env(root, tmp),
                          capture_output=True, text=True, timeout=300)
    files = proc.stdout.split()
    if proc.returncode != 0 or len(files) != 2 or not all(Path(f).resolve().is_relative_to(root.resolve()) for f in files):
        raise SystemExit(f"{root}: the command and its worker do not import this tree: {files or proc.stderr[-300:]}")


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
    cmd = [sys.executable, *args]
    env = tree_env(root, tmp)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=1800)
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
        for root in trees.values():
            check_tree(root, tmp)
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
