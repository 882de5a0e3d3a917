"""Worker processes: the one way the harness starts a process pool (sweeps, the reproduction,
``harness compile``).

Start method (:data:`START_METHOD`): forkserver where the platform has it, else spawn; never
fork. A forked worker is a copy of the parent as it was at that instant: its threads are gone
but their locks stay as they were (a log writer thread, numba's or a Dask client's), and
MuJoCo's and numba's state comes along half-used. A forkserver forks every worker from a clean,
single-threaded server process that imported only the preload modules, so workers start clean
and, for the modules preloaded, without importing them again.

A pool whose workers stop on a signal (``stop_on_signal``, the default) starts each worker with
:func:`el_harness.signals.stop_workers_on_signal`, and its forkserver first imports this module,
which keeps the forkserver alive through a stop signal to the process group
(:func:`el_harness.signals.shield_forkserver`): otherwise the pool would lose track of workers
that go on running.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing

from el_harness import signals

signals.shield_forkserver()  # in the forkserver (this module is its first preload): before anything else

START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
"""How every pool starts its workers (see the module docstring for why never fork)."""


def process_pool(workers: int, *, preload: tuple[str, ...] = (), stop_on_signal: bool = True) -> cf.ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes started by :data:`START_METHOD`.

    Args:
      workers: number of processes.
      preload: modules the forkserver imports once for all workers (ignored by spawn).
      stop_on_signal: workers note SIGINT/SIGTERM and latch (``signals.stop_workers_on_signal``:
        a run in flight stops at its next block, later runs start stopped) instead of dying,
        and the forkserver is shielded from a stop signal to the process group. False: the
        workers keep Python's default handling (``harness compile``: a Ctrl-C ends them).
    """
    ctx = multiprocessing.get_context(START_METHOD)
    if START_METHOD == "forkserver":
        ctx.set_forkserver_preload([*(["el_harness.pools"] if stop_on_signal else []), *preload])
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                  initializer=signals.stop_workers_on_signal if stop_on_signal else None)


def processes(pool: cf.ProcessPoolExecutor) -> list:
    """The pool's live worker processes (``multiprocessing.Process``), to forward a stop signal to
    or to end. concurrent.futures has no public handle on them; without one, a signal that only
    the parent got (``timeout``, ``kill PID``) could not reach the runs in flight."""
    return list((getattr(pool, "_processes", None) or {}).values())
