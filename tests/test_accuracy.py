"""Engine accuracy study: observed orders, and why the input must be held like the engine's."""

import numpy as np
import pytest

from el_harness.validate import accuracy
from el_harness.sim.plant import load_plant

LADDER = (1e-2, 5e-3, 2e-3, 1e-3)


@pytest.fixture(scope="module")
def arm_study():
    return accuracy.study(load_plant("two_link_arm"), seed=0, ladder=LADDER, duration=0.5)


def test_orders_of_accuracy(arm_study):
    # Expected: 1 for the Euler family, 4 for RK4 (engine-and-log facts note); ±0.15 covers
    # the pre-asymptotic curvature of a 4-point ladder measured here (0.99–1.01, 4.05).
    for integ in ("Euler", "implicit", "implicitfast"):
        assert arm_study.orders[integ]["order"] == pytest.approx(1.0, abs=0.15), integ
    assert arm_study.orders["RK4"]["order"] == pytest.approx(4.0, abs=0.15)
    assert arm_study.orders["RK4"]["points"] >= 3


def test_reference_error_is_far_below_engine_errors(arm_study):
    assert arm_study.reference_error < 1e-9
    assert all(r["qpos_error"] > 100 * arm_study.reference_error
               for r in arm_study.errors["Euler"])


def test_energy_drift_ranks_integrators(arm_study):
    d = arm_study.energy_drift
    assert d["RK4"]["relative"] < 1e-6 < d["Euler"]["relative"]


def test_continuous_reference_makes_rk4_look_first_order():
    """Negative control: a reference with a continuous input instead of the held one."""
    plant = load_plant("two_link_arm")
    rng = np.random.default_rng(0)
    nhold = 50
    held = accuracy.multisine(rng, np.arange(nhold) * accuracy.HOLD, 2, plant.module.FORCE_SCALE)
    x0 = np.zeros(4)
    # Same tones evaluated at the mid-point of each hold: a different (shifted) input signal.
    rng = np.random.default_rng(0)
    shifted = accuracy.multisine(rng, (np.arange(nhold) + 0.5) * accuracy.HOLD, 2, plant.module.FORCE_SCALE)
    ref = accuracy.reference(plant, shifted, x0, 1e-12, 1e-12)
    errs = [np.abs(accuracy.engine_run(plant, "RK4", dt, held, x0) - ref)[:, :2].max() for dt in LADDER]
    order, _ = accuracy.observed_order(LADDER, errs, 1e-12)
    assert order < 1.0  # the input mismatch, not the integrator, dominates


def test_observed_order_needs_two_points():
    assert accuracy.observed_order([1e-2, 1e-3], [1e-20, 1e-21], 1e-12) == (None, 0)
    order, n = accuracy.observed_order([1e-2, 1e-3], [1e-2, 1e-3], 0)
    assert n == 2 and order == pytest.approx(1.0)


def test_coinciding_integrators_are_explained_and_eulerdamp_is_why():
    """On the car Euler = implicit because Euler treats the damper implicitly; disabling that splits them."""
    import mujoco

    car = load_plant("mass_on_car")
    res = accuracy.study(car, ladder=LADDER, duration=0.3, integrators=("Euler", "implicit"))
    assert any("Euler and implicit" in n for n in res.notes)
    car.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    try:
        res2 = accuracy.study(car, ladder=LADDER, duration=0.3, integrators=("Euler", "implicit"))
    finally:
        car.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    assert not any("Euler and implicit" in n for n in res2.notes)
    e = [r["qpos_error"] for r in res2.errors["Euler"]]
    i = [r["qpos_error"] for r in res2.errors["implicit"]]
    assert max(abs(a - b) / b for a, b in zip(e, i)) > 1e-3
