"""Plant models: MJCF files paired with their analytic twins (one name per pair)."""


from __future__ import annotations

import el_harness._numba_cache  # noqa: F401  (before numba: source-keyed kernel cache)

import importlib
from types import ModuleType

from el_harness import _tags
from el_harness.errors import InputError

NAMES = ("two_link_arm", "mass_on_car")


def get(name: str) -> ModuleType:
    """The analytic module of a registered model (``el_harness.models.two_link_arm``, ...)."""
    if not isinstance(name, str) or name not in NAMES:
        import difflib

        near = difflib.get_close_matches(str(name), NAMES, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise InputError(f"unknown model {name!r} (known: {', '.join(NAMES)}){hint}")
    return importlib.import_module(f"el_harness.models.{name}")


_BY_TAG: dict[type, ModuleType] = {}
_TAG: dict[int, tuple] = {}


def tag(module) -> tuple:
    """The plant's tag, what the compiled loops dispatch on (``el_harness._tags``)."""
    key = id(module)
    if key not in _TAG:
        cls = _tags.tag_class("plant", module.NAME, _tags.sources_sha256(module))
        _BY_TAG[cls] = module
        _TAG[key] = cls(0)
    return _TAG[key]


def by_tag(cls: type):
    """The plant whose tag class is ``cls`` (the compiled dispatch's lookup), or None."""
    return _BY_TAG.get(cls)
