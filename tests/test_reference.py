"""MuJoCo against the Pinocchio reference (el_harness.validate.reference / refcheck), issue #16.

A fast subset: three dm_control suite models, the humanoid (free joint) at few states, and a
hand-written MJCF with every joint type (ball, free, slide, hinge with ``ref``, two joints on
one body with their own anchors), springs on each, armature, damping. The full suite table is
``bench/validation_table.py`` (docs/validation.md).
"""

from __future__ import annotations

import json
import os
import pathlib

import mujoco
import numpy as np
import pytest

from conftest import run_cli

pin = pytest.importorskip("pinocchio", reason="Pinocchio is not installed (pip install '.[validate]')")

from el_harness import cli  # noqa: E402
from el_harness.validate import reference, refcheck, validate_mjcf  # noqa: E402

SUITE = pathlib.Path(__import__("dm_control").__file__).parent / "suite"

# Every joint type; springs on each (ball and free by the quaternion difference), a hinge with
# a non-zero ref, armature (isotropic on the free joint: MuJoCo gives a joint one value),
# damping, gravity along a slanted axis, two joints on one body about different anchors.
ALL_JOINTS = """
<mujoco>
  <option gravity="0.3 -0.2 -9.81"/>
  <worldbody>
    <body name="base" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
      <joint name="slide" type="slide" axis="0.3 0.4 1" stiffness="5" springref="0.1" damping="0.2" armature="0.01"/>
      <joint name="hinge" type="hinge" axis="1 0.2 0" pos="0.05 0 0.1" ref="0.4" stiffness="2" springref="0.3" damping="0.1"/>
      <geom type="box" size="0.1 0.05 0.2" mass="2"/>
      <body name="arm" pos="0 0.1 -0.3" quat="0.7 0.7 0 0">
        <joint name="ball" type="ball" pos="0 0 0.05" stiffness="3" damping="0.05" armature="0.02"/>
        <geom type="capsule" fromto="0 0 0 0.1 0.2 -0.3" size="0.04" mass="0.7"/>
        <body name="tip" pos="0.1 0.2 -0.3">
          <geom type="sphere" size="0.05" pos="0.02 0 0" mass="0.3"/>
        </body>
      </body>
    </body>
    <body name="floater" pos="1 0 1" quat="0.5 0.5 0.5 0.5">
      <freejoint name="free"/>
      <geom type="ellipsoid" size="0.1 0.2 0.3" pos="0.05 -0.02 0.1" mass="1.3"/>
      <body name="flap" pos="0.2 0 0">
        <joint name="flap" type="hinge" axis="0 1 1" pos="-0.05 0 0" damping="0.3" armature="0.005"/>
        <geom type="box" size="0.1 0.02 0.05" mass="0.2"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _model(xml: str = ALL_JOINTS) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(xml)


def _assert_all_pass(report):
    assert report.passed, refcheck.format_text(report)
    for checks in report.pairs.values():
        for c in checks:
            assert c.within_tolerance and c.control.failed, c


@pytest.mark.parametrize("name", ["pendulum", "cartpole", "acrobot"])
def test_suite_models_agree_with_every_control_failing(name):
    r = validate_mjcf(SUITE / f"{name}.xml", 200, 0)
    _assert_all_pass(r)
    names = {c.name for c in r.pairs[refcheck.PAIR_ENGINE]}
    assert {"mass_matrix", "bias", "inverse_dynamics", "forward_dynamics", "skew"} <= names
    # rounding only: the measured agreement is ~1e-15 relative (the tolerance is 1e-11)
    M = next(c for c in r.pairs[refcheck.PAIR_ENGINE] if c.name == "mass_matrix")
    assert M.max_rel_error < 1e-13


def test_humanoid_free_joint_agrees():
    r = validate_mjcf(SUITE / "humanoid.xml", 40, 1)
    _assert_all_pass(r)
    assert r.nv == 27


def test_every_joint_type_springs_armature_agree():
    model = _model()
    assert set(model.jnt_type.tolist()) == {0, 1, 2, 3}
    r = refcheck.validate_model(model, 200, 0, source="all-joints")
    _assert_all_pass(r)
    names = {c.name for c in r.pairs[refcheck.PAIR_ENGINE]}
    assert "passive" in names  # springs on slide, hinge, ball; dampers everywhere


def test_free_joint_transform_is_needed(monkeypatch):
    """Without M_mj = T M_pin Tᵀ (free joint linear velocity in the world frame) M disagrees."""
    model = _model()
    ref = reference.build(model)
    monkeypatch.setattr(reference, "to_mj_matrix", lambda ref, M, Rs: None)
    r = refcheck.validate_model(model, 50, 0, ref=ref)
    assert "engine-pinocchio:mass_matrix" in r.failed()


def test_ball_quaternion_order_is_needed(monkeypatch):
    """Feeding MuJoCo's (w, x, y, z) to Pinocchio's (x, y, z, w) unconverted is caught."""
    xml = ALL_JOINTS.replace('<freejoint name="free"/>', "")
    model = _model(xml)
    ref = reference.build(model)
    real = reference.to_pinocchio

    def wrong(ref_, qpos):
        q, Rs = real(ref_, qpos)
        a, iq = int(model.jnt_qposadr[2]), int(ref_.pin_idx_q[2])
        q[iq:iq + 4] = qpos[a:a + 4] / np.linalg.norm(qpos[a:a + 4])
        return q, Rs

    monkeypatch.setattr(reference, "to_pinocchio", wrong)
    r = refcheck.validate_model(model, 50, 0, ref=ref)
    assert "engine-pinocchio:mass_matrix" in r.failed() and "engine-pinocchio:bias" in r.failed()


def test_a_wrong_body_mass_fails_naming_the_quantity():
    """The reference built from a model whose one body is 1e-8 heavier: M and bias fail."""
    model = _model()
    other = _model()
    b = mujoco.mj_name2id(other, mujoco.mjtObj.mjOBJ_BODY, "arm")
    other.body_mass[b] *= 1 + 1e-8
    other.body_inertia[b] *= 1 + 1e-8
    r = refcheck.validate_model(model, 50, 0, ref=reference.build(other))
    assert not r.passed
    assert {"engine-pinocchio:mass_matrix", "engine-pinocchio:bias"} <= set(r.failed())


def test_cli_exit_1_names_the_quantity(monkeypatch, capsys, tmp_path):
    path = tmp_path / "m.xml"
    path.write_text(ALL_JOINTS)
    real = reference.build

    def heavier(model):
        m = mujoco.MjModel.from_xml_string(ALL_JOINTS)
        m.dof_armature[-1] *= 1 + 1e-6  # the flap's armature: M, inverse and forward dynamics
        return real(m)

    monkeypatch.setattr(reference, "build", heavier)
    rc = cli.main(["validate", "--mjcf", str(path), "--samples", "30"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "SOME CHECKS FAILED" in out and "engine-pinocchio:mass_matrix" in out


def test_excluded_terms_are_notes_with_exit_0(tmp_path):
    """Fluid forces and gravity compensation: named notes; equality always active: inverse and
    forward dynamics not compared, said so; still exit 0."""
    xml = (ALL_JOINTS.replace("<option ", '<option density="1.2" viscosity="0.01" ')
           .replace('<body name="tip" ', '<body name="tip" gravcomp="0.5" ')
           .replace("</worldbody>", '</worldbody><equality><joint joint1="hinge" joint2="flap"/></equality>'))
    path = tmp_path / "fluid.xml"
    path.write_text(xml)
    proc = run_cli("validate", "--mjcf", str(path), "--samples", "30", "--json")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rep = json.loads(proc.stdout)["reference"]
    notes = " ".join(rep["notes"])
    assert "qfrc_fluid" in notes and "this model has" in notes and "qfrc_gravcomp" in notes
    assert "inverse/forward dynamics not compared" in notes and "equality" in notes
    assert "inverse_dynamics" not in rep["pairs"]["engine-pinocchio"]
    assert rep["pairs"]["engine-pinocchio"]["mass_matrix"]["negative_control"]["failed"]


def test_cli_text_and_json(tmp_path):
    proc = run_cli("validate", "--mjcf", str(SUITE / "pendulum.xml"), "--samples", "50")
    assert proc.returncode == 0, proc.stderr
    assert "[engine-pinocchio]" in proc.stdout and "ALL CHECKS PASSED" in proc.stdout
    assert "tolerance:" in proc.stdout  # each tolerance printed with its reason


def test_no_dof_is_exit_2_one_line(tmp_path):
    path = tmp_path / "static.xml"
    path.write_text("<mujoco><worldbody><geom type='sphere' size='1'/></worldbody></mujoco>")
    proc = run_cli("validate", "--mjcf", str(path))
    assert proc.returncode == 2
    assert proc.stderr.startswith("harness: error:") and "no degrees of freedom" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.fixture()
def no_pinocchio(tmp_path):
    """An environment in which ``import pinocchio`` fails (a shadowing package)."""
    fake = tmp_path / "fake" / "pinocchio"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('simulated: not installed')\n")
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(fake.parent) + (os.pathsep + old if old else "")
    yield
    if old is None:
        os.environ.pop("PYTHONPATH")
    else:
        os.environ["PYTHONPATH"] = old


def test_missing_pinocchio_names_the_extra(no_pinocchio):
    proc = run_cli("validate", "--mjcf", str(SUITE / "pendulum.xml"), "--samples", "10")
    assert proc.returncode == 2
    assert "pip install 'el-harness[validate]'" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_twin_checks_work_without_pinocchio(no_pinocchio):
    proc = run_cli("validate", "--model", "mass_on_car", "--samples", "50", "--no-accuracy", "--json")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)["models"]["mass_on_car"]
    assert rep["reference"] is None and "el-harness[validate]" in rep["reference_note"]


def test_three_way_with_a_twin():
    from el_harness.sim.plant import load_plant
    from el_harness.validate import validate_plant

    r = validate_plant(load_plant("two_link_arm"), 100, 0, with_accuracy=False)
    assert r.reference is not None
    assert set(r.reference.pairs) == {refcheck.PAIR_ENGINE, refcheck.PAIR_TWIN}
    _assert_all_pass(r.reference)
    assert r.passed


def _zero_rule_outcome(check):
    """What the shared rule for a quantity zero on both sides decides, path-independently."""
    from el_harness.validate import checks

    note = check.extra.get("note", "")
    return (check.passed, check.within_tolerance, check.max_abs_error, check.control.failed,
            check.control.max_rel_error / check.tolerance, checks.ZERO_NOTE in note, "absolute" in note)


def test_a_zero_bias_has_the_same_outcome_on_every_path(tmp_path):
    """A slide with gravity across it: the bias is 0 on every side and no perturbation of the
    model moves it. The twin against the engine, the engine against Pinocchio and the twin
    against Pinocchio all report it the same way: a passing check, exact (zero against zero),
    whose absolute control fails, with the rule's note (the Pinocchio report lists it too)."""
    from zero_bias import plant as xslider

    from el_harness.validate import crosscheck

    plant = xslider(tmp_path)
    qpos, qvel, qacc = crosscheck.sample_states(plant, 200, 0)
    s = crosscheck.engine_samples(plant, qpos, qvel, qacc)
    twin_engine = next(r for r in crosscheck.compare(plant, s) if r.name == "bias")
    report = refcheck.validate_model(plant.model, 200, 0, source="xslider")
    engine_pin = next(c for c in report.pairs[refcheck.PAIR_ENGINE] if c.name == "bias")
    twin, twin_notes = refcheck.twin_checks(plant, reference.build(plant.model), qpos, qvel, qacc)
    twin_pin = next(c for c in twin if c.name == "bias")
    expected = (True, True, 0.0, True, pytest.approx(2.0), True, True)
    assert _zero_rule_outcome(twin_engine) == expected
    assert _zero_rule_outcome(engine_pin) == expected
    assert _zero_rule_outcome(twin_pin) == expected
    assert engine_pin.extra["note"] in report.notes
    assert any(twin_pin.extra["note"] in n for n in twin_notes)
    _assert_all_pass(report)


def test_a_twin_bias_against_zero_bias_pinocchio_still_fails(tmp_path):
    """The rule's negative control on the Pinocchio path: a twin with a bias force where
    Pinocchio (and the engine) have none fails twin-pinocchio's bias check."""
    from zero_bias import plant as xslider

    from el_harness.validate import crosscheck

    plant = xslider(tmp_path, spurious=1e-6)
    qpos, qvel, qacc = crosscheck.sample_states(plant, 200, 0)
    twin, _ = refcheck.twin_checks(plant, reference.build(plant.model), qpos, qvel, qacc)
    bias = next(c for c in twin if c.name == "bias")
    assert not bias.within_tolerance and not bias.passed
    assert "note" not in bias.extra


def test_cli_reports_a_zero_bias_as_a_passing_check_with_its_note(tmp_path):
    from zero_bias import write

    proc = run_cli("validate", "--mjcf", str(write(tmp_path)), "--samples", "50")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    row = next(line for line in lines if line.strip().startswith("bias "))
    assert " pass " in row and "(fails, as required)" in row
    assert any(line.strip().startswith("note: bias identically 0") for line in lines)
    assert "ALL CHECKS PASSED" in proc.stdout
