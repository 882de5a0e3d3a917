"""Progress of a long command on stderr: a bar on a terminal, a line every ~10 s elsewhere.

On a terminal, after ``DELAY_S`` (a short command shows nothing), one line redrawn in place:
``what [#######.......]  42.0 %  12 s, ~17 s left (detail)``. Off a terminal (CI logs,
pipes, files) a redrawn line would be one endless line, so a whole line is written every
``INTERVAL_S`` instead: ``harness: what: 42.0 % (detail), 12 s so far, ~17 s left``. A
ticker thread keeps that cadence between the command's own updates (a sweep's batch may
take a minute); while numba compiles, its own line (``el_harness._compiling``) has stderr,
and the estimate of what is left leaves compile time out.

Hand-written rather than tqdm: tqdm off a terminal still redraws with carriage returns
(``mininterval`` only slows them), which is the endless line; a timed whole line needs
neither its bar nor its formatting. Commands start a ``Progress`` only after their input is
checked, so bad input still fails with exactly one line.
"""

from __future__ import annotations

import sys
import threading
import time

from el_harness import _compiling

DELAY_S = 2.0
"""On a terminal, nothing for a command done sooner than this."""
INTERVAL_S = 10.0
"""Off a terminal, a line this often."""
REDRAW_S = 0.1
"""On a terminal, the bar is redrawn at most this often."""
ESTIMATE_FROM = 0.01
"""The fraction done from which the time left is estimated."""


def _duration(s: float) -> str:
    if s < 60:
        return f"{s:.0f} s"
    m, s = divmod(int(round(s)), 60)
    return f"{m} min {s:02d} s" if m < 60 else f"{m // 60} h {m % 60:02d} min"


class Progress:
    """``update(fraction, detail)`` (or call it) as work proceeds; ``close()``, or the end of
    the ``with`` block, when it is done."""

    def __init__(self, what: str, stream=None, *, tty: bool | None = None, interval: float | None = None):
        self.what = what
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.interval = INTERVAL_S if interval is None else interval
        self.t0 = time.monotonic()
        self.compiled0 = _compiling.total()
        self.fraction, self.detail = 0.0, ""
        self._lock = threading.Lock()
        self._last_draw = -1.0
        self._drawn = 0
        self._next_line = self.t0 + self.interval
        self._stop = threading.Event()
        self._ticker = threading.Thread(target=self._tick, daemon=True)
        self._ticker.start()

    def __call__(self, fraction: float, detail: str = "") -> None:
        self.update(fraction, detail)

    def update(self, fraction: float, detail: str = "") -> None:
        with self._lock:
            self.fraction, self.detail = min(max(float(fraction), 0.0), 1.0), detail
        self._show(force=False)

    def _tick(self) -> None:
        while not self._stop.wait(REDRAW_S if self.tty else min(1.0, self.interval / 4)):
            self._show(force=False)

    def _show(self, force: bool) -> None:
        if _compiling.busy():
            return
        with self._lock:
            now = time.monotonic()
            elapsed = now - self.t0
            working = elapsed - (_compiling.total() - self.compiled0)
            f = self.fraction
            # An estimate from under a percent of the work says nothing (an ODE run's first
            # block is its stiffest stretch): none until there is a percent done.
            left = f", ~{_duration(working / f * (1.0 - f))} left" if ESTIMATE_FROM <= f < 1.0 else ""
            detail = f" ({self.detail})" if self.detail else ""
            if self.tty:
                if elapsed < DELAY_S or (now - self._last_draw < REDRAW_S and not force):
                    return
                self._last_draw = now
                n = int(30 * f)
                text = f"{self.what} [{'#' * n}{'.' * (30 - n)}] {100 * f:5.1f} %  {_duration(elapsed)}{left}{detail}"
                self.stream.write("\r" + text + " " * max(0, self._drawn - len(text)))
                self._drawn = len(text)
            else:
                if now < self._next_line and not force:
                    return
                self._next_line = now + self.interval
                self.stream.write(f"harness: {self.what}: {100 * f:.1f} %{detail}, {_duration(elapsed)} so far{left}\n")
            self.stream.flush()

    def close(self) -> None:
        """Stops the ticker and clears the bar on a terminal (the command's own output follows)."""
        self._stop.set()
        self._ticker.join()
        with self._lock:
            if self.tty and self._drawn:
                self.stream.write("\r" + " " * self._drawn + "\r")
                self.stream.flush()
                self._drawn = 0

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
