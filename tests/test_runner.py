"""The closed-loop runner on its three backends."""

import dataclasses

import numpy as np
import pytest

from el_harness.sim import runner, scenario

REGISTERED = sorted(scenario.registered())


def short(name, duration=0.3, **over):
    sets = [f"{k}={v}" for k, v in over.items()]
    return scenario.load(name, sets, duration)


@pytest.mark.parametrize("name", REGISTERED)
def test_analytic_and_engine_ode_agree(name):
    """Same solver and step control on two plants that agree to rounding (see harness validate).

    Each solve keeps its local error per step below rtol·|x| + atol; sharing the step
    sequence, their difference stays within a few of those units; 100× covers the horizon.
    """
    sc = short(name)
    a = runner.run(sc, "analytic")
    e = runner.run(sc, "engine-ode")
    assert a.status == e.status == "completed", (a.message, e.message)
    xa = np.concatenate([a.final_state[k] for k in a.final_state])
    xe = np.concatenate([e.final_state[k] for k in e.final_state])
    tol = 100 * (sc.rtol * np.abs(xa) + sc.atol)
    assert np.all(np.abs(xa - xe) <= tol), (xa, xe)
    assert a.records.shape == e.records.shape
    res = a.layout.columns()["residual"]
    assert np.all(np.isfinite(np.delete(a.records, np.r_[res], axis=1)))  # all but the engine-only residual


@pytest.mark.parametrize("name", REGISTERED)
def test_engine_runs_every_scenario(name):
    sc = short(name, duration=0.05)
    r = runner.run(sc, "engine")
    assert r.status == "completed", r.message
    assert np.all(np.isfinite(r.records))
    # Residual of the true analytic model against the engine's own qacc at logged states.
    assert np.abs(r.column("residual")).max() < 1e-8


def test_nfctsm_keeps_the_constraint_on_arm_nfctsm():
    r = runner.run(scenario.load("arm-nfctsm"), "analytic")
    assert r.status == "completed"
    assert r.metrics["constraint"]["violations"] == [0, 0]
    assert min(r.metrics["constraint"]["min_margin"]) > 0
    assert r.t_end == pytest.approx(10.0)


@pytest.mark.parametrize("name", ["arm-funnel-blr2018", "arm-funnel-bir2021", "arm-funnel-hackl2013",
                                  "car-funnel-blr2018", "car-funnel-bir2021"])
def test_funnel_laws_keep_the_error_in_their_funnel(name):
    r = runner.run(scenario.load(name, duration=3.0), "analytic")
    assert r.status == "completed", r.message
    assert np.all(r.column("law_margin") > 0)


def test_same_seed_gives_identical_arrays():
    sc = short("arm-nfctsm-disturbed", duration=0.02)
    a = runner.run(sc, "engine")
    b = runner.run(sc, "engine")
    assert np.array_equal(a.records, b.records, equal_nan=True)
    sc2 = short("arm-funnel-bir2021-disturbed", duration=0.2, **{"disturbance.sensor_noise.q_std": 1e-3})
    c = runner.run(sc2, "analytic")
    d = runner.run(sc2, "analytic")
    assert np.array_equal(c.records, d.records, equal_nan=True)  # residual is engine-only (NaN)


def test_diverging_engine_run_keeps_its_partial_results():
    sc = scenario.load("arm-computed-torque", ["controller.kp=1e8", "controller.kd=1e5",
                                               "simulation.timestep=1e-3"], 1.0)
    r = runner.run(sc, "engine")
    assert r.status == "diverged", r.message
    assert 0 < r.t_end < 1.0
    assert len(r.records) > 0 and np.all(np.isfinite(r.records[:, 1:5]))
    assert any(e["name"] == "divergence" for e in r.events)


def test_too_long_control_period_of_the_paper_law_stops():
    sc = scenario.load("arm-nfctsm", ["simulation.timestep=1e-3"], 1.0)
    r = runner.run(sc, "engine")
    assert r.status in ("diverged", "boundary"), r.status
    assert r.t_end < 0.1


def test_control_period_holds_the_input():
    sc = short("arm-computed-torque", duration=0.01, **{"simulation.timestep": 1e-4,
                                                        "simulation.control_period": 1e-3,
                                                        "logging.rate_hz": 1e4})
    r = runner.run(sc, "engine")
    assert r.status == "completed"
    assert len(r.records) == 10  # one row per control step (1 ms), logging capped at the control rate


def test_mismatch_changes_the_simulated_plant_only():
    sc = scenario.load("arm-computed-torque-disturbed", duration=0.2)
    nominal, true = runner.plants(sc)
    assert true.params.m2 == pytest.approx(1.2) and nominal.params.m2 == 1.0


def test_initial_error_outside_rho_is_rejected():
    from el_harness.errors import InvalidParameter

    sc = scenario.load("arm-nfctsm", ["initial.qpos=[1.5, 0.0]"], 0.1)
    with pytest.raises(InvalidParameter, match="rho"):
        runner.run(sc, "engine")


def test_logging_does_not_change_the_trajectory():
    sc = short("arm-nfctsm", duration=0.01)
    a = runner.run(sc, "engine")
    b = runner.run(dataclasses.replace(sc, log_rate_hz=10.0), "engine")
    assert np.array_equal(a.final_state["q"], b.final_state["q"])


def test_metrics_use_the_true_output_not_the_noisy_measurement():
    noisy = scenario.load("arm-computed-torque", ["disturbance.sensor_noise.q_std=0.01",
                                                  "disturbance.sensor_noise.seed=2"], 0.5)
    for backend in ("engine", "analytic"):
        r = runner.run(noisy, backend)
        # Logged e is y − y_d of the true state: y equals q exactly for the arm.
        assert np.array_equal(r.column("y"), r.column("q")), backend
        np.testing.assert_allclose(r.column("e"), r.column("q") - r.column("yd"), rtol=0, atol=1e-15)


def test_engine_stops_at_the_last_whole_step_not_past_the_duration(tmp_path):
    """1.6 ms at a 1 ms step is one step (t_end 1 ms, not 2 ms), and the result and the run
    record say that t_end is not the duration; a whole number of steps has no note."""
    from el_harness.log import read_log

    sc = scenario.load("arm-computed-torque", ["simulation.timestep=1e-3"], 1.6e-3)
    r = runner.run(sc, "engine", out_dir=tmp_path)
    assert r.status == "completed" and r.steps == 1 and r.t_end == 1e-3
    assert r.duration == 1.6e-3 and len(r.notes) == 1
    assert "not a whole number" in r.notes[0] and "0.0016" in r.notes[0] and "0.001 s" in r.notes[0]
    out = r.to_json()
    assert out["duration"] == 1.6e-3 and out["notes"] == r.notes
    run = read_log(r.log).metadata["run"]
    assert run["t_end"] == 1e-3 and run["duration"] == 1.6e-3 and run["notes"] == r.notes
    assert "seed" not in run  # simulation.seed never had an effect; the components' seeds are in the scenario
    whole = runner.run(scenario.load("arm-computed-torque", ["simulation.timestep=1e-3", "logging.enabled=false"],
                                     3e-3), "engine")
    assert whole.steps == 3 and whole.notes == [] and whole.t_end == pytest.approx(3e-3, rel=1e-15)
    # A held control period cut short by the duration: 7 steps, ticks at 0, 2, 4 and 6 ms.
    held = runner.run(scenario.load("arm-computed-torque", ["simulation.timestep=1e-3", "logging.enabled=false",
                                                            "simulation.control_period=2e-3"], 7.5e-3), "engine")
    assert held.steps == 7 and held.metrics["samples"] == 4 and len(held.notes) == 1
    # The ODE backends integrate to the duration itself.
    ode = runner.run(dataclasses.replace(sc, log_enabled=False), "analytic")
    assert ode.t_end == 1.6e-3 and ode.notes == []


@pytest.mark.parametrize("backend", ["analytic", "engine-ode"])
def test_ode_rows_hold_the_reference_disturbance_and_band_at_their_time(backend):
    """The sampled columns of an ODE run's rows, recomputed here from the scenario with numpy:
    y_d and its derivatives from the reference's (a, ω, φ, offset), D(t) from the bias, steps
    and tones, ρ from the law's band signal, e = y − y_d; and the metrics' peak |u| covers the
    rows' inputs (it is taken over every solver point as well)."""
    sc = short("arm-nfctsm-disturbed", duration=0.2)
    r = runner.run(sc, backend)
    cols = r.layout.columns()
    rec = r.records
    t = rec[:, 0]
    assert r.status == "completed" and len(t) == 201
    a, w, ph, off = (sc.reference[:, k][None, :] for k in range(4))
    arg = w * t[:, None] + ph
    assert np.allclose(rec[:, cols["yd"]], a * np.sin(arg) + off, rtol=0, atol=1e-14)
    assert np.allclose(rec[:, cols["yd_dot"]], a * w * np.cos(arg), rtol=0, atol=1e-14)
    assert np.allclose(rec[:, cols["yd_ddot"]], -a * w * w * np.sin(arg), rtol=0, atol=1e-14)
    dist = np.tile(sc.forces.bias, (len(t), 1))
    for j, t0, v in sc.forces.steps:
        dist[t >= t0, int(j)] += v
    for j, amp, om, phase in sc.forces.tones:
        dist[:, int(j)] += amp * np.sin(om * t + phase)
    assert sc.forces.tones.shape[0] > 0  # the disturbed scenario has tones to check
    assert np.allclose(rec[:, cols["disturbance"]], dist, rtol=0, atol=1e-14)
    sig = rec[:, cols["sig"]]
    assert np.array_equal(rec[:, cols["rho"]][:, 0], sig[:, -1])
    assert np.array_equal(rec[:, cols["e"]], rec[:, cols["y"]] - rec[:, cols["yd"]])
    assert (rec[:, cols["law_margin"]] > 0).all()
    assert r.metrics["peak_abs_u"] >= np.abs(rec[:, cols["u"]]).max()
