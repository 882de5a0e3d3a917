"""Worker processes: the one way the harness starts a process pool (sweeps, the reproduction,
``harness compile``).

Start method (:data:`START_METHOD`): forkserver where the platform has it, else spawn; never
fork. A forked worker is a copy of the parent as it was at that instant: its threads are gone
but their locks stay as they were (a log writer thread, numba's or a Dask client's), and
MuJoCo's and numba's state comes along half-used. A forkserver forks every worker from a clean,
single-threaded server process that imported only the preload modules, so workers start clean
and, for the modules preloaded, without importing them again.

A pool whose workers stop on a signal (``stop_on_signal``, the default) starts each worker with
:func:`el_harness.signals.stop_workers_on_signal`; the others with
:func:`el_harness.signals.default_handling`. Every worker sets its own handling because a
process has one forkserver, started by its first pool, and later pools share it whatever they
ask: workers must not depend on which pool came first. For the same reason the forkserver always
first imports this module, which keeps it alive through a stop signal to the process group
(:func:`el_harness.signals.shield_forkserver`): otherwise a pool would lose track of workers
that go on running.

The forkserver and multiprocessing's resource tracker would end only once this process has
exited (when their pipes from it close), a moment after it, as orphans for init to reap: a
command that exits 143 would leave processes of its group behind. :func:`end_helpers` ends
and reaps them as this process exits, so that nothing it started outlives it; the forkserver
skips the interpreter's tear-down of what it preloaded (:func:`_leave_forkserver`), which that
wait would otherwise last.
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import functools
import multiprocessing
import multiprocessing.forkserver
import os
import sys

from el_harness import signals

signals.shield_forkserver()  # in the forkserver (this module is its first preload): before anything else


def _leave_forkserver() -> None:
    """The forkserver's exit: at once, once the exit hooks of the modules it preloaded have run.

    It exits when the process that started it closes its pipe (``end_helpers``, which waits for
    it, with no worker left). What would follow this hook is the interpreter's tear-down of
    those modules (numba's, MuJoCo's, scipy's, matplotlib's), which the command's exit waits for
    and which frees nothing the process's end does not; the hooks registered before this one
    (multiprocessing's own) have no process or finalizer of the forkserver's to see to.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 - a closed stream: nothing to flush
            pass
    os._exit(0)


if signals.in_forkserver():
    atexit.register(_leave_forkserver)  # this module is its first preload: every preload's hooks run first

START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
"""How every pool starts its workers (see the module docstring for why never fork)."""


def process_pool(workers: int, *, preload: tuple[str, ...] = (), stop_on_signal: bool = True) -> cf.ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes started by :data:`START_METHOD`.

    Args:
      workers: number of processes.
      preload: modules the forkserver imports once for all workers (ignored by spawn).
      stop_on_signal: workers note SIGINT/SIGTERM and latch (``signals.stop_workers_on_signal``:
        a run in flight stops at its next block, later runs start stopped) instead of dying.
        False: the workers get Python's default handling (``signals.default_handling``;
        ``harness compile``: a Ctrl-C ends them).
    """
    ctx = multiprocessing.get_context(START_METHOD)
    if START_METHOD == "forkserver":
        # Only the first pool's list counts (the forkserver is started once): always the shield.
        ctx.set_forkserver_preload(["el_harness.pools", *preload])
        # Started now, not at the first submit: its imports then overlap whatever the caller
        # does before submitting (the reproduction prepares its second phase meanwhile).
        multiprocessing.forkserver.ensure_running()
    if not _AT_EXIT:
        atexit.register(_at_exit)
        _AT_EXIT.append(_at_exit)
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                  initializer=functools.partial(_start_worker, stop_on_signal))


def _start_worker(stop_on_signal: bool) -> None:
    """A worker's initializer: its signal handling (see :func:`process_pool`), its compile
    lines said whole, each when its compile ends (the workers share one stderr, where two
    half-lines, ``compiling X ...`` now and `` 3.3 s`` later, would interleave), and what it
    inherited from the forkserver frozen out of its garbage collections (``gc.freeze``, as
    Python's documentation advises for a forked process): the modules the forkserver preloaded,
    numba's type system among them, are never garbage, and every full collection of the
    worker's own objects would walk them again."""
    import gc

    from el_harness import _compiling

    gc.freeze()
    _compiling.whole_lines()
    if stop_on_signal:
        signals.stop_workers_on_signal()
    else:
        signals.default_handling()


_AT_EXIT: list = []


def _at_exit() -> None:
    # Registered after the CLI's signals.quiet_exit, so run before it (exit hooks run last
    # first): without this, a late stop signal (a second Ctrl-C, ``timeout`` as the command
    # ends) would interrupt the wait for the helpers with a traceback after the command's
    # summary. The command is done and its exit code set; a signal now changes nothing.
    signals.ignore_from_now()
    end_helpers()


def end_helpers() -> bool:
    """Ends multiprocessing's forkserver and resource tracker, if this process started them, and
    waits for them (they are its children: reaped, no zombie left). Registered to run at exit
    by the first :func:`process_pool`; later pools would start them again.

    Only once no worker is left (``multiprocessing.active_children()`` empty: every pool shut
    down and waited for, as the commands do before they exit): a worker still running holds the
    resource tracker's pipe open, and the wait would last as long as it does. Then both end at
    once: the forkserver when its pipe from here closes, the tracker when the last of its pipes
    does. Returns whether they were ended (False: some worker still runs, they end after this
    process as before). The standard library has no public call for this; its ``_stop`` (used by
    its own tests) does exactly it.
    """
    import multiprocessing.forkserver as forkserver
    import multiprocessing.resource_tracker as resource_tracker

    if multiprocessing.active_children():
        return False
    for helper in (forkserver._forkserver, resource_tracker._resource_tracker):  # the forkserver first: it holds the tracker's pipe
        stop = getattr(helper, "_stop", None)
        if stop is not None:
            stop()
    return True


def processes(pool: cf.ProcessPoolExecutor) -> list:
    """The pool's live worker processes (``multiprocessing.Process``), to forward a stop signal to
    or to end. concurrent.futures has no public handle on them; without one, a signal that only
    the parent got (``timeout``, ``kill PID``) could not reach the runs in flight."""
    return list((getattr(pool, "_processes", None) or {}).values())
