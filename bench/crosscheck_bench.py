"""Benchmark: the dynamics cross-check over 1e5 states against its MuJoCo calls alone.

Target (issue 2): the whole state-based cross-check (sampling, engine loop, analytic batch,
the four comparisons with their negative controls, SPD and skew checks) costs at most 1.5x
a bare loop making the same ``mj_forward``/``mj_inverse`` calls on the same states.
Both are timed back to back in this process, best of ``--repeat``, with MuJoCo's profiling
timer off as ``harness validate`` runs (``el_harness.sim.capi.engine_timers_off``); prints both and
the ratio.
Also prints the same calls in a compiled loop (MuJoCo's cost with no Python at all), since
the cross-check's own engine loop is compiled.

    .venv/bin/python bench/crosscheck_bench.py [--states 100000] [--model two_link_arm]
"""

from __future__ import annotations

import argparse
import time

import mujoco
from numba import njit

from el_harness.sim import capi
from el_harness.validate import crosscheck, identities
from el_harness.sim.plant import load_plant


def bare_loop(plant, qpos, qvel, qacc):
    model = plant.model
    data = mujoco.MjData(model)
    d_qpos, d_qvel, d_qacc = data.qpos, data.qvel, data.qacc
    forward, inverse = mujoco.mj_forward, mujoco.mj_inverse
    for i in range(qpos.shape[0]):
        d_qpos[:] = qpos[i]
        d_qvel[:] = qvel[i]
        forward(model, data)
        d_qacc[:] = qacc[i]
        inverse(model, data)


@njit(cache=True)
def _compiled_bare(forward, inverse, mp, dp, qpos, qvel, qacc, d_qpos, d_qvel, d_qacc):
    for i in range(qpos.shape[0]):
        for j in range(qpos.shape[1]):
            d_qpos[j] = qpos[i, j]
            d_qvel[j] = qvel[i, j]
        capi.call2(forward, mp, dp)
        for j in range(qpos.shape[1]):
            d_qacc[j] = qacc[i, j]
        capi.call2(inverse, mp, dp)


def compiled_bare_loop(plant, qpos, qvel, qacc):
    data = mujoco.MjData(plant.model)
    _compiled_bare(capi.MJ_FORWARD, capi.MJ_INVERSE, capi.address(plant.model), capi.address(data),
                   qpos, qvel, qacc, data.qpos, data.qvel, data.qacc)


def full_check(plant, n, seed):
    states = crosscheck.sample_states(plant, n, seed)
    s = crosscheck.engine_samples(plant, *states)
    results = crosscheck.compare(plant, s)
    results += [identities.check_spd(plant, s), identities.check_skew(plant, s)]
    assert all(r.passed for r in results), [r.name for r in results if not r.passed]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=100_000)
    ap.add_argument("--model", default="two_link_arm")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    plant = load_plant(args.model)
    full_check(plant, 100, 0)  # compile the kernels outside the timing
    states = crosscheck.sample_states(plant, args.states, 0)
    compiled_bare_loop(plant, *[a[:10] for a in states])
    t_bare, t_full, t_comp = float("inf"), float("inf"), float("inf")
    for _ in range(args.repeat):
        # As `harness validate` runs: MuJoCo's profiling timer off, on every side.
        with capi.engine_timers_off():
            t0 = time.perf_counter()
            bare_loop(plant, *states)
            t_bare = min(t_bare, time.perf_counter() - t0)
            t0 = time.perf_counter()
            compiled_bare_loop(plant, *states)
            t_comp = min(t_comp, time.perf_counter() - t0)
            t0 = time.perf_counter()
            full_check(plant, args.states, 0)
            t_full = min(t_full, time.perf_counter() - t0)
    ratio = t_full / t_bare
    print(f"model {args.model}, {args.states} states, best of {args.repeat}")
    print(f"bare mj_forward + mj_inverse loop: {t_bare:.3f} s ({t_bare / args.states * 1e6:.2f} us/state)")
    print(f"full cross-check:                  {t_full:.3f} s ({t_full / args.states * 1e6:.2f} us/state)")
    print(f"ratio {ratio:.2f} (target <= 1.5): {'OK' if ratio <= 1.5 else 'OVER TARGET'}")
    # The cross-check runs its engine loop compiled; against the same calls compiled (the
    # engine's cost with no Python at all) the ratio shows what the analytic side costs.
    print(f"compiled bare loop (same calls, no Python): {t_comp:.3f} s "
          f"({t_comp / args.states * 1e6:.2f} us/state); full/compiled ratio {t_full / t_comp:.2f}")


if __name__ == "__main__":
    main()
