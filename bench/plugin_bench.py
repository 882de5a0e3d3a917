"""Benchmark: a law loaded as a plug-in against the same law as a built-in, on the engine.

Copies the built-in law's module (``--law``, default nfctsm) to a temporary ``.py`` file with
another ``NAME``, names it in the scenario as a plug-in (``controller.law = "FILE.py"``), and
times ``runner.run`` of the same scenario with either law, interleaved, ``--pairs`` times
(compilation outside the timing); prints the median steps per second of each, their spread
(min–max) and the ratio of the medians. Issue #15 asks for the same cost per step.

    .venv/bin/python bench/plugin_bench.py [--scenario arm-nfctsm] [--steps 100000] [--pairs 7]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

from el_harness import controllers
from el_harness.sim import capi, runner, scenario


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="arm-nfctsm")
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--pairs", type=int, default=7)
    args = ap.parse_args()
    base = scenario.load(args.scenario, ["logging.enabled=false"])
    law = base.law
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / f"plugin_{law.__name__.rsplit('.', 1)[-1]}.py"
        copy.write_text(Path(law.__file__).read_text().replace(f'NAME = "{law.NAME}"', f'NAME = "{law.NAME}-plugin"'))
        duration = args.steps * base.timestep
        builtin = dataclasses.replace(base, duration=duration)
        plugin = scenario.load(args.scenario, ["logging.enabled=false", f'controller.law="{copy}"'], duration)
        assert plugin.law is not law and controllers.plugin_record(plugin.law) is not None
        for sc in (builtin, plugin):  # compile both outside the timing
            runner.run(dataclasses.replace(sc, duration=100 * sc.timestep), "engine")
        rates = {"built-in": [], "plug-in": []}
        with capi.engine_timers_off():
            for _ in range(args.pairs):
                for name, sc in (("built-in", builtin), ("plug-in", plugin)):
                    t0 = time.perf_counter()
                    r = runner.run(sc, "engine")
                    rates[name].append(r.metrics["steps_per_second"] if "steps_per_second" in r.metrics
                                       else sc.physics_steps / (time.perf_counter() - t0))
        a, b = rates["built-in"], rates["plug-in"]
        print(f"scenario {args.scenario}, law {law.NAME}: {builtin.physics_steps} engine steps, {args.pairs} interleaved pairs")
        print(f"built-in: median {statistics.median(a):,.0f} steps/s (spread {min(a):,.0f}–{max(a):,.0f})")
        print(f"plug-in:  median {statistics.median(b):,.0f} steps/s (spread {min(b):,.0f}–{max(b):,.0f})")
        print(f"ratio {statistics.median(a) / statistics.median(b):.3f} (built-in / plug-in steps per second; 1 = same cost)")


if __name__ == "__main__":
    main()
