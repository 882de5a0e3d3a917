"""The claims registry: verdicts come from measurements, and a changed measurement flips them."""

import copy

import pytest

from el_harness.reproduce import claims


def metrics(**over):
    base = {"constraint": {"violations": [0, 0]}, "control_energy": 100.0, "control_energy_late": 10.0,
            "peak_abs_u": 50.0, "settling_time": [0.5, 0.6], "final_abs_error": [1e-6, 2e-6], "rho_T": 0.01,
            "status": "completed", "law_min_margin": 0.2, "xi_monotone": True, "xi_min_after_start": 1e-3}
    base.update(over)
    return base


def table():
    tf = {"p1-tf0.5": metrics(control_energy=300.0, peak_abs_u=90.0, control_energy_late=30.0),
          "p1-tf1": metrics(control_energy=200.0, peak_abs_u=70.0, control_energy_late=20.0)}
    runs = {**tf, "p2-nfctsm": tf["p1-tf1"],
            "p2-blr2018": metrics(control_energy=500.0, control_energy_late=50.0, settling_time=[None, 1.0], final_abs_error=[0.03, 0.01]),
            "p2-bir2021": metrics(control_energy=600.0, control_energy_late=60.0, settling_time=[None, None], final_abs_error=[0.03, 0.02]),
            "p3-nfctsm": metrics(final_abs_error=[1e-9]),
            "p3-blr2018": metrics(final_abs_error=[0.05], control_energy=1000.0, control_energy_late=100.0)}
    return {(c, b): copy.deepcopy(runs) for c in claims.CASES for b in claims.BACKENDS}


def verdict(claim_id, t):
    claim = next(c for c in claims.CLAIMS if c.id == claim_id)
    return claims.evaluate(claim, t, tf_values=(0.5, 1))


@pytest.mark.parametrize("claim", [c.id for c in claims.CLAIMS])
def test_every_claim_evaluates(claim):
    v = verdict(claim, table())
    assert v.verdict == "held", (claim, v.outcomes)


def test_changing_one_measurement_flips_to_a_stated_condition():
    t = table()
    t[("disturbed", "engine")]["p1-tf0.5"]["constraint"]["violations"] = [3, 0]
    v = verdict("P1-constraint", t)
    assert v.verdict == "held only under a stated condition"
    assert "disturbed (engine)" not in v.reason and "nominal (analytic)" in v.reason


def test_changing_every_measurement_flips_to_did_not_hold():
    t = table()
    for cond in t.values():
        cond["p2-nfctsm"]["control_energy"] = 1e6
    assert verdict("P2-energy", t).verdict == "did not hold"


def test_effort_needs_a_margin_not_noise():
    t = table()
    for cond in t.values():
        cond["p1-tf0.5"]["control_energy"] = cond["p1-tf1"]["control_energy"] * 1.001  # 0.1 %: not measurable
    assert verdict("P1-effort-energy", t).verdict == "did not hold"


def test_missing_run_is_not_measured():
    t = table()
    for cond in t.values():
        del cond["p3-blr2018"]
    v = verdict("P3-energy", t)
    assert v.verdict == "not measured"
