"""Benchmark: a pure-Python law (``PYTHON = True``) against the same law compiled with numba.

The laws are ``examples/pd_gravity_python.py`` and ``examples/pd_gravity.py`` (the same
arithmetic) in ``examples/pendulum-pd-gravity.toml``, on the built-in two-link arm
(``--model``; the example's plug-in pendulum adds a cost of its own per output point on the
ODE backends, the same with either law), logging off. For each backend it times
``el_harness.sim.run`` with either law, interleaved, ``--pairs`` times (compilation and cache
loads outside the timing), and prints the median of the run's wall time over its controller
calls (counted by the Python law): on ``engine`` that is per engine step (one control call
per step, with ``mj_step`` and the rest of the loop), on ``analytic`` per call with the
solver's own Python around it. The difference of the two is what a Python law costs per
call; the ratio, how much slower a run is. It also times the Python ``kernel`` and
``time_terms`` called directly from Python, the part of that cost which is the law's own code
rather than the crossing from compiled code (object mode: the GIL, packing the bundles).

    .venv/bin/python bench/python_law_bench.py [--steps 20000] [--pairs 7] [--backends engine analytic]
        [--model two_link_arm]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import timeit
from pathlib import Path

import numpy as np

from el_harness.controllers.contract import LawOut, Measured, Nominal, Reference
from el_harness.sim import load, run

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCENARIO = EXAMPLES / "pendulum-pd-gravity.toml"
LAWS = {"numba": "pd_gravity.py", "python": "pd_gravity_python.py"}


def _scenarios(model: str, duration: float) -> dict:
    over = ["logging.enabled=false", f'model.name="{model}"']
    return {kind: load(str(SCENARIO), [*over, f'controller.law="{ref}"'], duration) for kind, ref in LAWS.items()}


def _calls(sc, backend: str) -> int:
    """Controller calls in one run, counted by the Python law (the loops look its kernel up
    at each call). The numba law's run makes the same calls: the same arithmetic, the same
    solver steps. On the ODE backends that is more than the solver's evaluations (``steps``):
    the runner evaluates the controller again at the output points."""
    law = sc.law
    kernel, n = law.kernel, [0]

    def counted(*args):
        n[0] += 1
        return kernel(*args)

    law.kernel = counted
    try:
        run(sc, backend)
    finally:
        law.kernel = kernel
    return n[0]


def _wall(sc, backend: str) -> float:
    r = run(sc, backend)
    assert r.status == "completed", r.message
    return r.wall_time


def _direct(law, ny: int) -> tuple[float, float]:
    """Seconds per call of the Python kernel and time_terms called from Python (numpy bundles)."""
    par = law.Params().as_array(ny)
    one = np.ones(ny)
    x = Measured(one * 0.1, one * 0.2, one * 0.1, one * 0.2)
    ref = Reference(one * 0.0, one * 0.0, one * 0.0)
    nom = Nominal(np.eye(ny), one * 0.0, one * 9.81, one * 0.0, np.eye(ny), one * 0.0, np.eye(ny))
    out = LawOut(np.zeros(ny), np.zeros(0), np.zeros(ny + 1))
    tt = law.time_terms(par, ny, 0.5)
    z = np.zeros(0)
    best = []
    for call in (lambda: law.kernel(par, tt, x, ref, nom, z, out), lambda: law.time_terms(par, ny, 0.5)):
        timer = timeit.Timer(call)
        n, _ = timer.autorange()
        best.append(min(timer.repeat(5, n)) / n)
    return best[0], best[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000, help="engine steps per run (the ODE runs span the same time)")
    ap.add_argument("--pairs", type=int, default=7)
    ap.add_argument("--backends", nargs="+", default=["engine", "analytic"], choices=["engine", "engine-ode", "analytic"])
    ap.add_argument("--model", default="two_link_arm",
                    help="the plant: a built-in (default), or the example's pendulum/pendulum.py")
    args = ap.parse_args()
    if args.steps < 1 or args.pairs < 1:
        ap.error("--steps and --pairs must be positive")
    probe = _scenarios(args.model, 1.0)["numba"]
    scs = _scenarios(args.model, args.steps * probe.timestep)
    assert scs["numba"].steps_per_control == 1
    print(f"{SCENARIO.name} on {args.model}: {scs['numba'].physics_steps} engine steps of {probe.timestep:g} s, "
          f"{args.pairs} interleaved pairs, medians")
    for backend in args.backends:
        for sc in scs.values():  # compile, or load from numba's cache, outside the timing
            run(dataclasses.replace(sc, duration=20 * sc.timestep), backend)
        calls = _calls(scs["python"], backend)
        per = {kind: [] for kind in scs}
        for _ in range(args.pairs):
            for kind, sc in scs.items():
                per[kind].append(_wall(sc, backend) / calls)
        nb, py = statistics.median(per["numba"]), statistics.median(per["python"])
        unit = "engine step (one controller call each)" if backend == "engine" else "controller call"
        print(f"[{backend}] run wall time per {unit}, {calls} calls per run:")
        print(f"  numba law   {nb * 1e6:8.2f} us  (spread {min(per['numba']) * 1e6:.2f}-{max(per['numba']) * 1e6:.2f})")
        print(f"  Python law  {py * 1e6:8.2f} us  (spread {min(per['python']) * 1e6:.2f}-{max(per['python']) * 1e6:.2f})")
        print(f"  Python law's extra cost per call {(py - nb) * 1e6:.2f} us; ratio {py / nb:.1f} (Python / numba)")
    kernel, terms = _direct(scs["python"].law, scs["python"].ny)
    print(f"the Python law's own code, called from Python: kernel {kernel * 1e6:.2f} us, time_terms "
          f"{terms * 1e6:.2f} us per call (best of 5; the rest of the extra cost is the crossings from compiled code)")


if __name__ == "__main__":
    main()
