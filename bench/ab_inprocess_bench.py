"""Benchmark: this checkout against a tree from before the el_harness import root, in one process.

The baseline (a folder holding an extracted commit whose package is the top-level ``harness``,
e.g. ``git archive af7e435 | tar -x -C /tmp/base``) and this checkout load side by side (as
``harness`` and ``el_harness``); runs of arm-nfctsm alternate between them PAIRS times, which
keeps the shared machine's slow spells out of the ratio better than separate processes
(``bench/ab_bench.py``). Prints the median of the per-pair ratios (new / old), their range,
and both medians.

    .venv/bin/python bench/ab_inprocess_bench.py BASELINE_DIR PAIRS {engine,analytic,engine-ode} DURATION
"""

import sys, time, dataclasses, statistics
sys.path.insert(0, sys.argv[1])  # the baseline tree (old layout: top-level harness)
import harness.runner as old_runner, harness.scenario as old_scenario
from el_harness.sim import runner as new_runner, scenario as new_scenario
which, name, backend, dur = sys.argv[2], "arm-nfctsm", sys.argv[3], float(sys.argv[4])
trees = {"new": (new_runner, new_scenario.load(name, ["logging.enabled=false"], dur)),
         "old": (old_runner, old_scenario.load(name, ["logging.enabled=false"], dur))}
for r, sc in trees.values():
    r.run(dataclasses.replace(sc, duration=min(dur, 0.01)), backend)
ratios, t = [], {"new": [], "old": []}
for i in range(int(which)):
    order = ["new", "old"] if i % 2 == 0 else ["old", "new"]
    got = {}
    for k in order:
        r, sc = trees[k]
        t0 = time.perf_counter(); r.run(sc, backend); got[k] = time.perf_counter() - t0
        t[k].append(got[k])
    ratios.append(got["new"] / got["old"])
print(f"{backend}: {which} pairs in one process; median ratio new/old {statistics.median(ratios):.3f} "
      f"(pairs {min(ratios):.3f}..{max(ratios):.3f}); new median {statistics.median(t['new']):.4f} s, old {statistics.median(t['old']):.4f} s")
