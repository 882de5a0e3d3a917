"""A plant: one compiled MuJoCo model together with its analytic twin and parameters.

``load_plant`` is the one way the harness gets a model: from the registered MJCF (optionally
with PyMJCF variant changes) or from a user's MJCF file, always validated against the named
analytic model and with the analytic parameters read back from the compiled model.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import hashlib
import json
import threading
from pathlib import Path
from types import ModuleType
from typing import Any

import mujoco
import numpy as np

from el_harness import models
from el_harness.errors import ModelError
from el_harness.inputs import one_line
from el_harness.models import base
from el_harness.models import contract as model_contract


@dataclasses.dataclass(frozen=True)
class Plant:
    """Immutable description of one plant (create an MjData per run from ``model``)."""

    name: str
    """Analytic model name (``two_link_arm`` or ``mass_on_car``)."""
    module: ModuleType
    """The analytic module (M, C, G, passive, kernels)."""
    model: mujoco.MjModel
    """Compiled engine model."""
    params: Any
    """The analytic parameters read back from ``model`` (the module's frozen ``Params``)."""
    xml: str
    """The exact MJCF text that was compiled (logged as an attachment)."""
    source: str
    """Where the MJCF came from: the registered file or a user's path, plus variant changes."""
    variant: dict = dataclasses.field(default_factory=dict)

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def xml_sha256(self) -> str:
        return hashlib.sha256(self.xml.encode()).hexdigest()


def load_plant(name: str, *, mjcf_path: str | Path | None = None, variant: dict | None = None,
               timestep: float | None = None, integrator: str | None = None, xml: str | None = None) -> Plant:
    """Loads, validates and pairs a model with its analytic twin.

    Args:
      name: registered analytic model name.
      mjcf_path: a user's MJCF to use instead of the registered file.
      variant: PyMJCF changes understood by the module's ``build`` (e.g. ``payload_mass``).
      timestep: overrides ``<option timestep>`` [s] when given.
      integrator: overrides ``<option integrator>`` (``Euler``, ``implicit``, ``implicitfast``, ``RK4``).
      xml: exact MJCF text to compile as is (e.g. a log's attachment); no variant is applied.

    Raises:
      InputError / ModelError: unknown name, unreadable MJCF, a model that does not fit.
    """
    module = models.get(name)
    variant = dict(variant or {})
    keys = tuple(model_contract.option(module, "VARIANT_KEYS"))
    unknown = sorted(set(variant) - set(keys))
    if unknown:
        raise ModelError(f"{name}: unknown variant key {unknown[0]!r} (known: {', '.join(keys) or 'none'})")
    if xml is not None:
        # Exactly this text, compiled as is (a log's attachment): no PyMJCF round trip.
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except Exception as exc:
            raise ModelError(f"the given MJCF text does not compile: {one_line(exc)}") from None
        if timestep is not None or integrator is not None:
            names = {v: k for k, v in INTEGRATORS.items()}
            set_integrator(model, integrator or names[int(model.opt.integrator)],
                           timestep if timestep is not None else model.opt.timestep)
        base.check_common(model, module.NAME, module.JOINTS, module.ACTUATED)
        return Plant(name=name, module=module, model=model, params=module.params_from_model(model), xml=xml,
                     source="MJCF text (from a log)", variant={})
    if mjcf_path is not None:
        base.compile_path(mjcf_path)  # MuJoCo's own message first, with its line.
        source = str(mjcf_path)
    else:
        source = str(module.XML_PATH)
    xml, assets = _built(name, module, mjcf_path, variant, timestep, integrator)
    model, params = _compiled(module, xml, assets)
    if variant:
        source += " with " + ", ".join(f"{k}={v}" for k, v in sorted(variant.items()))
    return Plant(name=name, module=module, model=model, params=params, xml=xml, source=source,
                 variant=variant)


_BUILT: collections.OrderedDict = collections.OrderedDict()
_BUILT_MAX = 64
"""MJCF text and assets of recent ``variant_root`` trees, by what determines them (``_built``)."""
_BUILT_LOCK = threading.Lock()


def _built(name: str, module: ModuleType, mjcf_path, variant: dict, timestep, integrator) -> tuple[str, dict]:
    """(MJCF text, assets) of ``variant_root``'s tree: the file parsed and the variant built once
    per process for each file content, variant and option overrides (PyMJCF's parse and build
    are most of a plant's load; compiling the text is a few per cent of it).

    Keyed on the module, the MJCF file's resolved path and a SHA-256 of its bytes (read at every
    call), so an edited file is parsed again. A file that names other files (``file=``: includes,
    meshes, textures) is parsed at every call: their contents are not in the key.
    """
    path = Path(mjcf_path) if mjcf_path is not None else Path(module.XML_PATH)
    try:
        data = path.read_bytes()
    except OSError:
        data = None  # variant_root reports it
    key = None
    if data is not None and b"file=" not in data:
        key = (module, str(path.resolve()), hashlib.sha256(data).hexdigest(),
               json.dumps(variant, sort_keys=True, default=repr), repr(timestep), repr(integrator))
        with _BUILT_LOCK:
            hit = _BUILT.get(key)
            if hit is not None:
                _BUILT.move_to_end(key)
                return hit
    root = variant_root(name, mjcf_path=mjcf_path, variant=variant, timestep=timestep,
                        integrator=integrator)
    built = (root.to_xml_string(), root.get_assets())
    if key is not None:
        with _BUILT_LOCK:
            _BUILT[key] = built
            while len(_BUILT) > _BUILT_MAX:
                _BUILT.popitem(last=False)
    return built


_COMPILED: collections.OrderedDict = collections.OrderedDict()
_COMPILED_MAX = 64
"""Compiled, checked models and their parameters by what determines them (``_compiled``)."""


def _compiled(module: ModuleType, xml: str, assets: dict) -> tuple[mujoco.MjModel, Any]:
    """(a new copy of the compiled model, its analytic parameters) of MJCF ``xml`` with ``assets``,
    compiled, checked (``base.check_common``: what the harness relies on in any plant, a plug-in's
    included) and read back once per process for each text: a run loads its two plants from
    the same few texts every time, and copying a model is a fraction of compiling it. Each
    caller gets its own copy, as it got its own compiled model before (the accuracy study
    changes a plant's integrator in place); the parameters are the module's frozen ``Params``."""
    key = (module, xml, tuple(sorted((k, hashlib.sha256(v).hexdigest()) for k, v in (assets or {}).items())))
    with _BUILT_LOCK:
        hit = _COMPILED.get(key)
        if hit is not None:
            _COMPILED.move_to_end(key)
    if hit is None:
        model = base.compile_text(xml, assets)
        base.check_common(model, module.NAME, module.JOINTS, module.ACTUATED)
        hit = (model, module.params_from_model(model))
        with _BUILT_LOCK:
            _COMPILED[key] = hit
            while len(_COMPILED) > _COMPILED_MAX:
                _COMPILED.popitem(last=False)
    return copy.copy(hit[0]), hit[1]


def variant_root(name: str, *, mjcf_path: str | Path | None = None, variant: dict | None = None,
                 timestep: float | None = None, integrator: str | None = None):
    """The PyMJCF tree ``load_plant`` compiles: the registered (or user's) MJCF with ``variant``
    applied and the ``<option>`` overrides set (arguments as for ``load_plant``).

    Returns:
      dm_control.mjcf.RootElement (``to_xml_string()`` is the plant's ``xml``).
    """
    module = models.get(name)
    root = base.load_root(mjcf_path) if mjcf_path is not None else None
    root = model_contract.build(module, root=root, **(variant or {}))
    if timestep is not None:
        root.option.timestep = timestep
    if integrator is not None:
        root.option.integrator = integrator
    return root


INTEGRATORS = {"Euler": mujoco.mjtIntegrator.mjINT_EULER, "RK4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


def set_integrator(model: mujoco.MjModel, integrator: str, timestep: float) -> None:
    """Sets integrator and timestep on a compiled model in place (validated)."""
    if integrator not in INTEGRATORS:
        raise ModelError(f"unknown integrator {integrator!r} (known: {', '.join(INTEGRATORS)})")
    if not np.isfinite(timestep) or timestep <= 0:
        raise ModelError(f"timestep must be a positive finite number, got {timestep!r}")
    model.opt.integrator = INTEGRATORS[integrator]
    model.opt.timestep = timestep
