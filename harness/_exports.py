"""A package's public surface, loaded at first use.

Each subpackage's ``__init__`` names what a user imports from it; the module holding a name
is imported only when the name is first used, so ``from el_harness.sim import Scenario``
does not load MuJoCo and the compiled kernels, and a subpackage's modules can import each
other without going through their ``__init__`` first.
"""

from __future__ import annotations

import importlib
import sys


def lazy(package: str, names: dict[str, str]):
    """``(__getattr__, __dir__, __all__)`` for ``package``: ``names`` maps each public name to
    the submodule (relative to ``package``) that defines it."""

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{names[name]}"), name)

    def __dir__():
        return sorted(set(names) | set(vars(sys.modules[package])))

    return __getattr__, __dir__, sorted(names)
