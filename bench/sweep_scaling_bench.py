"""Benchmark: a 1000-run sweep on 1 and on 2 local workers.

Target (issue 6): 2 workers at least 1.7x faster than 1 on a sweep of 1000 short runs
(``bench/sweeps/arm_nfctsm_1000.toml``: 0.1 s runs, 1e3 to 2e4 steps each, batched per
timestep). Each measurement is a whole ``harness sweep`` (``sweep.run_sweep``: validating
all runs, starting the pool, running, writing the table) into a fresh folder, without the
summary figures (serial plotting is not what is scaled); both are run in this process, one
after the other, best of ``--repeat``. Prints both wall times, the ratio, and the
execution phase alone. On a 2-core machine anything else running takes a core from the
2-worker case, so the ratio is noisy: the script prints how many cores other processes
kept busy just before each measurement, and says so when it was more than a fifth of one.

    .venv/bin/python bench/sweep_scaling_bench.py [--spec bench/sweeps/arm_nfctsm_1000.toml] [--repeat 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import tempfile
import time
from pathlib import Path

from el_harness.sweep import execute as sweep, spec as sweepspec

ROOT = Path(__file__).resolve().parents[1]


def busy_cores(seconds: float = 2.0) -> float | None:
    """Cores kept busy by other processes over a short idle pause of ours (Linux /proc/stat)."""
    def sample():
        with open("/proc/stat") as fh:
            v = [int(x) for x in fh.readline().split()[1:]]
        return sum(v), v[3] + v[4]  # total, idle + iowait

    try:
        t0, i0 = sample()
        time.sleep(seconds)
        t1, i1 = sample()
    except OSError:
        return None
    return (1.0 - (i1 - i0) / max(1, t1 - t0)) * (os.cpu_count() or 1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "bench" / "sweeps" / "arm_nfctsm_1000.toml"))
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    spec = dataclasses.replace(sweepspec.load(args.spec), plots=False)
    n_runs = len(spec.runs())
    tmp = Path(tempfile.mkdtemp(prefix="sweep-bench-"))
    best = {1: (float("inf"), None), 2: (float("inf"), None)}
    # Fill numba's cache first (untimed): after a source change the first sweep compiles
    # for ~30 s, which would land in whichever measurement came first.
    sweep.warm_up(spec, sweepspec.validate(spec, spec.runs()[:1]))
    try:
        for _ in range(args.repeat):
            for workers in (1, 2):
                out = tmp / f"w{workers}"
                shutil.rmtree(out, ignore_errors=True)
                load = busy_cores()
                t0 = time.perf_counter()
                summary = sweep.run_sweep(spec, out, workers=workers)
                wall = time.perf_counter() - t0
                assert summary["executed"] == n_runs and summary["missing"] == 0, summary
                summary["load_before"] = load
                if wall < best[workers][0]:
                    best[workers] = (wall, summary)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    (w1, s1), (w2, s2) = best[1], best[2]
    print(f"sweep {spec.name}: {n_runs} runs, backend {spec.backend}, batch_size {spec.batch_size}, "
          f"{os.cpu_count()} CPUs, best of {args.repeat}")
    for w, (wall, s) in best.items():
        print(f"  {w} worker{'s' if w > 1 else ' '}: {wall:.2f} s (validate {s['validate_time']:.2f} s, execute "
              f"{s['run_time']:.2f} s; other processes kept {s['load_before']:.2f} cores busy just before)")
    print(f"  speed-up 2 vs 1 workers: {w1 / w2:.2f}x whole sweep (target >= 1.7), "
          f"{s1['run_time'] / s2['run_time']:.2f}x execution phase")
    print(f"  statuses: {s2['status']}")
    if max(s1["load_before"] or 0.0, s2["load_before"] or 0.0) > 0.2:
        print("  note: other processes were using a core around a measurement; the ratio is not reliable")


if __name__ == "__main__":
    main()
