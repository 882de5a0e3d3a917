"""Control laws, one per file; ``controllers/contract.py`` is what each provides.

``get(name)`` takes a built-in's name (``LAWS``), a registered plug-in's, an installed entry
point's (group ``el_harness.laws``) or a reference (``module:attribute``, ``file.py:attribute``:
``el_harness.plugins``); ``register(law)`` adds one from code.
"""


from __future__ import annotations

import el_harness._numba_cache  # noqa: F401  (before numba: source-keyed kernel cache)

from el_harness import plugins
from el_harness.controllers import contract

LAWS = {
    "nfctsm": "el_harness.controllers.nfctsm",
    "funnel-blr2018": "el_harness.controllers.funnel_blr2018",
    "funnel-bir2021": "el_harness.controllers.funnel_bir2021",
    "funnel-hackl2013": "el_harness.controllers.funnel_hackl2013",
    "computed-torque": "el_harness.controllers.computed_torque",
}

_REGISTRY = plugins.Registry("law", LAWS, contract, "controllers/contract.py, docs/extending.md", "controller law")
get, register, tag, by_tag = _REGISTRY.get, _REGISTRY.register, _REGISTRY.tag, _REGISTRY.by_tag
reference, plugin_record, known = _REGISTRY.reference, _REGISTRY.record, _REGISTRY.known
