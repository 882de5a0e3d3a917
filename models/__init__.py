"""Plant models: MJCF files paired with their analytic twins (one name per pair);
``models/contract.py`` is what each provides.

``get(name)`` takes a built-in's name (``NAMES``), a registered plug-in's, an installed entry
point's (group ``el_harness.plants``) or a reference (``module:attribute``,
``file.py:attribute``: ``el_harness.plugins``); ``register(plant)`` adds one from code.
"""


from __future__ import annotations

import el_harness._numba_cache  # noqa: F401  (before numba: source-keyed kernel cache)

from el_harness import plugins
from el_harness.models import contract

NAMES = ("two_link_arm", "mass_on_car")

_REGISTRY = plugins.Registry("plant", {n: f"el_harness.models.{n}" for n in NAMES}, contract,
                             "models/contract.py, docs/extending.md", "model")
get, register, tag, by_tag = _REGISTRY.get, _REGISTRY.register, _REGISTRY.tag, _REGISTRY.by_tag
reference, plugin_record, known = _REGISTRY.reference, _REGISTRY.record, _REGISTRY.known
