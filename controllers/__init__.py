"""Control laws, one per file; ``controllers/contract.py`` is what each provides."""


from __future__ import annotations

import el_harness._numba_cache  # noqa: F401  (before numba: source-keyed kernel cache)

import importlib
from types import ModuleType

from el_harness import _tags
from el_harness.errors import InputError

LAWS = {
    "nfctsm": "el_harness.controllers.nfctsm",
    "funnel-blr2018": "el_harness.controllers.funnel_blr2018",
    "funnel-bir2021": "el_harness.controllers.funnel_bir2021",
    "funnel-hackl2013": "el_harness.controllers.funnel_hackl2013",
    "computed-torque": "el_harness.controllers.computed_torque",
}

_BY_TAG: dict[type, ModuleType] = {}
_TAG: dict[int, tuple] = {}


def get(name: str) -> ModuleType:
    """The module of a registered law."""
    if not isinstance(name, str) or name not in LAWS:
        import difflib

        near = difflib.get_close_matches(str(name), list(LAWS), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise InputError(f"unknown controller law {name!r} (known: {', '.join(LAWS)}){hint}")
    return importlib.import_module(LAWS[name])


def tag(law) -> tuple:
    """The law's tag, what the compiled loops dispatch on (``el_harness._tags``)."""
    key = id(law)
    if key not in _TAG:
        cls = _tags.tag_class("law", law.NAME, _tags.sources_sha256(law))
        _BY_TAG[cls] = law
        _TAG[key] = cls(0)
    return _TAG[key]


def by_tag(cls: type):
    """The law whose tag class is ``cls`` (the compiled dispatch's lookup), or None."""
    return _BY_TAG.get(cls)
