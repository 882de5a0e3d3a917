"""The contract of a plant: an MJCF model and its analytic twin, one name for the pair.

A plant is a module (or any object with these attributes) registered by name (built-ins in
``el_harness.models.NAMES``; a plug-in through an entry point or a ``module:attribute``
reference, see docs/extending.md). The MJCF is the single source of the physical
parameters: the twin reads them back from the *compiled* model (``params_from_model``), so a
variant or a user's MJCF carries its twin along. Required:

- ``NAME`` (str); ``XML_PATH`` (path of the MJCF file);
- ``JOINTS``: ((joint name, ``mujoco.mjtJoint``), ...) in qpos order; ``ACTUATED``: the
  joint names driven by a motor (gear 1), in ctrl order; ``NV`` (degrees of freedom);
- ``QPOS0``, ``QVEL0``: the scenarios' default initial state;
- ``REFERENCE``: the default reference, ``{"kind": "sinusoid", "amplitude": [...],
  "omega": [...], "phase": [...], "offset": [...]}``, one entry per output (its length is ny);
- ``Params``: a frozen dataclass of the twin's parameters with ``as_array()`` (one float
  array for the kernels); ``params_from_model(model) -> Params``;
- ``output_kernel(par, q, qvel, y, ydot, f, binv)``: numba-compiled; the output y = h(q),
  ẏ, and the output dynamics ÿ = f + B_y u as f (ny,) and B_y⁻¹ (nu, ny);
- ``dynamics_kernel(par, q, qvel, M, c, g, p)``: numba-compiled; M(q), C(q, q̇) q̇, G(q)
  and the passive forces p (springs, dampers) with M q̈ + c + g = p + B u + D;
- ``terms(q, qvel, params) -> (M, c, g, p)`` over a batch of states (n, nv), and ``M(q,
  params)``, ``C(q, qvel, params)`` (the Coriolis matrix, for the skew check): what
  ``harness validate`` compares with the engine.

Optional (default):

- ``VARIANT_KEYS`` (()) and ``build(*, root=None, **variant)`` (the MJCF at ``XML_PATH``,
  or ``root``, unchanged): PyMJCF variants a scenario can name in ``[model]`` and
  ``[disturbance.mismatch]``;
- ``SAMPLE_SCALE``, ``FORCE_SCALE`` (derived from the model's masses, lengths and limits:
  ``validate.checks.derived_scales``): the cross-check's state ranges and probe forces;
- ``DRIFT_QPOS0`` (None: no energy-drift study);
- ``NEGATIVE_CONTROL_PARAM`` ({}), ``C_negative_control`` and ``C_CONTROL_DESCRIPTION``
  (None): what the negative controls of ``harness validate`` perturb;
- ``MASS_SCALE_BODIES``, ``mass_scales``, ``scale_masses`` (none): a ``mass_scale`` variant
  a batched sweep can apply without recompiling.
"""

from __future__ import annotations

from typing import Any, Protocol

class Plant(Protocol):
    """The attributes a plant provides (see the module docstring for each)."""

    NAME: str
    XML_PATH: Any
    JOINTS: tuple
    ACTUATED: tuple
    NV: int
    QPOS0: tuple
    QVEL0: tuple
    REFERENCE: dict
    Params: type
    output_kernel: Any
    dynamics_kernel: Any

    def params_from_model(self, model) -> Any: ...
    def terms(self, q, qvel, params) -> tuple: ...
    def M(self, q, params) -> Any: ...
    def C(self, q, qvel, params) -> Any: ...


REQUIRED = ("NAME", "XML_PATH", "JOINTS", "ACTUATED", "NV", "QPOS0", "QVEL0", "REFERENCE", "Params",
            "params_from_model", "output_kernel", "dynamics_kernel", "terms", "M", "C")
COMPILED = ("output_kernel", "dynamics_kernel")
OPTIONAL = {"VARIANT_KEYS": (), "DRIFT_QPOS0": None, "NEGATIVE_CONTROL_PARAM": {}, "C_negative_control": None,
            "C_CONTROL_DESCRIPTION": None}


def missing(plant) -> list[str]:
    """The required names ``plant`` lacks, and the compiled ones that are not numba functions."""
    gone = [n for n in REQUIRED if not hasattr(plant, n)]
    for n in COMPILED:
        if hasattr(plant, n) and not hasattr(getattr(plant, n), "py_func"):
            gone.append(f"{n} (must be numba-compiled: @numba.njit)")
    return gone


def option(plant, name: str):
    """An optional attribute of ``plant``, or its default."""
    return getattr(plant, name, OPTIONAL[name])


def build(plant, *, root=None, **variant):
    """The plant's PyMJCF tree with ``variant`` applied (its own ``build``, or the MJCF as is)."""
    if hasattr(plant, "build"):
        return plant.build(root=root, **variant)
    if variant:
        from el_harness.errors import InputError

        raise InputError(f"{plant.NAME}: no variant keys (got {', '.join(sorted(variant))})")
    from el_harness.models import base

    return root if root is not None else base.load_root(plant.XML_PATH)
