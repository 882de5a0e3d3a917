"""Benchmark: the batched engine backend against bare ``mujoco.batch`` stepping of the same batch.

Target (issue 6): per simulation step, a batched sweep (``el_harness.sim.batch_backend.run_batch``:
disturbance, controller, checks, metrics and log rows of every simulation, then ``Batch.step``)
costs at most 1.2x stepping the same ``mujoco.batch.Batch`` (same model, timestep, integrator,
nsim, threads, persistent mode: by default one MjData per thread, as the sweep and
``mujoco.batch`` itself run; ``--persistent`` one per simulation on both sides) with a trivial
controller (``ctrl = 0`` written from Python every step). Both are timed back to back in this
process, ``--repeat`` pairs; the figure is the median of the pairs' ratios (the shared machine's
speed drifts by several per cent between runs, which a ratio of two separate best-ofs picks up),
and the ratio of the best of each is printed too; setup (compiling the model, making the batch)
is outside the timings. The target ratio is measured as the harness runs, with MuJoCo's
profiling timers off on both sides (``el_harness.sim.capi.engine_timers_off``); the same pair with the
bindings' default timer on both sides is printed too, since that timer is a third of a step
here.

The batched figure is split into the time inside ``Batch.step`` (timed by wrapping
``batch_backend._step``, two clock reads per batch step) and the rest (the compiled pass and
the Python around the batch's calls), so it shows whether the engine itself is slowed by the
harness (cache) or the excess is the pass. Pairs alternate which side runs first, so a
machine whose speed drifts during a pair does not favour one side.

Also prints the controller's own cost (the same compiled ``controller_given_time`` +
``metrics_update`` per simulation, the reference and the law's terms of t alone once per
step as the batch pass evaluates them for simulations that share them, with no engine), so
the ratio can be split into the law's arithmetic, which any controller must pay, and the
batching's overhead.

    .venv/bin/python bench/batch_bench.py [--scenario arm-nfctsm] [--nsim 256] [--steps 4000]
        [--threads 1] [--persistent] [--repeat 7] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import mujoco.batch
import numpy as np
from numba import njit

from el_harness.controllers.kernels import law_time
from el_harness.sim import batch_backend, capi, closedloop as cl, runner, scenario
from el_harness.controllers.contract import LawOut
from el_harness.sim import bundles
from el_harness.sim.bundles import Work
from el_harness.sim.views import borrow, borrow_all, row


@njit(cache=True, error_model="numpy")
def _controller_only(nstep, h, K, ctl, qpos, qvel, state, rho_T, t_final, w, e):
    """The law's arithmetic per simulation at every control step (step % K == 0), without the engine.

    Every array is a borrowed view (``el_harness.sim.views``), as in ``batch_backend.pre_step``, so
    this times the arithmetic, not numba's reference counting; ``w`` (``bundles.Work``) and ``e``
    are the caller's scratch; ``state`` a ``bundles.State`` with a row per simulation.
    """
    nsim = qpos.shape[0]
    ny = ctl.ref.shape[0]
    ctl, state, w, e = borrow_all(ctl), borrow_all(state), borrow_all(w), borrow(e)
    z, u = state.z, state.u
    nz = z.shape[1]
    acc = 0.0
    for k in range(0, nstep, K):
        t = k * h
        # One reference and one set of the law's terms of t alone per step, as the batch pass
        # evaluates them for simulations sharing their parameters.
        cl.reference_eval(ctl.ref, t, w.ref.yd, w.ref.yd1, w.ref.yd2)
        tt = law_time(ctl.law, ctl.lpar, ny, t)
        for s in range(nsim):
            u_s = row(u, s)
            ws = Work(w.meas, w.y, w.ydot, w.ref, w.nom, LawOut(u_s, w.out.zdot, w.out.sg))
            m = cl.controller_given_time(ctl, tt, t, row(qpos, s), row(qvel, s), row(z, s), ws)
            for i in range(ny):
                e[i] = w.y[i] - w.ref.yd[i]
            cl.metrics_update(row(state.per, s), row(state.glob, s), t, K * h, e, cl.band_of(ctl.law, w.out.sg),
                              rho_T, u_s, row(state.u_prev, s), t_final)
            for j in range(nz):
                z[s, j] += K * h * w.out.zdot[j]
            acc += m
    return acc


def _bare_batch(model, base, args) -> float:
    """Seconds for ``args.steps`` steps of a fresh batch with ctrl = 0 written from Python each step."""
    b = mujoco.batch.Batch(model, args.nsim, args.threads, persistent=args.persistent)
    b.bind("qpos")[...] = base.qpos0
    b.bind("qvel")[...] = base.qvel0
    ctrl = b.bind("ctrl")
    t0 = time.perf_counter()
    for _ in range(args.steps):
        ctrl[...] = 0.0
        b.step()
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="arm-nfctsm")
    ap.add_argument("--nsim", type=int, default=256)
    ap.add_argument("--steps", type=int, default=4000, help="physics steps per simulation")
    ap.add_argument("--threads", type=int, default=1, help="mujoco.batch threads (a sweep worker uses 1)")
    ap.add_argument("--persistent", action="store_true",
                    help="one MjData per simulation on both sides (default: one per thread, as a sweep runs)")
    ap.add_argument("--repeat", type=int, default=7, help="back-to-back pairs")
    ap.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    args = ap.parse_args()
    base = scenario.load(args.scenario, args.overrides)
    duration = args.steps * base.timestep
    # Gains vary per simulation (a sweep over epsilon within the stable range), so each
    # simulation runs its own controller; the sweep's default log rate (100 Hz).
    eps = np.geomspace(5e-3, 5e-2, args.nsim).tolist() if base.law.NAME == "nfctsm" else None
    scs = [scenario.load(args.scenario, [*args.overrides, "logging.rate_hz=100"]
                         + ([f"controller.epsilon={eps[i]!r}"] if eps is not None else []), duration)
           for i in range(args.nsim)]
    batch_backend.run_batch(scs[:2])  # compile outside timing
    _, true = runner.plants(base)
    model = true.model

    best_ctrl = float("inf")
    pairs = {"off": [], "on": []}  # (bare, batched) seconds, measured back to back

    in_step = [0.0]  # seconds inside Batch.step during the current batched run
    step = batch_backend._step

    def timed_step(batch, ids, run, errors):
        t0 = time.perf_counter()
        try:
            step(batch, ids, run, errors)
        finally:
            in_step[0] += time.perf_counter() - t0

    batch_backend._step = timed_step
    engine_share = []  # (seconds in Batch.step, seconds of the batched run), timers off

    def batched() -> float:
        in_step[0] = 0.0
        res = batch_backend.run_batch(scs, nthread=args.threads, keep_records=False, persistent=args.persistent)
        bad = [r for r in res if r.status != "completed" or r.steps != args.steps]
        assert not bad, bad[0].message
        return res[0].metrics["wall_time"] * args.nsim

    def pair(k: int) -> tuple[float, float]:
        """(bare, batched) seconds back to back, the first side alternating with k."""
        if k % 2:
            b = batched()
            return _bare_batch(model, base, args), b
        return _bare_batch(model, base, args), batched()

    for k in range(args.repeat):
        # MuJoCo as the bindings ship it: a profiling clock read at every engine stage.
        with capi.engine_timers_kept():
            pairs["on"].append(pair(k))
        # As the harness runs: MuJoCo's profiling timers off (el_harness.sim.capi.engine_timers_off).
        with capi.engine_timers_off():
            pairs["off"].append(pair(k))
            engine_share.append((in_step[0], pairs["off"][-1][1]))
        # The law's arithmetic alone (no engine, so no timers).
        ny = base.ny
        nominal, _ = runner.plants(base)
        qpos = np.tile(base.qpos0, (args.nsim, 1)) + 1e-3
        qvel = np.tile(base.qvel0, (args.nsim, 1))
        per = np.stack([cl.new_metrics(ny)[0] for _ in range(args.nsim)])
        glob = np.stack([cl.new_metrics(ny)[1] for _ in range(args.nsim)])
        z = np.zeros((args.nsim, base.law.state_size(ny)))
        u, u_prev = np.zeros((args.nsim, model.nu)), np.zeros((args.nsim, model.nu))
        ctl = runner.controller_of(base, nominal)
        nsig = sum(base.law.signals(ny).values())
        w = cl.work_scratch(runner.actuation(nominal), ny, z.shape[1], nsig)
        e = np.empty(ny)
        K = base.steps_per_control
        warm = bundles.State(z[:2].copy(), u[:2].copy(), u_prev[:2].copy(), per[:2].copy(), glob[:2].copy())
        _controller_only(2, base.timestep, K, ctl, qpos[:2], qvel[:2], warm, 0.01, 1.0, w, e)
        t0 = time.perf_counter()
        _controller_only(args.steps, base.timestep, K, ctl, qpos, qvel, bundles.State(z, u, u_prev, per, glob),
                         base.rho_T, 0.9 * duration, w, e)
        best_ctrl = min(best_ctrl, time.perf_counter() - t0)

    n = args.nsim * args.steps
    us = lambda x: 1e6 * x / n  # noqa: E731  (seconds -> us per simulation step)
    ctrl_only = us(best_ctrl)
    print(f"scenario {base.name}: nsim {args.nsim}, {args.steps} steps each, integrator {base.integrator}, "
          f"timestep {base.timestep:g} s, control period {base.control_period:g} s, {args.threads} thread(s), "
          f"logging 100 Hz rows, {'persistent' if args.persistent else 'non-persistent'} batch, "
          f"{args.repeat} back-to-back pairs")
    summary = {}
    for key, title in (("off", "as the harness runs (MuJoCo's profiling timers off, both sides)"),
                       ("on", "MuJoCo's default (the bindings' profiling timer on, both sides)")):
        bare_s, batch_s = (np.array(x) for x in zip(*pairs[key]))
        ratios = batch_s / bare_s
        bare, batch = us(bare_s.min()), us(batch_s.min())
        summary[key] = (bare, batch)
        print(f"  {title}:")
        print(f"    mujoco.batch, ctrl = 0 from Python : {bare:.3f} us per simulation step, best "
              f"({bare_s.min():.3f} s)")
        print(f"    batched sweep (run_batch)          : {batch:.3f} us per simulation step, best "
              f"({batch_s.min():.3f} s)")
        if key == "off":
            print(f"    the law alone, no engine           : {ctrl_only:.3f} us per simulation step")
        # The machine's speed drifts between and within runs (shared host): each pair is
        # measured back to back, and the median pair is the figure; best/best is shown too.
        print(f"    ratio batched / bare, median pair  : {np.median(ratios):.3f} (pairs {ratios.min():.3f} .. "
              f"{ratios.max():.3f})" + (" (target <= 1.2)" if key == "off" else ""))
        print(f"    ratio of the best of each          : {batch / bare:.3f}")
        if key == "off":
            print(f"    ratio without the law's arithmetic : {np.median((batch_s - best_ctrl) / bare_s):.3f} "
                  "(median pair)")
            inside, total = (np.array(x) for x in zip(*engine_share))
            print(f"    batched, inside Batch.step         : {us(np.median(inside)):.3f} us per simulation step "
                  f"(median; bare {us(np.median(bare_s)):.3f}), ratio to bare {np.median(inside / bare_s):.3f} "
                  "(median pair)")
            print(f"    batched, pass and Python around it : {us(np.median(total - inside)):.3f} us per simulation "
                  "step (median)")
    print(f"  the harness's timer-free batched sweep against the default mujoco.batch (best of each): "
          f"{summary['off'][1] / summary['on'][0]:.3f}")


if __name__ == "__main__":
    main()
