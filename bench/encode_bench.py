"""Benchmark: a run log's message encoding, compiled (``ChannelFormat.encode``) against the
``%``-template encoder with Python's repr it replaced (``format.reference_encode``).

Three figures, each before and after in the same process, with their ratio:

* encode time per float: a block of 2000 × 19 standard normals (17-digit values, as a
  simulation's), and the blocks of a real 2 s run's six channels (t, every field and its
  min_/max_ companions), best of ``--repeat``;
* the CPU time (``time.process_time``: every thread, so the log's writer thread too) and wall
  time of a logged 2 s engine run, ``scenario.load("arm-nfctsm", [], 2.0)`` +
  ``runner.run(sc, "engine", out_dir=...)``, best of ``--repeat`` after one warm-up run of
  each (numba caches loaded); "before" runs with ``encode`` swapped for the reference, the
  runs interleaved;
* the compiled kernel's first use in a fresh numba cache folder (compiling), and in a second
  process on that folder (loading it), each in its own process after a first numba call.

    .venv/bin/python bench/encode_bench.py [--repeat 3]

The machine is a noisy shared 2-core VM: compare the runs of one invocation, not digits.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from el_harness.log import read_log
from el_harness.log.format import ChannelFormat, channel_format, reference_encode
from el_harness.sim import runner, scenario

_COMPILED_ENCODE = ChannelFormat.encode


def best_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def per_float(blocks: list[tuple[ChannelFormat, np.ndarray]], repeat: int) -> tuple[float, float]:
    """(reference, compiled) seconds per float over all of ``blocks``, after checking they agree."""
    floats = sum(b.size for _, b in blocks)
    for fmt, b in blocks:
        assert fmt.encode(b) == reference_encode(fmt, b)
    ref = best_time(lambda: [reference_encode(f, b) for f, b in blocks], repeat)
    new = best_time(lambda: [f.encode(b) for f, b in blocks], repeat)
    return ref / floats, new / floats


def logged_run(out_dir: Path, reference: bool) -> tuple[float, float, Path]:
    """(CPU s, wall s, log) of one logged 2 s engine run, encoding by the reference or not."""
    ChannelFormat.encode = (lambda self, block: reference_encode(self, block)) if reference else _COMPILED_ENCODE
    try:
        sc = scenario.load("arm-nfctsm", [], 2.0)
        cpu, wall = time.process_time(), time.perf_counter()
        result = runner.run(sc, "engine", out_dir=out_dir)
        return time.process_time() - cpu, time.perf_counter() - wall, Path(result.log)
    finally:
        ChannelFormat.encode = _COMPILED_ENCODE


_FIRST_USE = """
import time, numpy as np, numba
from el_harness.log.format import channel_format
numba.njit(lambda x: x + 1)(1)  # numba's own first-call set-up, which a run has paid before it logs
fmt = channel_format("/x", {"q": 2})
start = time.perf_counter()
fmt.encode(np.zeros((1, 3)))
print(time.perf_counter() - start)
"""


def first_use(cache: str) -> float:
    """Seconds of a process's first ``encode`` with numba's cache folder at ``cache``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", _FIRST_USE], env=env, check=True, capture_output=True, text=True)
    return float(out.stdout.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = {"before": [], "after": []}
        for name in ("before", "after"):  # warm-up of each: numba caches, the scenario's plant
            logged_run(tmp / name, name == "before")
        for _ in range(args.repeat):
            for name in ("before", "after"):
                cpu, wall, log = logged_run(tmp / name, name == "before")
                runs[name].append((cpu, wall))
        data = read_log(log)
        assert read_log(sorted((tmp / "before").glob("*.mcap"))[0]).channels.keys() == data.channels.keys()
        real = []
        for topic, arrays in data.channels.items():
            fields = {k: a.shape[1] for k, a in arrays.items() if k != "t"}
            real.append((channel_format(topic, fields), np.column_stack([arrays["t"], *[arrays[k] for k in fields]])))
        normals = [(channel_format("/x", {"q": 6, "min_q": 6, "max_q": 6}),
                    np.random.default_rng(0).standard_normal((2000, 19)))]
        compiled = first_use(str(tmp / "numba"))
        loaded = first_use(str(tmp / "numba"))

    print("encode, ns per float            before (% + repr)   after (compiled)   ratio")
    for name, blocks in (("2000 x 19 standard normals", normals),
                         (f"a 2 s run's {len(real)} channels ({sum(b.size for _, b in real)} floats)", real)):
        ref, new = per_float(blocks, args.repeat)
        print(f"  {name:<44} {ref * 1e9:8.0f}   {new * 1e9:8.0f}   {ref / new:5.1f}x")
    print(f"logged 2 s engine run (arm-nfctsm), best of {args.repeat} after a warm-up")
    for i, what in ((0, "CPU s (process_time)"), (1, "wall s")):
        before, after = min(r[i] for r in runs["before"]), min(r[i] for r in runs["after"])
        spread = "  [before " + " ".join(f"{r[i]:.3f}" for r in runs["before"]) + \
                 "; after " + " ".join(f"{r[i]:.3f}" for r in runs["after"]) + "]"
        print(f"  {what:<22} before {before:.3f}  after {after:.3f}  ratio {before / after:.2f}x "
              f"(saves {before - after:.3f} s){spread}")
    print(f"kernel's first use: {compiled:.2f} s compiling into a fresh cache, {loaded * 1e3:.0f} ms loading "
          "it in a second process")


if __name__ == "__main__":
    main()
