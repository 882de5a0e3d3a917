"""How a run ended: the one set of outcomes every backend, log, sweep row and exit code uses.

A ``Status`` is a ``str`` (``enum.StrEnum``): JSON, CSV, f-strings and the logs' run records
write its value (``"completed"``, ...), so logs and tables hold plain strings, and a string
read back from one compares equal to its member.
"""

from __future__ import annotations

import enum


class Status(enum.StrEnum):
    """The outcome of a run."""

    COMPLETED = "completed"
    """Reached the end of the scenario's horizon."""
    DIVERGED = "diverged"
    """Stopped early: non-finite state or input, a MuJoCo warning or error, time not
    advancing, or |u| past the divergence guard."""
    BOUNDARY = "boundary"
    """Stopped early: the law's gain denominator reached zero (its margin <= 0)."""
    INTERRUPTED = "interrupted"
    """Stopped early by SIGINT or SIGTERM; a rerun runs it again."""
    ERROR = "error"
    """No result: the run raised (bad input, a law that raised); a sweep row or run record only."""



SALVAGED = "salvaged"
"""Not an outcome of a run: the status :func:`el_harness.log.recover` writes into a surviving
run record whose data are not all there (the recorded outcome moves to ``recorded_status``).
A plain string, not a ``Status``: a salvaged log is never a run's result, and
``Status(SALVAGED)`` raises."""
