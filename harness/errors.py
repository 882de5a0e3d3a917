"""The harness's own exception types.

Every error a user can cause (bad input, a model that does not fit, a damaged log) is a
``HarnessError`` with a one-line message; the CLI prints it and exits with ``exit_code``.
"""

from __future__ import annotations


class HarnessError(Exception):
    """Base class: a problem the harness reports in one line, never as a traceback."""

    exit_code = 2


class InputError(HarnessError):
    """Bad user input: unknown name, out-of-range value, unreadable file."""


class ModelError(InputError):
    """An MJCF that does not load, or loads but does not fit its analytic model."""


class InvalidParameter(InputError):
    """A controller, disturbance or scenario parameter outside its allowed range."""


class EngineError(HarnessError):
    """MuJoCo raised a warning (it would otherwise reset the state silently)."""

    exit_code = 1


class OutputError(HarnessError):
    """Standard output cannot be written (closed pipe, full device): the result cannot be shown."""


class LogError(HarnessError):
    """A log that cannot be written or read: damaged, truncated, not an MCAP."""


class InstallError(HarnessError):
    """The installation lacks what the harness needs from a dependency (MuJoCo's shared library)."""
