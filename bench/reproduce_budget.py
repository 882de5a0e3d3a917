"""Benchmark: ``harness reproduce`` of this checkout against the previous main, side by side.

Issue #18's budget: the condition maps may add at most 50 % to the full reproduction, and
``--quick`` must stay within 1.25x of the previous main's. Extracts ``--baseline`` (default
0844477, main before the maps) with ``git archive``, runs both trees' ``reproduce`` (each tree
its own sources, in the command and in its pool's workers, through ``ab_bench.tree_env``, checked
first by ``ab_bench.check_tree``; the same venv) alternately ``--pairs`` times, after
one untimed run of each (``--no-warm-up`` skips it; then the baseline's first timed run compiles
every kernel, since numba's cache is keyed on the source files' paths and the baseline is extracted
into a fresh folder each time) that compiles the tree's kernels, and
prints both wall times, their medians and the ratio (this checkout / baseline), and the CPU
seconds (user + system of the command and its workers) beside them: on a machine shared with
other work the wall time follows the share of the cores the command gets, the CPU time less so.

    .venv/bin/python bench/reproduce_budget.py [--quick] [--pairs 1] [--baseline REV]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ab_bench import HERE, check_tree, extract, tree_env


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def reproduce(root: Path, quick: bool, out: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of one ``harness reproduce`` of the tree at ``root``."""
    cmd = [sys.executable, "-m", "el_harness", "reproduce", *(["--quick"] if quick else []), "--out", str(out)]
    env = tree_env(root, out.parent)
    c0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=out.parent, env=env, capture_output=True, text=True, timeout=3600)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise SystemExit(f"{root}: reproduce failed: {proc.stderr.strip().splitlines()[-1:]}")
    return wall, cpu


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="0844477")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--pairs", type=int, default=1)
    ap.add_argument("--no-warm-up", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        base = extract(args.baseline, tmp / "baseline")
        trees = {"this checkout": HERE, f"baseline {args.baseline}": base}
        for root in trees.values():
            check_tree(root, tmp)
        if not args.no_warm_up:
            for root in trees.values():
                reproduce(root, args.quick, tmp / "warm")
        walls, cpus = {k: [] for k in trees}, {k: [] for k in trees}
        for i in range(args.pairs):
            for name, root in (list(trees.items()) if i % 2 == 0 else list(trees.items())[::-1]):
                wall, cpu = reproduce(root, args.quick, tmp / f"out-{i}-{name.split()[0]}")
                walls[name].append(wall)
                cpus[name].append(cpu)
                print(f"  {name:<22} run {i + 1}: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
        print(f"harness reproduce{' --quick' if args.quick else ''}: {args.pairs} pair(s)")
        for what, table in (("wall", walls), ("CPU", cpus)):
            (na, a), (nb, b) = table.items()
            for name, v in table.items():
                print(f"  {what:<4} {name:<22} median {statistics.median(v):.1f} s "
                      f"(runs: {', '.join(f'{x:.1f}' for x in v)})")
            print(f"  {what:<4} ratio {statistics.median(a) / statistics.median(b):.3f} ({na} / {nb})")


if __name__ == "__main__":
    main()
