"""A line on stderr while numba compiles, and the time compiling took.

numba compiles a loop the first time it runs for a (plant, law) pair and caches it on disk
(``el_harness._numba_cache``); a cold compile of a loop takes seconds, which a user would
otherwise sit through in silence and which would count in a run's measured speed. numba
reports compiles, not cache loads, as ``numba:compile`` events; ``install`` listens to them:

- a compile that is still going after ``QUIET_S`` prints ``harness: compiling <what> ...``
  and, when it ends, its duration and that it is cached, on the same line;
- ``total()`` is the seconds spent compiling in this process so far, which the runner
  subtracts from a run's wall time and reports on its own (``compile_time``).

Only the outermost compile of a nest is timed (a loop compiles the kernels it calls).
"""

from __future__ import annotations

import re
import sys
import threading
import time

QUIET_S = 1.0
"""A compile shorter than this says nothing (a small kernel; loading from the cache is faster still)."""

_NAMES = {"run_block": "the engine loop", "rhs_analytic": "the analytic right-hand side",
          "rhs_engine": "the engine-ode right-hand side", "run_steps": "the batched engine pass",
          "pre_step": "the batched engine pass", "_engine_loop": "the cross-check's engine loop"}
_TAG = re.compile(r"(plant|law)_(\w+)_[0-9a-f]{16}")

_lock = threading.Lock()
_state = {"depth": 0, "total": 0.0, "start": 0.0, "said": False, "timer": None, "whole_lines": False}


def whole_lines() -> None:
    """Say each compile in one line written when it ends (processes sharing a stderr, whose
    half-lines would interleave)."""
    _state["whole_lines"] = True


def says_whole_lines() -> bool:
    """Whether this process says its compiles in whole lines (:func:`whole_lines`)."""
    return _state["whole_lines"]


def busy() -> bool:
    """Whether a compile is running now (its line, not a progress line, has stderr)."""
    return _state["depth"] > 0


def total() -> float:
    """Seconds this process spent compiling (outermost compiles only)."""
    with _lock:
        extra = time.perf_counter() - _state["start"] if _state["depth"] else 0.0
        return _state["total"] + extra


def describe(dispatcher, args) -> str:
    """What a compile is for, in words: the function and the plant and law its tags name."""
    fn = dispatcher.py_func
    what = _NAMES.get(fn.__name__, f"{fn.__module__}.{fn.__qualname__}")
    tags = {}
    todo = list(args)
    while todo:  # the tags sit inside the argument bundles (named tuples of named tuples)
        a = todo.pop()
        cls = getattr(a, "instance_class", None)
        m = _TAG.fullmatch(getattr(cls, "__name__", "")) if cls is not None else None
        if m:
            tags[m.group(1)] = m.group(2)
        elif cls is not None:
            todo.extend(getattr(a, "types", ()))
    if tags:
        what += " for " + " × ".join(tags[k] for k in ("plant", "law") if k in tags)
    return what


def _line(what: str) -> str:
    return f"harness: compiling {what} (numba; once, cached afterwards) ..."


def _speak(what: str, started: float, stop: threading.Event) -> None:
    if stop.wait(QUIET_S):
        return
    with _lock:
        if _state["start"] != started:
            return
        _state["said"] = what
    if not _state["whole_lines"]:
        sys.stderr.write(_line(what))
        sys.stderr.flush()


def _on_start(event) -> None:
    with _lock:
        _state["depth"] += 1
        if _state["depth"] != 1:
            return
        _state["start"] = started = time.perf_counter()
        _state["said"] = False
        data = event.data or {}
        stop = threading.Event()
        _state["timer"] = stop
    what = describe(data.get("dispatcher"), data.get("args", ())) if data.get("dispatcher") else "a kernel"
    threading.Thread(target=_speak, args=(what, started, stop), daemon=True).start()


def _on_end(event) -> None:
    with _lock:
        _state["depth"] -= 1
        if _state["depth"] != 0:
            return
        dt = time.perf_counter() - _state["start"]
        _state["total"] += dt
        _state["timer"].set()
        said = _state["said"]
    if said:
        sys.stderr.write(f"{_line(said) if _state['whole_lines'] else ''} {dt:.1f} s\n")
        sys.stderr.flush()


_installed = False


def install() -> None:
    """Listens to numba's compile events (once per process)."""
    global _installed
    if _installed:
        return
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev):
            _on_start(ev)

        def on_end(self, ev):
            _on_end(ev)

    event.register("numba:compile", _Listener())
    _installed = True
