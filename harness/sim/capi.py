"""MuJoCo's C functions callable from compiled (numba) loops, and raw views of MjData.

A Python loop around the engine's step adds about as much again as the step itself
(attribute lookups, small numpy assignments). The harness's hot loops (cross-check states,
closed-loop steps) therefore run inside numba functions that call ``mj_step``,
``mj_forward``, ``mj_inverse`` and ``mj_fullM`` directly through ctypes function pointers
of the same ``libmujoco`` the Python bindings use, on the same ``MjModel``/``MjData``.

That library is found in the ``mujoco`` package folder, where the wheels install it beside the
bindings' extension modules, under the name those modules link against on each system
(``LIBRARY_NAMES``: ``libmujoco.so.<version>`` on Linux, ``libmujoco.<version>.dylib`` on macOS,
``mujoco.dll`` on Windows); anything else is one line (``InstallError``) naming what was looked
for and where.

``engine_timers_off`` switches off MuJoCo's profiling timers for the harness's own runs:
the Python bindings install a ``mjcb_time`` callback (a clock read at every stage of every
step, for ``MjData.timer``), a large share of a small model's step (docs/architecture.md,
``bench/batch_bench.py``) that never changes a result. The harness reads no timer.

``time_view`` gives a writable float64 view of ``mjData.time`` (MuJoCo's Python bindings
expose it only as a Python float), so compiled loops can detect the engine's silent reset
(time jumps back to 0). Its address is derived from ``mjData.energy``, which follows
``time`` in the struct, and verified against the bindings with a sentinel at load time.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import platform
import threading

import mujoco
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

LIBRARY_NAMES = {"Linux": "libmujoco.so.{version}", "Darwin": "libmujoco.{version}.dylib", "Windows": "mujoco.dll"}
"""``platform.system()`` -> the file name of MuJoCo's shared library that the bindings' extension
modules link against, as the mujoco wheels install it beside them in the package folder
(``tests/data/mujoco_wheels.toml`` holds what the 4.0.1 wheels install and link)."""


def library_file(entries, system: str, version: str, folder="the mujoco package folder") -> str:
    """The name of MuJoCo's shared library among ``entries`` (a folder's file names) on ``system``.

    Raises:
      InstallError: one line naming the file looked for (or the systems known) and ``folder``.
    """
    from el_harness.errors import InstallError

    pattern = LIBRARY_NAMES.get(system)
    if pattern is None:
        known = ", ".join(f"{s} {p.format(version='<version>')}" for s, p in LIBRARY_NAMES.items())
        raise InstallError(f"MuJoCo's shared library: no known file name on {system or 'this system'} "
                           f"(known: {known}); looked in {folder}")
    name = pattern.format(version=version)
    if name not in set(entries):
        raise InstallError(f"MuJoCo's shared library not found: looked for {name} (MuJoCo {version} on {system}) "
                           f"in {folder}; reinstall the pinned mujoco (pip install --force-reinstall mujoco=={version})")
    return name


def library_path() -> str:
    """The path of the libmujoco the Python bindings link against, in their package folder.

    Raises:
      InstallError: the folder cannot be listed or holds no file of this system's name.
    """
    from el_harness.errors import InstallError

    folder = os.path.dirname(mujoco.__file__)
    try:
        entries = os.listdir(folder)
    except OSError as exc:
        raise InstallError(f"MuJoCo's shared library: cannot list {folder}: {exc.strerror or exc}") from None
    return os.path.join(folder, library_file(entries, platform.system(), mujoco.__version__, folder))


def load_library() -> ctypes.CDLL:
    """The libmujoco the Python bindings loaded (:func:`library_path`), opened a second time.

    On Linux the file must be one this process has already loaded (``RTLD_NOLOAD``): a second
    copy of the library would hold its own ``mjcb_time`` and its own code, not the bindings'.
    Elsewhere the name alone decides (the check is tested only where it can run here).

    Raises:
      InstallError: no such file, or (Linux) a file the bindings did not load.
    """
    from el_harness.errors import InstallError

    path = library_path()
    noload = os.RTLD_NOLOAD if platform.system() == "Linux" else 0
    try:
        return ctypes.CDLL(path, mode=ctypes.DEFAULT_MODE | noload)
    except OSError as exc:
        why = "is not the library the mujoco bindings loaded" if noload else "does not load"
        raise InstallError(f"MuJoCo's shared library {path} {why} ({' '.join(str(exc).split())})") from None


LIBRARY_PATH = library_path()
"""The file :data:`LIBRARY` was opened from (the bindings' own copy)."""
LIBRARY = load_library()
"""MuJoCo's shared library, the bindings' copy: where the function addresses below come from."""


def _addr(name: str) -> int:
    return int(ctypes.cast(getattr(LIBRARY, name), ctypes.c_void_p).value)


# Function addresses, passed to compiled loops as plain integers (keeps them cacheable: a
# ctypes object inside a numba function would pin this process's addresses into the cache).
MJ_STEP = _addr("mj_step")
MJ_FORWARD = _addr("mj_forward")
MJ_INVERSE = _addr("mj_inverse")
MJ_FULLM = _addr("mj_fullM")


@intrinsic
def call2(typingctx, fptr, a, b):
    """Calls ``void f(void*, void*)`` at address ``fptr`` (e.g. mj_step(m, d))."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], i8p), builder.inttoptr(args[2], i8p)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def call3(typingctx, fptr, a, b, c):
    """Calls ``void f(void*, void*, void*)`` at address ``fptr`` (e.g. mj_fullM(m, d, dst))."""
    sig = types.void(types.int64, types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p, i8p])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(a, i8p) for a in args[1:]])
        return context.get_dummy_value()

    return sig, codegen


_timer_slot = ctypes.c_void_p.in_dll(LIBRARY, "mjcb_time")
_timer_lock = threading.Lock()
_timer_depth = 0
_timer_saved = None
_keep_timers = False


def require_jit(what: str) -> None:
    """InputError when numba's JIT is off (``NUMBA_DISABLE_JIT=1``): the loops that call
    MuJoCo through this module's intrinsics cannot run as plain Python. Checked before a log
    or a result exists, so such a run leaves nothing that looks finished."""
    import numba

    if numba.config.DISABLE_JIT:
        from el_harness.errors import InputError

        raise InputError(f"{what} needs numba's compiler, and NUMBA_DISABLE_JIT=1 is set: the compiled loops "
                         f"call MuJoCo's C API and cannot run as Python (unset it; the analytic backend runs without)")


@contextlib.contextmanager
def engine_timers_kept():
    """Within: ``engine_timers_off`` does nothing (benchmarks: the harness on MuJoCo's default)."""
    global _keep_timers
    saved, _keep_timers = _keep_timers, True
    try:
        yield
    finally:
        _keep_timers = saved


@contextlib.contextmanager
def engine_timers_off():
    """Within: MuJoCo's ``mjcb_time`` is null, so the engine reads no clock (``MjData.timer`` stays 0).

    Re-entrant and thread-safe (a count: the first entry saves the callback, the last exit
    restores it), so runs inside runs, sweeps on threads and a user's own timer callback all
    see the callback they set once the outermost harness call returns.
    """
    global _timer_depth, _timer_saved
    if _keep_timers:
        yield
        return
    with _timer_lock:
        if _timer_depth == 0:
            _timer_saved = _timer_slot.value
            _timer_slot.value = None
        _timer_depth += 1
    try:
        yield
    finally:
        with _timer_lock:
            _timer_depth -= 1
            if _timer_depth == 0:
                _timer_slot.value = _timer_saved
                _timer_saved = None


def timer_callback() -> int | None:
    """The address of MuJoCo's ``mjcb_time`` callback now: the bindings' own outside the harness's
    runs, None while :func:`engine_timers_off` holds (what the timer tests observe)."""
    return _timer_slot.value


def address(obj) -> int:
    """Raw pointer of an MjModel or MjData."""
    return int(obj._address)


def array_address(arr: np.ndarray) -> int:
    return int(arr.__array_interface__["data"][0])


def time_view(data: mujoco.MjData) -> np.ndarray:
    """A (1,) float64 array aliasing ``data.time``; valid while ``data`` lives.

    Raises:
      RuntimeError: the struct layout is not the one this module expects (other MuJoCo).
    """
    addr = array_address(data.energy) - 8
    view = np.frombuffer((ctypes.c_double * 1).from_address(addr), dtype=np.float64)
    saved = data.time
    try:
        for sentinel in (1234.5678, -0.25):
            data.time = sentinel
            if view[0] != sentinel:
                raise RuntimeError("mjData.time is not where el_harness.sim.capi expects it "
                                   f"(MuJoCo {mujoco.__version__}); the pinned version is required")
    finally:
        data.time = saved
    return view
