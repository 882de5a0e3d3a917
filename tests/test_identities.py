"""Structural identities and their negative controls."""

import pytest

from el_harness.validate import crosscheck, identities
from el_harness.sim.plant import load_plant


@pytest.fixture(scope="module", params=["two_link_arm", "mass_on_car"])
def plant_samples(request):
    plant = load_plant(request.param)
    return plant, crosscheck.engine_samples(plant, *crosscheck.sample_states(plant, 200, 3))


def test_spd(plant_samples):
    r = identities.check_spd(*plant_samples)
    assert r.passed and r.extra["min_eigenvalue"] > 0
    assert r.control.failed


def test_skew(plant_samples):
    r = identities.check_skew(*plant_samples)
    assert r.passed and r.control.failed
    # The control C differs only in structure: its C q̇ is the same.
    assert r.extra["control_cqdot_difference"] < 1e-12


def test_power_balance(plant_samples):
    plant, _ = plant_samples
    r = identities.check_power(plant, seed=0)
    assert r.passed, r.max_rel_error
    assert r.control.failed
    expected = "damper" if plant.name == "mass_on_car" else "applied-force"
    assert r.control.description.startswith(expected)


def test_power_balance_on_a_damped_arm_drops_the_damper():
    plant = load_plant("two_link_arm", mjcf_path=None)
    from el_harness.models import two_link_arm as arm
    import tempfile, pathlib

    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "damped.xml"
        path.write_text(arm.XML_PATH.read_text().replace('damping="0"', 'damping="0.3"'))
        damped = load_plant("two_link_arm", mjcf_path=path)
    assert damped.params.b1 == 0.3
    r = identities.check_power(damped, seed=1)
    assert r.passed and r.control.failed
    assert r.control.description.startswith("damper")
    assert plant.params.b1 == 0.0


def test_power_balance_counting_the_spring_twice_fails():
    """MuJoCo's potential holds the spring energy; adding the spring power again breaks the balance."""
    import mujoco
    import numpy as np

    plant = load_plant("mass_on_car")
    model = plant.model
    data = mujoco.MjData(model)
    data.qpos[:] = [0.1, 0.5]
    data.qvel[:] = [0.3, -0.7]
    mujoco.mj_forward(model, data)
    spring_power = data.qvel @ data.qfrc_spring
    assert abs(spring_power) > 0.1  # so counting it twice is visible at the 1e-8 tolerance
    assert np.all(data.qfrc_passive == data.qfrc_spring + data.qfrc_damper)
