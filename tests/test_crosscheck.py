"""Engine comparisons: pass on the registered models, fail when the analytic side is wrong."""

import numpy as np
import pytest

from el_harness.validate import crosscheck
from el_harness.errors import EngineError
from el_harness.sim.plant import load_plant


@pytest.fixture(scope="module", params=["two_link_arm", "mass_on_car"])
def checked(request):
    plant = load_plant(request.param)
    s = crosscheck.engine_samples(plant, *crosscheck.sample_states(plant, 300, 7))
    return plant, s, {r.name: r for r in crosscheck.compare(plant, s)}


def test_all_comparisons_pass_with_their_controls_failing(checked):
    _, _, results = checked
    assert set(results) == {"mass_matrix", "bias", "passive", "inverse_dynamics"}
    for r in results.values():
        assert r.within_tolerance, (r.name, r.max_rel_error)
        assert r.control.failed, (r.name, r.control)
        assert r.control.max_rel_error > r.tolerance
        assert r.passed


def test_done_when_thresholds(checked):
    _, _, results = checked
    assert results["mass_matrix"].max_rel_error <= 1e-8
    assert results["bias"].max_rel_error <= 1e-10
    assert results["passive"].max_rel_error <= 1e-10


def test_dropping_the_tip_inertia_is_detected():
    """The tolerance sits below the 1e-9 kg m² point-mass inertia (2e-10 of max|M| on the
    paper's arm): leaving it out fails."""
    plant = load_plant("two_link_arm")
    s = crosscheck.engine_samples(plant, *crosscheck.sample_states(plant, 100, 1))
    no_inertia = plant.params.replace(I1=0.0, I2=0.0)
    bad = crosscheck.analytic_terms(plant, no_inertia, s)["mass_matrix"]
    from el_harness.validate.checks import scaled_errors

    _, rel = scaled_errors(bad, s.M, float(np.abs(s.M).max()))
    assert rel > crosscheck.TOLERANCE


def test_unmodelled_armature_fails_the_mass_matrix_check(tmp_path):
    from el_harness.models import two_link_arm as arm

    path = tmp_path / "armature.xml"
    path.write_text(arm.XML_PATH.read_text().replace('armature="0"', 'armature="0.01"'))
    plant = load_plant("two_link_arm", mjcf_path=path)
    s = crosscheck.engine_samples(plant, *crosscheck.sample_states(plant, 50, 1))
    results = {r.name: r for r in crosscheck.compare(plant, s)}
    assert not results["mass_matrix"].passed
    assert not results["inverse_dynamics"].passed
    assert results["bias"].passed


def test_non_finite_states_are_rejected_before_the_engine_sees_them():
    from el_harness.errors import InputError

    plant = load_plant("two_link_arm")
    q = np.array([[0.0, 0.0], [np.nan, 0.0]])
    with pytest.raises(InputError, match="non-finite"):
        crosscheck.engine_samples(plant, q, np.zeros_like(q), np.zeros_like(q))
    with pytest.raises(InputError, match="1e10"):
        crosscheck.engine_samples(plant, np.zeros_like(q), np.full_like(q, 1e11), np.zeros_like(q))


def test_engine_warning_becomes_an_error():
    """A huge acceleration in mj_inverse's state is a MuJoCo warning; the harness raises."""
    import mujoco
    from el_harness.sim import engine

    plant = load_plant("two_link_arm")
    data = mujoco.MjData(plant.model)
    before = engine.warning_counts(data)
    data.qvel[:] = [1e11, 0]
    mujoco.mj_step(plant.model, data)
    with pytest.raises(EngineError, match="BADQVEL"):
        engine.raise_on_warnings(data, before, "a test step")


def test_errors_are_relative_to_the_given_scale_without_a_floor():
    from el_harness.validate.checks import scaled_errors

    # A tiny model's error is compared with its own tiny scale, not with 1 SI unit.
    a, r = scaled_errors(np.array([[2e-17]]), np.array([[1e-15]]), 1e-15)
    assert a == pytest.approx(9.8e-16) and r == pytest.approx(0.98)
    a, r = scaled_errors(np.array([[110.0]]), np.array([[100.0]]), 100.0)
    assert r == pytest.approx(0.1)
    assert scaled_errors(np.zeros((1, 2)), np.zeros((1, 2)), 0.0) == (0.0, 0.0)
    assert scaled_errors(np.array([[np.nan]]), np.array([[1.0]]), 1.0) == (float("inf"), float("inf"))


def test_controls_are_sized_from_the_detection_threshold(checked):
    """Each control changes its quantity by CONTROL_MULTIPLE × (tolerance × scale), within
    the secant's 5 %, and its measured error sits at about that multiple of the tolerance."""
    from el_harness.validate.checks import CONTROL_MULTIPLE

    _, _, results = checked
    for r in results.values():
        assert r.threshold == pytest.approx(r.tolerance * r.scale)
        assert "× the detection threshold" in r.control.description, r.control.description
        assert 0.9 * CONTROL_MULTIPLE <= r.control.max_rel_error / r.tolerance <= 1.1 * CONTROL_MULTIPLE, r



@pytest.mark.parametrize("name", ["two_link_arm", "mass_on_car"])
def test_controls_are_sized_on_every_state_when_the_probe_sees_a_subset(name):
    """Above 2 × PROBE_STATES states the secant's first probe runs on a subset; every control is
    still within the secant's 5 % of its target on all the states."""
    from el_harness.validate.checks import CONTROL_MULTIPLE

    plant = load_plant(name)
    n = 4 * crosscheck.PROBE_STATES
    s = crosscheck.engine_samples(plant, *crosscheck.sample_states(plant, n, 3))
    probed = crosscheck.probe(s, crosscheck.analytic_terms(plant, plant.params, s))
    assert probed.idx is not None and len(probed.idx) < n / 2
    for r in crosscheck.compare(plant, s):
        assert r.passed, r
        assert 0.95 * CONTROL_MULTIPLE <= r.control.max_rel_error / r.tolerance <= 1.05 * CONTROL_MULTIPLE, r


def test_a_probe_that_misses_the_largest_change_still_sizes_the_control_on_every_state():
    """A probe on states that fall well short of the batch's largest change (every 40th state,
    without the state where the quantity peaks) gives the secant a step that overshoots; the
    secant's next step, on every state, brings the change within 5 % of the target."""
    plant = load_plant("two_link_arm")
    s = crosscheck.engine_samples(plant, *crosscheck.sample_states(plant, 20_000, 3))
    base = crosscheck.analytic_terms(plant, plant.params, s)["inverse_dynamics"]
    idx = np.arange(0, s.qpos.shape[0], 40)
    probed = crosscheck.Probe(idx, crosscheck.EngineSamples(s.qpos[idx], s.qvel[idx], s.qacc[idx],
                                                            None, None, None, None))
    m2 = plant.params.m2
    full = crosscheck.analytic_terms(plant, plant.params.replace(m2=m2 * (1 + 1e-6)), s)["inverse_dynamics"]
    short = np.abs(full - base)[idx].max() / np.abs(full - base).max()
    assert short < 0.95, short  # the premise: the subset alone would size the control > 5 % too large
    target = 1e-10
    _, _, change = crosscheck.sized_perturbation(plant, s, "m2", "inverse_dynamics", base, target, probed)
    assert abs(change / target - 1) <= 0.05, change / target


def test_sampled_states_are_the_numbers_generator_uniform_draws():
    """sample_states draws per column for speed; the states are exactly rng.uniform's."""
    from el_harness.validate import checks

    for name in ("two_link_arm", "mass_on_car"):
        plant = load_plant(name)
        sc = checks.probe_scales(plant)
        rng = np.random.default_rng(11)
        n, nv = 257, plant.nv
        expected = (rng.uniform(sc.q_low, sc.q_high, (n, nv)), rng.uniform(-sc.v_half, sc.v_half, (n, nv)),
                    rng.uniform(-sc.a_half, sc.a_half, (n, nv)))
        for got, want in zip(crosscheck.sample_states(plant, n, 11), expected):
            assert got.tobytes() == want.tobytes()


def test_a_bias_zero_on_both_sides_passes_with_an_absolute_control_and_a_note(tmp_path):
    """No parameter moves the bias of a slide with gravity across it, on either side: the
    shared rule (checks.zero_quantity_control) makes it a passing check whose control, twice
    the detection threshold added to the twin's bias, fails, with a note saying so."""
    from zero_bias import plant as xslider

    from el_harness.validate import checks

    plant = xslider(tmp_path)
    s = crosscheck.engine_samples(plant, *crosscheck.sample_states(plant, 200, 0))
    assert not np.any(s.bias)  # the premise: the engine has no bias force here
    results = {r.name: r for r in crosscheck.compare(plant, s)}
    bias = results["bias"]
    assert bias.passed and bias.max_abs_error == 0.0
    assert bias.control.failed
    assert bias.control.max_rel_error == pytest.approx(checks.CONTROL_MULTIPLE * bias.tolerance)
    assert checks.ZERO_NOTE in bias.extra["note"] and "absolute" in bias.extra["note"]
    assert all(r.passed for r in results.values()), results
    assert all("note" not in r.extra for n, r in results.items() if n != "bias")


def test_a_twin_bias_against_a_zero_bias_engine_still_fails(tmp_path):
    """The negative control of the rule: a twin with a bias force of 3 detection thresholds
    where the engine has none fails the bias check (the rule does not apply: the twin's side
    is not zero), and so does any larger one."""
    from zero_bias import plant as xslider

    clean = xslider(tmp_path)
    s = crosscheck.engine_samples(clean, *crosscheck.sample_states(clean, 200, 0))
    threshold = next(r for r in crosscheck.compare(clean, s) if r.name == "bias").threshold
    for spurious in (3 * threshold, 1e-3, 1.0):
        bias = next(r for r in crosscheck.compare(xslider(tmp_path, spurious), s) if r.name == "bias")
        assert not bias.within_tolerance and not bias.passed, spurious
        assert "note" not in bias.extra


def test_the_zero_rule_applies_only_to_zero_at_a_nonzero_threshold():
    """checks.zero_quantity_control: no rule for a side above the threshold or holding a NaN;
    at a zero threshold its control cannot fail, so the check fails (no size to test at)."""
    from el_harness.validate import checks

    zero = np.zeros((5, 2))

    def measure(bad):
        return checks.scaled_errors(bad, zero, 1.0)

    tol = 1e-13
    ctl, note = checks.zero_quantity_control("bias", zero, zero, tol, tol, measure, ("the twin", "the engine"))
    assert ctl.failed and ctl.max_rel_error == pytest.approx(checks.CONTROL_MULTIPLE * tol)
    assert checks.ZERO_NOTE in note
    assert checks.zero_quantity_control("bias", zero, zero + 0.5 * tol, tol, tol, measure, ("a", "b")) is not None
    assert checks.zero_quantity_control("bias", zero, zero + 2 * tol, tol, tol, measure, ("a", "b")) is None
    nan = zero.copy()
    nan[3, 1] = np.nan
    assert checks.zero_quantity_control("bias", nan, zero, tol, tol, measure, ("a", "b")) is None
    ctl, _ = checks.zero_quantity_control("bias", zero, zero, 0.0, tol, measure, ("a", "b"))
    assert not ctl.failed
