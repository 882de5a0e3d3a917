"""Benchmark: a full garbage collection in a pool worker, with what it inherited frozen or not.

``pools._start_worker`` freezes (``gc.freeze``) the objects a worker inherits from the
forkserver, numba's type system and matplotlib among them, so that its full collections do
not walk them. In one worker of a pool with the reproduction's preloads
(``reproduce.plan.PRELOAD``), after a logged 2 s ``arm-nfctsm`` run on the engine and on
engine-ode (their kernels loaded, as in a reproduction's worker), times a full collection
(``gc.collect()``) as the worker is (frozen), then with its inheritance thawed
(``gc.unfreeze``: as before the freeze), in ``--repeat`` fresh workers. Prints the medians
and their ratio. Python starts a full collection by itself every so often (a quick
reproduction's two workers made four to six).

    .venv/bin/python bench/worker_gc_bench.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def warm(out: str) -> None:
    from el_harness.sim import runner, scenario

    for backend in ("engine", "engine-ode"):
        runner.run(scenario.load("arm-nfctsm", [], 2.0), backend, out_dir=out)


def collections() -> tuple[float, float]:
    """In the worker, after ``warm``: seconds of a full collection as the worker is (frozen),
    then with its inheritance thawed (``gc.unfreeze``), each after an untimed one that frees
    what garbage there was."""
    out = []
    for thaw in (False, True):
        if thaw:
            gc.unfreeze()
        gc.collect()
        t0 = time.perf_counter()
        gc.collect()
        out.append(time.perf_counter() - t0)
    return out[0], out[1]


def main():
    from el_harness import pools
    from el_harness.reproduce.plan import PRELOAD

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    got = []
    with tempfile.TemporaryDirectory() as out:
        for _ in range(args.repeat):  # a fresh worker each time (the forkserver is shared)
            with pools.process_pool(1, preload=PRELOAD) as pool:
                pool.submit(warm, out).result()
                got.append(pool.submit(collections).result())
    frozen, thawed = statistics.median(f for f, _ in got), statistics.median(t for _, t in got)
    print(f"a full collection in a worker after two runs (medians of {args.repeat} workers):")
    print(f"  inheritance frozen: {frozen:.4f} s")
    print(f"  thawed (as before): {thawed:.4f} s")
    print(f"  ratio {frozen / thawed:.3f} (frozen / thawed)")


if __name__ == "__main__":
    main()
