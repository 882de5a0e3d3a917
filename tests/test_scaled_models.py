"""Every check is right at every scale: the built-in models from 1 g / 5 cm to 100 kg / 5 m.

Before tolerances were relative to the model's own magnitudes, a correct 50 g / 10 cm arm
failed ``mass_matrix`` (its negative control could not be seen under a floor of 1 SI unit)
and aborted with BADQACC in the power balance (fixed 20 N m probe forces), and a 100 kg / 5 m
arm failed the power balance. Here, per model and scale:

- every check passes and its own negative control fails;
- an independent perturbation of 2 × each check's detection threshold (tolerance × scale,
  added to the engine's side, to C, or a real unmodelled fluid drag for the power balance)
  fails that check;
- an unmodelled armature of 0.1 % of M fails the mass-matrix and inverse-dynamics checks.

The grid is the four corners of (mass 1e-3…100) × (length 0.05…5) and the nominal model, for
the arm and the car (10 plants, ~64 states each, to stay within the suite's time budget).
That is enough: the dynamics are homogeneous in mass and length (M ∝ μλ², gravity ∝ μλ, the
car's M ∝ μ), so relative to the model's own scales only the quantities that do *not* scale
(the 1e-9 kg m² tip inertias, gravity, the car's k and d, the timestep) change between
scales, monotonically in μ and λ: their extreme ratios are at the corners, and the corners
mix small mass with large length and the reverse.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from el_harness.sim.plant import load_plant
from el_harness.validate import checks, crosscheck, identities
from el_harness.validate.checks import CONTROL_MULTIPLE

SCALES = [(1e-3, 0.05), (1e-3, 5.0), (1.0, 1.0), (100.0, 0.05), (100.0, 5.0)]
SAMPLES = 64  # the checks' maxima settle within a few dozen states on these 2-dof models
SEED = 3
CASES = [(m, ms, ls) for m in ("two_link_arm", "mass_on_car") for ms, ls in SCALES]


def _id(case):
    m, ms, ls = case
    return f"{m}-mass{ms:g}-length{ls:g}"


def _plant(model, mass, length):
    variant = {} if (mass, length) == (1.0, 1.0) else {"mass_scale": mass, "length_scale": length}
    return load_plant(model, variant=variant)


def _run(plant):
    s = crosscheck.engine_samples(plant, *crosscheck.sample_states(plant, SAMPLES, SEED))
    results = crosscheck.compare(plant, s)
    results += [identities.check_spd(plant, s), identities.check_skew(plant, s),
                identities.check_power(plant, SEED)]
    return s, {r.name: r for r in results}


@pytest.fixture(scope="module", params=CASES, ids=_id)
def scaled(request):
    plant = _plant(*request.param)
    s, results = _run(plant)
    return plant, s, results


def test_every_check_passes_and_its_control_fails(scaled):
    _, _, results = scaled
    assert set(results) == {"mass_matrix", "bias", "passive", "inverse_dynamics", "spd", "skew",
                            "power_balance"}
    for r in results.values():
        assert r.within_tolerance, (r.name, r.max_rel_error, r.tolerance, r.derivation)
        assert r.control.failed, (r.name, r.control)
        assert r.passed
        assert r.scale > 0 and r.derivation.startswith("tolerance ")


def _bump(arr, amount):
    """arr with ``amount`` added to its largest-magnitude entry."""
    out = arr.copy()
    idx = np.unravel_index(np.argmax(np.abs(out)), out.shape)
    out[idx] += amount
    return out


@pytest.mark.parametrize("name,field", [("mass_matrix", "M"), ("bias", "bias"), ("passive", "passive"),
                                        ("inverse_dynamics", "inverse")])
def test_engine_side_off_by_twice_the_threshold_fails(scaled, name, field):
    plant, s, results = scaled
    r = results[name]
    bad = dataclasses.replace(s, **{field: _bump(getattr(s, field), CONTROL_MULTIPLE * r.threshold)})
    again = {x.name: x for x in crosscheck.compare(plant, bad)}[name]
    assert not again.within_tolerance, (name, again.max_rel_error, again.tolerance)


def test_asymmetry_of_twice_the_threshold_fails_spd(scaled):
    plant, s, results = scaled
    M = s.M.copy()
    M[:, 0, 1] += CONTROL_MULTIPLE * results["spd"].threshold
    assert not identities.check_spd(plant, dataclasses.replace(s, M=M)).within_tolerance


class _WithC:
    """A model module whose C carries an extra constant symmetric part (Ṁ − 2C loses skew)."""

    def __init__(self, module, c):
        self._module, self._c = module, c

    def C(self, q, qvel, params):
        C = self._module.C(q, qvel, params).copy()
        C[..., 0, 0] += self._c
        return C

    def __getattr__(self, name):
        return getattr(self._module, name)


def test_coriolis_off_by_twice_the_threshold_fails_skew(scaled):
    plant, s, results = scaled
    # |N + Nᵀ| at [0, 0] moves by 4c: c = threshold / 2 moves it by 2 × the threshold.
    c = CONTROL_MULTIPLE * results["skew"].threshold / 4
    bad = dataclasses.replace(plant, module=_WithC(plant.module, c))
    assert not identities.check_skew(bad, s).within_tolerance


def _with_viscosity(plant, mu):
    model = copy.copy(plant.model)
    model.opt.viscosity = mu
    return dataclasses.replace(plant, model=model)


def test_unmodelled_drag_of_twice_the_threshold_fails_power_balance(scaled):
    """Fluid drag (qfrc_fluid) is a real force the balance does not count; its power is
    linear in the viscosity (Stokes drag on the bodies' equivalent inertia boxes), so a probe
    run sizes it to 2 × the threshold, refined by a secant step on the sized trajectory."""
    plant, _, results = scaled
    r = results["power_balance"]
    mu, probe = 1e-3, None
    for _ in range(8):  # a probe whose drag power dwarfs the rounding (point masses: tiny boxes)
        probe = identities.check_power(_with_viscosity(plant, mu), SEED)
        if probe.max_abs_error > 100 * r.max_abs_error:
            break
        mu *= 1e3
    assert probe.max_abs_error > 100 * r.max_abs_error
    target = CONTROL_MULTIPLE * r.threshold
    for _ in range(3):
        mu *= target / probe.max_abs_error
        probe = identities.check_power(_with_viscosity(plant, mu), SEED)
        if abs(probe.max_abs_error / target - 1) < 0.1:
            break
    assert 1.5 * r.threshold < probe.max_abs_error < 2.5 * r.threshold
    assert not probe.within_tolerance


def test_unmodelled_armature_of_a_tenth_of_a_percent_is_caught(scaled):
    plant, s, _ = scaled
    model = copy.copy(plant.model)
    model.dof_armature[:] = 1e-3 * np.diag(s.M[0])
    bad = dataclasses.replace(plant, model=model)
    sb = crosscheck.engine_samples(bad, s.qpos, s.qvel, s.qacc)
    results = {r.name: r for r in crosscheck.compare(bad, sb)}
    assert not results["mass_matrix"].passed
    assert not results["inverse_dynamics"].passed


class _Derived:
    """A model module without SAMPLE_SCALE / FORCE_SCALE: the checks derive them."""

    SAMPLE_SCALE = None
    FORCE_SCALE = None

    def __init__(self, module):
        self._module = module

    def __getattr__(self, name):
        return getattr(self._module, name)


@pytest.mark.parametrize("case", [c for c in CASES if c[1:] in ((1e-3, 0.05), (100.0, 5.0))], ids=_id)
def test_derived_scales_alone_pass_at_the_extremes(case):
    """The derived sample ranges and probe forces (no module override) work at both ends."""
    plant = _plant(*case)
    plant = dataclasses.replace(plant, module=_Derived(plant.module))
    sc = checks.probe_scales(plant)
    assert sc.derivation["samples"].startswith("q within") and sc.derivation["force"].startswith("M_jj")
    _, results = _run(plant)
    for r in results.values():
        assert r.passed, (r.name, r.max_rel_error, r.tolerance, r.control)


def test_override_keeps_the_nominal_inputs_and_scales_with_the_model():
    """The paper's models keep their FORCE_SCALE / SAMPLE_SCALE exactly at nominal size (the
    reproduction's accuracy study is unchanged) and carry them to a scaled variant."""
    arm = checks.probe_scales(load_plant("two_link_arm"))
    assert np.all(arm.force == 20.0) and np.all(arm.v_half == 5.0) and np.all(arm.q_high == np.pi)
    small = checks.probe_scales(load_plant("two_link_arm", variant={"mass_scale": 1e-3, "length_scale": 0.05}))
    # Gravity torque scales with m·L (1e-3 × 0.05), the rate with sqrt(g/L).
    np.testing.assert_allclose(small.force, 20.0 * 1e-3 * 0.05, rtol=1e-6)
    np.testing.assert_allclose(small.v_half, 5.0 / np.sqrt(0.05), rtol=1e-6)
    np.testing.assert_allclose(small.q_high, np.pi, rtol=0)
