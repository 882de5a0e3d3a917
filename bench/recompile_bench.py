"""What an edit recompiles: the engine loops of a few (plant, law) pairs, cold, then after an
edit of one source file each, in a private numba cache.

An edit is simulated, not made: a child process reads the harness's sources with a comment
appended to one file (``el_harness._numba_cache``'s snapshot, the bytes the cache keys are
hashed from), so the files in the checkout are never touched; the code compiled is the
checkout's. Prints, per edited file, the compile time of each pair ("loaded" when the cache
served it) and the ratio of the edit's total compile time to the cold one.

    python bench/recompile_bench.py [--pairs arm-nfctsm,arm-computed-torque,car-nfctsm]
                                    [--edits controllers/nfctsm.py,controllers/performance.py,...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, dataclasses, warnings
from pathlib import Path
import el_harness._numba_cache as nc
edited = sys.argv[1]
if edited:
    files = dict(nc.snapshot())
    files[Path(edited)] = files[Path(edited)] + (b"\n<!-- edit -->\n" if edited.endswith(".xml") else b"\n# edit\n")
    nc.snapshot = lambda: files
    for f in (nc.modules, nc.closure, nc.closure_sha256):
        f.cache_clear()
warnings.simplefilter("ignore")
from el_harness import _compiling
from el_harness.sim import runner, scenario
out = {}
for name in sys.argv[2].split(","):
    c0 = _compiling.total()
    sc = scenario.load(name, ["logging.enabled=false"])
    runner.run(dataclasses.replace(sc, duration=sc.control_period), "engine")
    out[name] = _compiling.total() - c0
print(json.dumps(out))
"""


def _run(edited: str, pairs: list[str], env: dict) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, edited, ",".join(pairs)], env=env, capture_output=True,
                          text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", default="arm-nfctsm,arm-computed-torque,car-nfctsm")
    ap.add_argument("--edits", default="controllers/nfctsm.py,controllers/performance.py,models/mass_on_car.xml,"
                                       "harness/sim/closedloop.py,harness/reproduce/report.py")
    args = ap.parse_args()
    pairs = args.pairs.split(",")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = _run("", pairs, env)
        print(f"cold cache: {', '.join(f'{p} {t:.1f} s' for p, t in cold.items())}; total {sum(cold.values()):.1f} s")
        for edited in args.edits.split(","):
            # each edit against the cache the cold run filled (the edit's own entries land in
            # folders of their own, so the next edit finds the original's intact)
            t = _run(edited, pairs, env)
            shown = ", ".join(f"{p} {'loaded' if v < 0.05 else f'{v:.1f} s'}" for p, v in t.items())
            print(f"edit of {edited}: {shown}; total {sum(t.values()):.1f} s = "
                  f"{sum(t.values()) / sum(cold.values()):.2f} x the cold compile")
    return 0


if __name__ == "__main__":
    sys.exit(main())
