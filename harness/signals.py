"""Stop signals: SIGINT (Ctrl-C) and SIGTERM (what ``timeout`` and batch schedulers send) mean
the same thing to every command: stop, keep what is finished, and exit 130 or 143.

Every handler the harness installs (the CLI's, the runner's ``Interrupt``, a sweep's) is
installed here (:func:`handled`) and notes the signal, so the exit code says which one came
whatever caught it:

- :func:`note` records a received stop signal; :func:`exit_code` maps the latest to 130
  (SIGINT) or 143 (SIGTERM); :func:`received_since` tells a caller whether one came during
  its own call.
- :func:`command` is one CLI command's scope: :func:`raising` plus the latch below.
- :func:`raising` installs, for both signals, a handler that notes the signal and raises
  ``KeyboardInterrupt``: Python's own SIGINT behaviour, extended to SIGTERM (whose default
  would end the process at once: no log finished, no child stopped, no row kept).
- :func:`forward` passes a stop signal on to worker processes; :func:`stop_workers_on_signal`
  is a worker's initializer: a stop signal is noted, and every run that starts after it in
  that process starts stopped (:func:`latched`), so a worker told to stop starts nothing new
  (:func:`default_handling`: one that a stop signal ends); :func:`shield_forkserver` keeps
  multiprocessing's forkserver alive through a stop signal to the process group, so that a
  pool does not lose track of its workers.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}
"""128 + the signal number, the shell's convention for a process ended by that signal."""

_received: list[str] = []
_latch_from: int | None = None
"""Where the latch starts (an index into ``_received``): a stop signal noted from there on makes
every later run start stopped (:func:`latched`). None: no latch (a library caller's process)."""


def note(signum: int) -> str:
    """Records a stop signal; returns its name (``"SIGINT"``, ``"SIGTERM"``)."""
    name = signal.Signals(signum).name
    _received.append(name)
    return name


def received_since(mark: int) -> list[str]:
    """The stop signals noted after ``mark`` (a ``len(...)`` taken with :func:`mark`)."""
    return _received[mark:]


def mark() -> int:
    return len(_received)


def exit_code(default: str = "SIGINT") -> int:
    """130 or 143 for the latest stop signal noted (``default`` when none was)."""
    return EXIT_CODES[_received[-1] if _received else default]


_DEFAULTS = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
"""Python's own handling of each stop signal, before anyone installs a handler."""


def _handler(react=None):
    """The one stop-signal handler: notes the signal, then calls ``react(name)`` if given."""
    def handler(signum, _frame):
        name = note(signum)
        if react is not None:
            react(name)
    return handler


@contextlib.contextmanager
def handled(react=None, *, over_defaults_only: bool = False):
    """Within: SIGINT and SIGTERM are noted (:func:`note`) and passed to ``react(name)``, which may
    set a flag or raise; the handlers found are restored after. The one place the harness
    installs stop-signal handlers for a scope (the CLI's :func:`raising`, a run's
    ``runner.Interrupt``, a sweep's stop).

    Main thread only (elsewhere Python cannot install handlers: the caller's stay). With
    ``over_defaults_only``, a signal whose handler someone else set is left alone.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    handler = _handler(react)
    for sig in STOP_SIGNALS:
        if not over_defaults_only or signal.getsignal(sig) is _DEFAULTS[sig]:
            old[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def _raise(name: str):
    raise KeyboardInterrupt(name)


def raising():
    """Within: SIGINT and SIGTERM note themselves and raise KeyboardInterrupt (main thread only;
    a signal whose handler someone else set is left alone). Restored after."""
    return handled(_raise, over_defaults_only=True)


def last() -> int:
    """The latest stop signal noted, as a number (SIGINT when none was)."""
    return signal.Signals[_received[-1]] if _received else signal.SIGINT


def stop_workers_on_signal() -> None:
    """A pool worker's initializer: SIGINT and SIGTERM are noted (a run in flight sees them
    through its own handler, ``runner.Interrupt``) and latch: later runs start stopped."""
    global _latch_from
    _latch_from = 0
    for sig in STOP_SIGNALS:
        signal.signal(sig, _handler())


def default_handling() -> None:
    """A pool worker's initializer where a stop signal should end it (``harness compile``):
    Python's own handling of SIGINT (KeyboardInterrupt) and SIGTERM (death), whatever the
    worker inherited from its forkserver (:func:`shield_forkserver` ignores both)."""
    for sig, handler in _DEFAULTS.items():
        signal.signal(sig, handler)


@contextlib.contextmanager
def command():
    """One command of the CLI: within, stop signals raise KeyboardInterrupt (:func:`raising`)
    and latch (:func:`latched`), and the block's ``received`` list holds those noted within it.

    The latch is what makes a stop signal final even where its KeyboardInterrupt never reaches
    the command: third-party code swallows it (an optional import wrapped in ``except
    ImportError``, which is what a pybind11 module's interrupted initialization raises), and the
    command would go on to run to the end and exit 0. The signal is noted all the same, so the
    next run starts stopped (status interrupted: exit 130 / 143). Work that ran to its end
    despite the signal is complete, and its exit code says so.
    """
    global _latch_from
    before, start = _latch_from, mark()
    _latch_from = start if before is None else before
    scope = _Scope(start)
    try:
        with raising():
            yield scope
    finally:
        _latch_from = before


class _Scope:
    def __init__(self, start: int):
        self._start = start

    @property
    def received(self) -> list[str]:
        return received_since(self._start)


def latched() -> str | None:
    """Within a worker (``stop_workers_on_signal``) or a CLI command (:func:`command`) that got a
    stop signal: the first one's name; else None (the process is not told to stop)."""
    if _latch_from is None or len(_received) <= _latch_from:
        return None
    return _received[_latch_from]


def in_forkserver() -> bool:
    """Whether this process is multiprocessing's forkserver (known by the command line the
    standard library starts it with)."""
    return any(arg.startswith("from multiprocessing.forkserver import main") for arg in sys.orig_argv)


def shield_forkserver() -> None:
    """In multiprocessing's forkserver, while it imports its preload modules: SIGINT and SIGTERM
    ignored.

    A pool knows whether its workers live through the forkserver (each worker's exit status comes
    through it): killed by a SIGTERM to the whole process group (a batch scheduler's way), it
    takes that knowledge with it, the pool declares every worker dead while they run on, and they
    are orphaned. The standard library ignores SIGINT there only once its preload imports are
    done: a Ctrl-C during them printed a KeyboardInterrupt traceback and ended it. Ignoring costs
    nothing: the forkserver ends when the process that started it does (its pipe from it closes).
    Its workers inherit the dispositions until their initializer (``stop_workers_on_signal`` or
    ``default_handling``) installs theirs. Anywhere else, a no-op.
    """
    if in_forkserver():
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


_QUIET_EXIT: list = []


def quiet_exit() -> None:
    """Registers (once) an exit hook that ignores SIGINT and SIGTERM while the interpreter exits.

    By then the command is done, its output out and its exit code set; the interpreter's own
    tear-down takes moments during which its handlers are gone, and a stop signal (a second
    Ctrl-C, ``timeout`` firing as the command ends) would only replace that exit code with death
    by the signal. An exit hook runs before the interpreter resets its signal handlers, and an
    ignored signal stays ignored through that reset.
    """
    if _QUIET_EXIT:
        return
    import atexit

    atexit.register(ignore_from_now)
    _QUIET_EXIT.append(ignore_from_now)


def ignore_from_now() -> None:
    """SIGINT and SIGTERM ignored from here on (main thread only; elsewhere nothing changes): for
    exit hooks, once the command is done (:func:`quiet_exit`, ``pools.end_helpers``)."""
    for sig in STOP_SIGNALS:
        with contextlib.suppress(ValueError, OSError):
            signal.signal(sig, signal.SIG_IGN)


def forward(pids, signum: int = signal.SIGINT) -> None:
    """Sends ``signum`` to each process id (those gone already are skipped)."""
    for pid in pids:
        with contextlib.suppress(OSError, TypeError):
            os.kill(pid, signum)
