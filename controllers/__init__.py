"""Control laws, one per file (see ``controllers/base.py`` for what each provides)."""


from __future__ import annotations

import el_harness._numba_cache  # noqa: F401  (before numba: source-keyed kernel cache)

import importlib
from types import ModuleType

from el_harness.errors import InputError

LAWS = {
    "nfctsm": "el_harness.controllers.nfctsm",
    "funnel-blr2018": "el_harness.controllers.funnel_blr2018",
    "funnel-bir2021": "el_harness.controllers.funnel_bir2021",
    "funnel-hackl2013": "el_harness.controllers.funnel_hackl2013",
    "computed-torque": "el_harness.controllers.computed_torque",
}


def get(name: str) -> ModuleType:
    """The module of a registered law."""
    if not isinstance(name, str) or name not in LAWS:
        import difflib

        near = difflib.get_close_matches(str(name), list(LAWS), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise InputError(f"unknown controller law {name!r} (known: {', '.join(LAWS)}){hint}")
    return importlib.import_module(LAWS[name])
