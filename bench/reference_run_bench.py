"""Benchmark: the fixed and per-point costs of a reference (ODE) run that are not the solution.

Three measurements, each the harness's way against the way it replaced, in one process,
alternated, best of ``--repeat`` CPU seconds (``time.process_time``):

1. ``stiff``: the reference runs of ``--quick``'s energy and Part 1 maps (``analytic``, 20 runs
   of 2 s at rtol 1e-5) with ``el_harness.sim.stiff.Radau`` against scipy's own ``Radau``
   (``runner.stiff`` swapped); the rows of both are compared bit for bit.
2. ``point``: one solution point's reference, metrics and row, ``ode_backend.sample_point``
   in one compiled call against the five calls and eight slice assignments it replaced
   (reference, metrics and forces through numba's dispatcher), per point.
3. ``plant``: ``load_plant`` of the built-in arm with its compiled model cached (a copy per
   load) against compiling, checking and reading the parameters back at every load.

    .venv/bin/python bench/reference_run_bench.py [--repeat 3] [--skip-runs]

The machine is a noisy shared 2-core VM: compare the two sides of one invocation, not digits.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import types
from pathlib import Path

import numpy as np
import scipy.integrate as si


def best(fn, repeat: int) -> float:
    out = []
    for _ in range(repeat):
        c = time.process_time()
        fn()
        out.append(time.process_time() - c)
    return min(out)


def bench_stiff(repeat: int) -> None:
    from el_harness.reproduce import claims, plan
    from el_harness.sim import runner, scenario, stiff

    ids = ("P1-effort-energy", "P2-energy", "P3-energy")
    mp = plan.MapPlan([c for c in claims.CLAIMS if c.id in ids], True, plan.QUICK, [])
    items = [i for i in mp.items.values() if i.backend == "analytic"]
    scipys = types.SimpleNamespace(Radau=si.Radau, BDF=si.BDF)
    with tempfile.TemporaryDirectory() as tmp:
        def run_all(ns, keep=None):
            runner.stiff = ns
            for it in items:
                sc = scenario.load(it.scenario, list(it.overrides), it.horizon)
                r = runner.run(sc, "analytic", log_file=Path(tmp) / f"{it.key}.mcap")
                if keep is not None:
                    keep.append(r.records)

        a, b = [], []
        run_all(scipys, a)
        run_all(stiff, b)
        same = all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b))
        times = {"scipy": [], "stiff": []}
        for _ in range(repeat):
            times["scipy"].append(best(lambda: run_all(scipys), 1))
            times["stiff"].append(best(lambda: run_all(stiff), 1))
        runner.stiff = stiff
    s, t = min(times["scipy"]), min(times["stiff"])
    print(f"stiff: {len(items)} reference runs, rows identical: {same}")
    print(f"  scipy's Radau {s:.2f} s CPU, harness's {t:.2f} s; ratio {t / s:.3f}")


def bench_point(repeat: int) -> None:
    from el_harness.sim import closedloop as cl
    from el_harness.sim import ode_backend as ob
    from el_harness.sim import scenario

    sc = scenario.load("arm-nfctsm-disturbed", [], 0.3)
    ny, nu, nsig = 2, 2, 7
    y, ydot, u, sg = np.ones(ny), np.ones(ny), np.ones(nu), np.ones(nsig)
    per, glob = cl.new_metrics(ny)
    u_prev = np.zeros(nu)
    yd, yd1, yd2, e, dist = (np.empty(ny) for _ in range(5))
    pts = np.full((2, 111), np.nan)
    at = np.array([5, 7, 9, 11, 13, 22, 29, 24, 19, 36], dtype=np.int64)
    f = sc.forces
    lead = (sc.reference, f.bias, f.steps, f.tones)
    point = ob.entry_point(ob.sample_point, (*lead, 0.0, 0.0, 0.0, True, 0.01, 1.8, True, y, ydot, u, sg, per,
                                             glob, u_prev, yd, yd1, yd2, e, dist, pts[0], at))
    n = 20000

    def fused():
        for _ in range(n):
            point(*lead, 0.1, 1e-3, 0.5, True, 0.01, 1.8, True, y, ydot, u, sg, per, glob, u_prev, yd, yd1, yd2, e,
                  dist, pts[1], at)

    sl = [slice(a, a + w) for a, w in zip(at, (ny, ny, ny, ny, ny, nu, nsig, ny, 1, 1))]

    def separate():
        for _ in range(n):
            cl.reference_eval(sc.reference, 0.1, yd, yd1, yd2)
            band = sg[-1]
            err = y - yd
            cl.metrics_update(per, glob, 0.1, 1e-3, err, band, 0.01, u, u_prev, 1.8)
            cl.forces_eval(f.bias, f.steps, f.tones, 0.1, dist)
            row = pts[1]
            row[sl[0]], row[sl[1]], row[sl[2]], row[sl[3]], row[sl[4]] = yd, yd1, yd2, y, ydot
            row[sl[5]], row[sl[6]], row[sl[7]] = u, sg, dist
            row[sl[8]] = band
            row[sl[9]] = 0.5

    fused()
    separate()
    a, b = best(separate, repeat) / n * 1e6, best(fused, repeat) / n * 1e6
    print(f"point: separate calls {a:.2f} us, sample_point {b:.2f} us per point; ratio {b / a:.3f}")


def bench_plant(repeat: int) -> None:
    from el_harness.sim import plant

    n = 200
    plant.load_plant("two_link_arm")

    def cached():
        for _ in range(n):
            plant.load_plant("two_link_arm")

    def uncached():
        for _ in range(n):
            plant._COMPILED.clear()
            plant.load_plant("two_link_arm")

    a, b = best(uncached, repeat) / n * 1e3, best(cached, repeat) / n * 1e3
    print(f"plant: load_plant compiling every time {a:.2f} ms, from the cached model {b:.2f} ms; ratio {b / a:.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-runs", action="store_true", help="only the point and plant measurements")
    args = ap.parse_args()
    if not args.skip_runs:
        bench_stiff(args.repeat)
    bench_point(args.repeat)
    bench_plant(args.repeat)


if __name__ == "__main__":
    main()
