"""Benchmark: how long a command waits for its pool's forkserver to end, against the tear-down
that the forkserver skips.

``pools.end_helpers`` (every command's exit, once its pools are shut down) waits for the
forkserver. That forkserver leaves once its preloads' exit hooks have run
(``pools._leave_forkserver``), without the interpreter's tear-down of what it preloaded. Measures,
``--repeat`` times each, with the reproduction's preloads (``reproduce.plan.PRELOAD``):

- ``end_helpers()`` after a pool of one worker has run one job;
- an interpreter that imported the same modules, from its last line to its exit: the tear-down
  the forkserver's exit would otherwise last;
- the import and the tear-down of matplotlib's pyplot alone, which the reproduction's parent
  no longer makes (``report._pyplot``: only the workers draw);
- the exit of an interpreter that made the reproduction's plan (``plan.prepare_parent``, the
  parent's imports and scenario loads), with and without the CLI's last exit hook
  (``cli._no_collection_at_exit``: no final garbage collections).

    .venv/bin/python bench/pool_exit_bench.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

POOL = """
import os, time
from el_harness import pools
from el_harness.reproduce.plan import PRELOAD
with pools.process_pool(1, preload=PRELOAD) as pool:
    pool.submit(os.getpid).result()
t0 = time.perf_counter()
assert pools.end_helpers()
print(time.perf_counter() - t0)
"""
IMPORTS = """
import importlib, sys, time
names = sys.argv[1:]
if names == ["PRELOAD"]:
    from el_harness.reproduce.plan import PRELOAD
    names = ["el_harness.pools", *PRELOAD]
import numpy  # the floor every measured set stands on
t0 = time.perf_counter()
for name in names:
    importlib.import_module(name)
sys.stdout.write(f"{time.perf_counter() - t0}\\n")
sys.stdout.flush()
"""


PARENT = """
import sys
from el_harness.reproduce import plan
plan.prepare_parent(plan.plan(True), plan.QUICK)
if sys.argv[1] == "hook":
    import atexit
    from el_harness import cli
    atexit.register(cli._no_collection_at_exit)
sys.stdout.write("planned\\n")
sys.stdout.flush()
"""


def parent_exit(hook: bool) -> float:
    proc = subprocess.Popen([sys.executable, "-c", PARENT, "hook" if hook else "plain"], stdout=subprocess.PIPE,
                            text=True)
    proc.stdout.readline()
    t0 = time.perf_counter()
    proc.wait()
    return time.perf_counter() - t0


def teardown(*names: str) -> tuple[float, float]:
    """(import, tear-down) seconds of an interpreter that imports ``names`` after numpy."""
    proc = subprocess.Popen([sys.executable, "-c", IMPORTS, *names], stdout=subprocess.PIPE, text=True)
    imported = float(proc.stdout.readline())
    t0 = time.perf_counter()
    proc.wait()
    return imported, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    waits, tears, plt, parents = [], [], [], []
    for _ in range(args.repeat):
        out = subprocess.run([sys.executable, "-c", POOL], capture_output=True, text=True, check=True).stdout
        waits.append(float(out.split()[-1]))
        tears.append(teardown("PRELOAD")[1])
        plt.append((teardown("matplotlib.pyplot"), teardown()))
        parents.append((parent_exit(True), parent_exit(False)))
    w, t = statistics.median(waits), statistics.median(tears)
    n = args.repeat
    print(f"end_helpers() after a pool with the reproduction's preloads: {w:.3f} s (median of {n})")
    print(f"tear-down of an interpreter with the same imports:          {t:.3f} s (median of {n})")
    print(f"ratio {w / t:.3f} (end_helpers / tear-down)")
    imp = statistics.median(p[0][0] for p in plt)
    with_, without = statistics.median(p[0][1] for p in plt), statistics.median(p[1][1] for p in plt)
    print(f"matplotlib.pyplot after numpy: import {imp:.3f} s; tear-down {with_:.3f} s with it, "
          f"{without:.3f} s without (medians of {n})")
    hooked, plain = statistics.median(p[0] for p in parents), statistics.median(p[1] for p in parents)
    print(f"exit after planning a reproduction: {hooked:.3f} s with the CLI's exit hook, {plain:.3f} s without "
          f"(ratio {hooked / plain:.3f}, medians of {n})")


if __name__ == "__main__":
    main()
