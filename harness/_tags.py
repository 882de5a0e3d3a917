"""Compile-time identities of plants and laws: what the compiled loops dispatch on.

The compiled loops take a plant's and a law's *tag*, a value whose numba type is unique to
that plant or law (a one-field named tuple of its own class). numba compiles each loop once
per pair of tag types, with calls to that pair's kernels: a plug-in costs per step what a
built-in does, and there is no id that could select another law's physics.

The class name carries a hash of the plant's or law's source files, and numba's on-disk cache
keys a compiled loop on its argument types: an edited plant or law gets a new class, so no loop
compiled against its old source is ever loaded (numba itself only watches the file of the
function it caches, not those of the kernels it inlined). Entries of the cache compiled for
a class that no longer exists read back as placeholders (``__getattr__``) that match nothing.

A pure-Python law (``PYTHON``, ``controllers/contract.py``) has none of its code compiled into
the loops, which look its functions up at each call: its class carries a hash of what the
loops do take from it (``contract.compiled_sha256``), so its edits compile nothing anew.
"""

from __future__ import annotations

import collections
import re

_LIVE: dict[str, type] = {}


def tag_class(kind: str, name: str, source_sha256: str) -> type:
    """The tag class of a plant (``kind="plant"``) or law (``"law"``) ``name`` whose sources
    hash to ``source_sha256``; one class per (kind, name, hash) in a process."""
    ident = re.sub(r"\W", "_", name)
    cls_name = f"{kind}_{ident}_{source_sha256[:16]}"
    cls = _LIVE.get(cls_name)
    if cls is None:
        cls = collections.namedtuple(cls_name, ["unused"], module=__name__)
        _LIVE[cls_name] = cls
        globals()[cls_name] = cls  # pickled by reference in numba's cache index
    return cls


def forget(cls: type) -> None:
    """Drops the tag class ``cls`` from this process, as a process that never made it (a new
    process reading a cache entry compiled for it gets a placeholder, ``__getattr__``)."""
    _LIVE.pop(cls.__name__, None)
    globals().pop(cls.__name__, None)


def __getattr__(name: str):
    if name.startswith("__") or not re.fullmatch(r"(plant|law)_\w+_[0-9a-f]{16}", name):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    # A class named in an index entry compiled against sources that have since changed.
    cls = collections.namedtuple(name, ["unused"], module=__name__)
    globals()[name] = cls
    return cls


def sources_sha256(module) -> str:
    """SHA-256 of the source files a plant's or law's kernels may come from
    (``plugins.source_set``: the module's file, or every ``*.py`` of its top-level package);
    a built-in's: its module's source closure (``_numba_cache.closure_sha256``: the file and
    the harness modules it imports), so that an edit of one built-in law or plant makes new
    tags for it alone."""
    import sys
    from pathlib import Path

    from el_harness import plugins

    import types

    name = module.__name__ if isinstance(module, types.ModuleType) else getattr(module, "__module__", "") or ""
    if name.startswith("el_harness."):
        from el_harness import _numba_cache

        return _numba_cache.closure_sha256(name)
    mod = module if isinstance(module, types.ModuleType) else sys.modules.get(name)
    file = getattr(mod, "__file__", None)
    if file is None:
        raise ValueError(f"{module!r} has no source file")
    top = sys.modules.get(name.split(".")[0]) if "." in name else mod
    top_file = getattr(top, "__file__", None)
    top_init = Path(top_file) if top_file and Path(top_file).name == "__init__.py" else None
    return plugins.files_sha256(*plugins.source_set(Path(file), top_init))


def forwarder(target, params: str, args: str | None):
    """An overload implementation ``def impl(<params>): return target(<args>)`` (``args`` None:
    ``return target``, a constant), with ``target`` (a plant's or law's compiled kernel) a
    global of the new function rather than a closure variable.

    The dispatch's overloads are compiled as functions of their own (inline="never") and
    inlined by LLVM (forceinline), with the kernel inlined into them: numba's IR-level
    inlining of an overload into the loop, with the kernel inlined into that, lost a kernel's
    last write before its final return (the nfctsm kernel's ż of θ̂ came out 0;
    tests/test_dispatch.py checks every law), and a real call cost a few tens of ns per
    control evaluation on the loops' borrowed views (``bench/dispatch_bench.py``).
    """
    namespace = {"target": target}
    body = "target" if args is None else f"target({args})"
    exec(f"def impl({params}):\n    return {body}\n", namespace)  # noqa: S102 (our own text)
    return namespace["impl"]
