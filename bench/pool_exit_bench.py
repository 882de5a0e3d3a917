"""Benchmark: how long a command waits for its pool's forkserver to end, against the tear-down
that the forkserver skips.

``pools.end_helpers`` (every command's exit, once its pools are shut down) waits for the
forkserver. That forkserver leaves once its preloads' exit hooks have run
(``pools._leave_forkserver``), without the interpreter's tear-down of what it preloaded. Measures,
``--repeat`` times each, with the reproduction's preloads (``reproduce.plan.PRELOAD``):

- ``end_helpers()`` after a pool of one worker has run one job;
- an interpreter that imported the same modules, from its last line to its exit: the tear-down
  the forkserver's exit would otherwise last.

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
import importlib, sys
from el_harness.reproduce.plan import PRELOAD
for name in ("el_harness.pools", *PRELOAD):
    importlib.import_module(name)
sys.stdout.write("imported\\n")
sys.stdout.flush()
"""


def teardown() -> float:
    proc = subprocess.Popen([sys.executable, "-c", IMPORTS], stdout=subprocess.PIPE, text=True)
    proc.stdout.readline()
    t0 = time.perf_counter()
    proc.wait()
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    waits, tears = [], []
    for _ in range(args.repeat):
        out = subprocess.run([sys.executable, "-c", POOL], capture_output=True, text=True, check=True).stdout
        waits.append(float(out.split()[-1]))
        tears.append(teardown())
    w, t = statistics.median(waits), statistics.median(tears)
    print(f"end_helpers() after a pool with the reproduction's preloads: {w:.3f} s (median of {args.repeat})")
    print(f"tear-down of an interpreter with the same imports:          {t:.3f} s (median of {args.repeat})")
    print(f"ratio {w / t:.3f} (end_helpers / tear-down)")


if __name__ == "__main__":
    main()
