"""Loading plants: user MJCF, variants, and every way a model can fail to fit its twin."""

import re

import pytest

from el_harness.errors import InputError, ModelError
from el_harness.sim.plant import load_plant
from el_harness.models import two_link_arm as arm
from el_harness.models import mass_on_car as car

ARM_XML = arm.XML_PATH.read_text()
CAR_XML = car.XML_PATH.read_text()


def write(tmp_path, text, name="model.xml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_registered_file_as_user_mjcf(tmp_path):
    p = load_plant("two_link_arm", mjcf_path=write(tmp_path, ARM_XML))
    assert p.params == arm.PARAMS


def test_unknown_model_suggests_nearest():
    with pytest.raises(InputError, match="did you mean 'two_link_arm'"):
        load_plant("two_link_armm")


def test_missing_file(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        load_plant("two_link_arm", mjcf_path=tmp_path / "nope.xml")


def test_malformed_xml_reports_mujoco_message_and_line(tmp_path):
    bad = ARM_XML.replace('<joint name="q2"/>', '<joint name="q2">')
    with pytest.raises(ModelError) as info:
        load_plant("two_link_arm", mjcf_path=write(tmp_path, bad))
    msg = str(info.value)
    assert "\n" not in msg and re.search(r"line( number=)? ?\d+", msg, re.I)


CASES = {
    "wrong joint name": (ARM_XML.replace('name="q2"', 'name="elbow"').replace('joint="q2"', 'joint="elbow"'),
                         "no joint named 'q2'"),
    "wrong joint type": (ARM_XML.replace('<joint name="q2"/>', '<joint name="q2" type="slide" axis="1 0 0"/>'),
                         "must be a hinge"),
    "extra joint": (ARM_XML.replace('<site name="tip"', '<body name="b3" pos="1 0 0"><joint name="q3"/>'
                                    '<inertial pos="0 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/></body><site name="tip"'),
                    "expected joints"),
    "timestep zero": (ARM_XML.replace('timestep="1e-3"', 'timestep="0"'), "timestep"),
    "timestep negative": (ARM_XML.replace('timestep="1e-3"', 'timestep="-1e-3"'), "timestep"),
    "nan armature": (ARM_XML.replace('armature="0"', 'armature="nan"'), "non-finite"),
    "infinite gravity": (ARM_XML.replace('gravity="0 0 -9.81"', 'gravity="0 0 -inf"'), "gravity"),
    "negative damping": (ARM_XML.replace('damping="0"', 'damping="-1"'), "must be >= 0"),
    "tilted axis": (ARM_XML.replace('axis="0 -1 0"', 'axis="0 1 0"'), "world axis 0 -1 0"),
    "gear two": (ARM_XML.replace('<motor name="u1" joint="q1" gear="1"', '<motor name="u1" joint="q1" gear="2"'),
                 "gear 1"),
    "missing actuator": (ARM_XML.replace('<motor name="u2" joint="q2" gear="1" class="arm"/>', ''),
                         "expected 2 actuator"),
    "off-line com": (ARM_XML.replace('<inertial pos="1 0 0" mass="1"', '<inertial pos="1 0 0.2" mass="1"', 1),
                     "link line"),
}


@pytest.mark.parametrize("case", sorted(CASES), ids=lambda c: c.replace(" ", "-"))
def test_arm_models_that_do_not_fit_are_rejected(tmp_path, case):
    text, match = CASES[case]
    with pytest.raises(ModelError, match=match) as info:
        load_plant("two_link_arm", mjcf_path=write(tmp_path, text))
    assert "\n" not in str(info.value)


CAR_CASES = {
    "springref": (CAR_XML.replace('stiffness="2" damping="1"', 'stiffness="2" damping="1" springref="0.5"'),
                  "rest at s = 0"),
    "ramp out of plane": (CAR_XML.replace('axis="0.70710678118654757 0 0.70710678118654757"', 'axis="0.7 0.7 0.1"'),
                          "slide 's' must rise"),
    "arm joints": (ARM_XML, "no joint named 'x'"),
}


@pytest.mark.parametrize("case", sorted(CAR_CASES), ids=lambda c: c.replace(" ", "-"))
def test_car_models_that_do_not_fit_are_rejected(tmp_path, case):
    text, match = CAR_CASES[case]
    with pytest.raises(ModelError, match=match):
        load_plant("mass_on_car", mjcf_path=write(tmp_path, text))


def test_unknown_variant_key():
    with pytest.raises(ModelError, match="unknown variant key 'payload'"):
        load_plant("two_link_arm", variant={"payload": 1.0})


def test_variant_and_overrides_reach_the_compiled_model():
    p = load_plant("mass_on_car", variant={"alpha": 0.3}, timestep=2e-4, integrator="Euler")
    assert p.model.opt.timestep == 2e-4
    assert p.params.alpha == pytest.approx(0.3)
    assert "alpha=0.3" in p.source
    assert len(p.xml_sha256) == 64


def test_a_repeated_load_is_the_same_plant_and_an_edited_file_is_read_again(tmp_path):
    """load_plant keeps the parsed and built MJCF text, and its compiled model, per file content: a
    second load gives the same text and model, in an MjModel of its own (a caller's change to
    one, an option or an array, reaches no other load); an edit of the file (same path) is
    parsed and compiled again."""
    import mujoco
    import numpy as np

    def saved(model):
        buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
        mujoco.mj_saveModel(model, None, buf)
        return buf.tobytes()

    path = write(tmp_path, ARM_XML)
    a = load_plant("two_link_arm", mjcf_path=path, variant={"payload_mass": 0.2}, timestep=5e-6)
    b = load_plant("two_link_arm", mjcf_path=path, variant={"payload_mass": 0.2}, timestep=5e-6)
    assert a.xml == b.xml and saved(a.model) == saved(b.model) and a.model is not b.model
    b.model.opt.timestep = 1.0  # a caller's change stays in its own model
    b.model.dof_damping[:] = 7.0
    again = load_plant("two_link_arm", mjcf_path=path, variant={"payload_mass": 0.2}, timestep=5e-6)
    assert again.model.opt.timestep == 5e-6 and not again.model.dof_damping.any()
    assert saved(again.model) == saved(a.model)
    path.write_text(ARM_XML.replace('damping="0"', 'damping="0.3"', 1))
    c = load_plant("two_link_arm", mjcf_path=path, variant={"payload_mass": 0.2}, timestep=5e-6)
    assert c.xml != a.xml and c.params.b1 == pytest.approx(0.3) and a.params.b1 == 0.0
