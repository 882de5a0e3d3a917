"""Benchmark: a law's kernel through the compiled dispatch against the same kernel called directly.

The compiled loops reach a law's kernel through ``controllers.kernels.law_given_time`` on the
law's tag (``el_harness._tags``): an overload compiled as a function of its own, which the
loop calls. This times one control evaluation (``law_time`` + the kernel) both ways, inside a
compiled loop on borrowed views as the engine loop and the batch pass call it, best of
``--repeat``; prints both and the ratio. The same figure holds for a plug-in law: its kernel
is reached by the same dispatch (a plug-in is a law with a tag like any built-in).

    .venv/bin/python bench/dispatch_bench.py [--law nfctsm] [--calls 1000000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from el_harness.controllers import kernels
from el_harness.controllers.contract import LawOut, Measured, Reference
from el_harness.sim import closedloop as cl
from el_harness.sim import scenario
from el_harness.sim.views import borrow, borrow_all

SCENARIOS = {"nfctsm": "arm-nfctsm", "funnel-blr2018": "arm-funnel-blr2018", "funnel-bir2021": "arm-funnel-bir2021",
             "funnel-hackl2013": "arm-funnel-hackl2013", "computed-torque": "arm-computed-torque"}


def _loops(law):
    kernel, time_terms = law.kernel, law.time_terms

    @njit
    def dispatched(n, tag, par, x, ref, nom, z, out):
        par, x, ref, nom, z, out = borrow(par), borrow_all(x), borrow_all(ref), borrow_all(nom), borrow(z), \
            borrow_all(out)
        acc = 0.0
        for i in range(n):
            tt = kernels.law_time(tag, par, x.y.shape[0], i * 1e-6)
            acc += kernels.law_given_time(tag, par, tt, x, ref, nom, z, out)
        return acc

    @njit
    def direct(n, tag, par, x, ref, nom, z, out):
        par, x, ref, nom, z, out = borrow(par), borrow_all(x), borrow_all(ref), borrow_all(nom), borrow(z), \
            borrow_all(out)
        acc = 0.0
        for i in range(n):
            tt = time_terms(par, x.y.shape[0], i * 1e-6)
            acc += kernel(par, tt, x, ref, nom, z, out)
        return acc

    return dispatched, direct


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="nfctsm", choices=sorted(SCENARIOS))
    ap.add_argument("--calls", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    sc = scenario.load(SCENARIOS[args.law], ["logging.enabled=false"], 0.1)
    ny, law = sc.ny, sc.law
    rng = np.random.default_rng(1)
    y, ydot, yd, yd1, yd2, f = (rng.normal(scale=0.1, size=ny) for _ in range(6))
    nom = cl.nominal_scratch(ny, ny, ny, np.eye(ny))._replace(f=f, binv=np.eye(ny))
    z = np.asarray(law.initial_state(ny), dtype=float)
    work = (sc.law_tag, sc.law_params.as_array(ny), Measured(y, ydot, y, ydot), Reference(yd, yd1, yd2), nom, z,
            LawOut(np.zeros(ny), np.zeros(z.shape[0]), np.zeros(sum(law.signals(ny).values()))))
    dispatched, direct = _loops(law)
    assert dispatched(3, *work) == direct(3, *work)  # same law, same bits
    best = {}
    for _ in range(args.repeat):
        for name, fn in (("dispatched", dispatched), ("direct", direct)):
            t0 = time.perf_counter()
            fn(args.calls, *work)
            best[name] = min(best.get(name, np.inf), time.perf_counter() - t0)
    per = {k: v / args.calls * 1e9 for k, v in best.items()}
    print(f"law {args.law}: {args.calls} control evaluations, best of {args.repeat}")
    print(f"through the dispatch: {per['dispatched']:.0f} ns each")
    print(f"kernel called directly: {per['direct']:.0f} ns each")
    print(f"ratio {per['dispatched'] / per['direct']:.2f} (dispatched / direct)")


if __name__ == "__main__":
    main()
