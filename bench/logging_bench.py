"""Benchmark: logging's cost on an engine run at the default log rate.

Target (issue 4): logging at the default rate (every control step up to 1 kHz) adds at most
10 % to an engine run's wall time. The same scenario runs back to back with logging on and
off (best of ``--repeat`` each, in this process); prints both times and the ratio.

    .venv/bin/python bench/logging_bench.py [--scenario arm-nfctsm] [--duration 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

from el_harness.sim import runner, scenario


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="arm-nfctsm")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = scenario.load(args.scenario, duration=args.duration)
    off = dataclasses.replace(sc, log_enabled=False)
    with tempfile.TemporaryDirectory() as tmp:
        runner.run(dataclasses.replace(sc, duration=0.01), "engine", out_dir=tmp)  # compile
        t_on = t_off = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            r = runner.run(off, "engine")
            t_off = min(t_off, time.perf_counter() - t0)
            t0 = time.perf_counter()
            r_on = runner.run(sc, "engine", out_dir=tmp)
            t_on = min(t_on, time.perf_counter() - t0)
        assert r.status == r_on.status == "completed"
    rows = len(r_on.records)
    print(f"scenario {sc.name}: {args.duration:g} s sim, {r.steps} engine steps, {rows} log samples "
          f"x {len(r_on.layout.channels()) + 1} channels at {sc.log_rate_hz:g} Hz")
    print(f"without logging: {t_off:.3f} s")
    print(f"with logging:    {t_on:.3f} s")
    ratio = t_on / t_off
    print(f"ratio {ratio:.3f} (target <= 1.10): {'OK' if ratio <= 1.10 else 'OVER TARGET'}")


if __name__ == "__main__":
    main()
