"""Benchmark: a condition map's engine runs batched (``batch_backend.run_batch``) against one by one.

Runs the engine cells of one registered map (default P3-energy, ``--quick`` grid, its 2 s
horizon, logs written as ``harness reproduce`` writes them) both ways in this process,
alternating which goes first, and prints both wall times per simulation step and the ratio
(batched / one by one; > 1: batching is slower). The two give bit-identical results
(``tests/test_batch_backend.py``); this measures only the time.

    .venv/bin/python bench/map_engine_bench.py [--claim P3-energy] [--pairs 2] [--full]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from el_harness.reproduce import claims, plan
from el_harness.sim import batch_backend, runner, scenario


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--claim", default="P3-energy")
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--full", action="store_true", help="the full grid instead of --quick's")
    args = ap.parse_args()
    claim = next(c for c in claims.CLAIMS if c.id == args.claim)
    quick = not args.full
    mp = plan.MapPlan([claim], quick, plan.QUICK if quick else plan.FULL, [])
    items = [i for i in mp.items.values() if i.backend == "engine"]
    main_name = max({i.scenario for i in items}, key=lambda n: sum(i.scenario == n for i in items))
    items = [i for i in items if i.scenario == main_name]
    scs = [scenario.load(i.scenario, list(i.overrides), i.horizon) for i in items]
    # compile (or load) both paths outside the timing
    batch_backend.run_batch([scenario.load(main_name, [], 0.01)] * 2)
    runner.run(scenario.load(main_name, ["logging.enabled=false"], 0.01), "engine")

    def batched(d):
        rs = batch_backend.run_batch(scs, log_files=[d / f"{k}.mcap" for k in range(len(scs))], keep_records=True)
        return sum(r.steps for r in rs)

    def one_by_one(d):
        return sum(runner.run(sc, "engine", log_file=d / f"{k}.mcap").steps for k, sc in enumerate(scs))

    ways = {"batched (run_batch)": batched, "one by one (runner.run)": one_by_one}
    per_step = {k: [] for k in ways}
    for p in range(args.pairs):
        for name in (list(ways) if p % 2 == 0 else list(ways)[::-1]):
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                steps = ways[name](Path(d))
                per_step[name].append((time.perf_counter() - t0) / steps * 1e6)
    print(f"{args.claim} map, {len(scs)} engine runs of {main_name}, {scs[0].duration:g} s each, {args.pairs} pairs "
          "(µs per simulation step, median)")
    for name, v in per_step.items():
        print(f"  {name:<24} {statistics.median(v):.3f} (spread {min(v):.3f}–{max(v):.3f})")
    a, b = (statistics.median(v) for v in per_step.values())
    print(f"  ratio {a / b:.3f} (batched / one by one)")


if __name__ == "__main__":
    main()
