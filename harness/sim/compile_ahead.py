"""Compiling the loops of scenarios ahead of their first run (``harness compile``).

numba compiles a loop the first time it runs for a (plant, law) pair and backend, and
caches it (``el_harness._numba_cache``). ``compile_scenarios`` runs each distinct pair once
for a single control period, which compiles (or loads) everything that path uses: the
loop, the plant's and the law's kernels, the start checks. Pairs run in parallel processes,
each compile on a core of its own.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import time

from el_harness.errors import InputError


def _pairs(names: list[str] | None, backends: list[str]) -> list[tuple[str, str]]:
    """(scenario, backend) runs, one per distinct (plant, law, backend); InputError for a bad one."""
    from el_harness.sim import runner, scenario

    for b in backends:
        if b not in runner.BACKENDS:
            raise InputError(f"unknown backend {b!r} (known: {', '.join(runner.BACKENDS)})")
    names = names if names is not None else list(scenario.registered())
    seen, out = set(), []
    for name in names:
        sc = scenario.load(name, ["logging.enabled=false"])
        for b in backends:
            key = (sc.plant_tag.__class__.__name__, sc.law_tag.__class__.__name__, b)
            if key not in seen:
                seen.add(key)
                out.append((name, b))
    return out


def _one(name: str, backend: str) -> tuple[str, str, float, float]:
    from el_harness import _compiling
    from el_harness.sim import runner, scenario

    t0, c0 = time.perf_counter(), _compiling.total()
    sc = scenario.load(name, ["logging.enabled=false"])
    runner.run(dataclasses.replace(sc, duration=sc.control_period), backend)
    return name, backend, time.perf_counter() - t0, _compiling.total() - c0


def _log_encoder() -> tuple[str, str, float, float]:
    """The log's compiled JSON encoder (``el_harness.log.float_text``), which a run compiles at its
    first logged block, not before (the loops above run without a log)."""
    import numpy as np

    from el_harness import _compiling
    from el_harness.log.format import channel_format

    t0, c0 = time.perf_counter(), _compiling.total()
    channel_format("/compile", {"x": 1}).encode(np.zeros((1, 2)))
    return "the log encoder", "", time.perf_counter() - t0, _compiling.total() - c0


def compile_scenarios(names: list[str] | None, backends: list[str], jobs: int | None = None) -> list[str]:
    """Compiles the loops of ``names`` (default: every registered scenario) on ``backends``, and
    the log encoder; returns one line per (plant, law, backend) compiled or loaded, and one for it."""
    todo = _pairs(names, backends)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo) + 1))
    t0 = time.perf_counter()
    lines = []
    from el_harness import pools

    with pools.process_pool(jobs, stop_on_signal=False) as pool:  # a Ctrl-C ends a compile at once
        futures = [pool.submit(_one, name, b) for name, b in todo] + [pool.submit(_log_encoder)]
        for f in concurrent.futures.as_completed(futures):
            name, b, wall, compiled = f.result()
            lines.append(f"{name}{' on ' + b if b else ''}: ready in {wall:.1f} s ({compiled:.1f} s of it compiling)")
    lines.sort()
    lines.append(f"{len(todo)} (plant, law, backend) loops and the log encoder ready in {time.perf_counter() - t0:.1f} s "
                 f"with {jobs} process{'es' if jobs > 1 else ''}")
    return lines
