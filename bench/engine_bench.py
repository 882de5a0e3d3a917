"""Benchmark: the engine backend's closed-loop step against a bare ``mj_step`` loop.

Target (issue 3): controller + ``mj_step`` + bookkeeping (checks, metrics, log rows) cost at
most 1.5x a bare Python loop ``for _ in range(n): mujoco.mj_step(model, data)`` on the same
compiled model (same integrator and timestep). Both are timed back to back in this process
(best of ``--repeat``), both with MuJoCo's profiling timers off as the harness runs
(``el_harness.sim.capi.engine_timers_off``); prints both rates and the ratio, and the bare loop
with the bindings' default timer for reference. Also prints the same bare loop
compiled (MuJoCo's cost with no Python at all), since the closed loop itself is compiled.

    .venv/bin/python bench/engine_bench.py [--scenario arm-nfctsm] [--steps 200000]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import mujoco
from numba import njit

from el_harness.sim import capi, runner, scenario


@njit(cache=True)
def _compiled_bare(step, mp, dp, n):
    for _ in range(n):
        capi.call2(step, mp, dp)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="arm-nfctsm")
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = scenario.load(args.scenario)
    duration = args.steps * sc.timestep
    sc = dataclasses.replace(sc, duration=duration)
    runner.run(dataclasses.replace(sc, duration=100 * sc.timestep), "engine")  # compile outside timing
    _, true = runner.plants(sc)
    model = true.model
    best_bare = best_loop = best_comp = best_timed = float("inf")
    for _ in range(args.repeat):
        # The harness runs with MuJoCo's profiling timers off (el_harness.sim.capi.engine_timers_off),
        # so the baselines are timed the same way; the bindings' default is printed too.
        data = mujoco.MjData(model)
        t0 = time.perf_counter()
        for _ in range(args.steps):
            mujoco.mj_step(model, data)
        best_timed = min(best_timed, time.perf_counter() - t0)
        with capi.engine_timers_off():
            data = mujoco.MjData(model)
            t0 = time.perf_counter()
            for _ in range(args.steps):
                mujoco.mj_step(model, data)
            best_bare = min(best_bare, time.perf_counter() - t0)
            data = mujoco.MjData(model)
            t0 = time.perf_counter()
            _compiled_bare(capi.MJ_STEP, capi.address(model), capi.address(data), args.steps)
            best_comp = min(best_comp, time.perf_counter() - t0)
            t0 = time.perf_counter()
            r = runner.run(sc, "engine")
            best_loop = min(best_loop, time.perf_counter() - t0)
        assert r.status == "completed" and r.steps == args.steps, r.message
    n = args.steps
    integ = sc.integrator
    print(f"scenario {sc.name}: {n} steps, integrator {integ}, timestep {sc.timestep:g} s, "
          f"control period {sc.control_period:g} s, logging {sc.log_rate_hz:g} Hz rows in memory")
    print(f"bare Python mj_step loop:  {best_bare:.3f} s  ({n / best_bare:,.0f} steps/s)")
    print(f"closed-loop engine run:    {best_loop:.3f} s  ({n / best_loop:,.0f} steps/s)")
    ratio = best_loop / best_bare
    print(f"ratio {ratio:.2f} (target <= 1.5): {'OK' if ratio <= 1.5 else 'OVER TARGET'}")
    print(f"compiled bare mj_step loop: {best_comp:.3f} s ({n / best_comp:,.0f} steps/s); "
          f"closed-loop/compiled ratio {best_loop / best_comp:.2f}")
    print(f"(all of the above with MuJoCo's profiling timers off, as the harness runs; the bare Python loop "
          f"with the bindings' default timer: {best_timed:.3f} s, {n / best_timed:,.0f} steps/s)")


if __name__ == "__main__":
    main()
