"""Reliability, bad input (CI sample; the full campaigns: tests/reliability/reliability_campaigns.py).

Malformed MJCF, MJCF that compiles but does not fit, malformed scenarios and sweep files,
non-finite / out-of-range values, controller ranges over the whole real line: each is
accepted or rejected with a one-line HarnessError (CLI exit 2) before any step, never a
crash, a hang or a log that claims success.
"""

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import reliability_campaigns as C
import reliability_lib as rl
from el_harness.sim import runner, scenario
from el_harness.errors import InputError, InvalidParameter, ModelError
from el_harness.sim.plant import load_plant


def test_worker_detects_crashes_and_hangs(tmp_path):
    """The crash/hang detection the MJCF and scenario campaigns rely on can fire."""
    with rl.Worker(tmp_path, timeout=3.0) as w:  # 3 s: a real request takes < 0.3 s
        status, ans = w.submit({"kind": "mjcf", "model": "two_link_arm", "path": str(rl.MODELS["two_link_arm"])})
        assert status == "ok" and ans["outcome"] == "accepted"
        assert w.submit({"kind": "crash"}) == ("crashed", {"signal": "SIGSEGV"})
        assert w.submit({"kind": "hang"}) == ("hung", {})
        status, ans = w.submit({"kind": "mjcf", "model": "mass_on_car", "path": str(rl.MODELS["mass_on_car"])})
        assert status == "ok" and ans["outcome"] == "accepted" and w.restarts == 2


def test_mjcf_mutants_load_or_are_rejected(tmp_path):
    res = C.row_mjcf(tmp_path, n_per_model=60, seed=1)
    c = res["counts"]
    assert res["failures"] == [], res["failures"][:3]
    assert c["crashed"] == c["hung"] == c["bad_error"] == c["silent"] == 0
    assert sum(c.values()) == 120
    # the sample exercises both sides: mutants that load and validate, and rejected ones
    assert c["accepted"] >= 10 and c["rejected"] >= 40, c


@pytest.fixture(scope="module")
def mjcf_wrong(tmp_path_factory):
    return C.row_mjcf_wrong(tmp_path_factory.mktemp("mjcf-wrong"))


@pytest.mark.parametrize("case", sorted(C.mjcf_wrong_cases()))
def test_mjcf_that_compiles_but_does_not_fit_is_rejected(mjcf_wrong, case):
    rec = mjcf_wrong["cases"][case]
    assert rec["mujoco_compiles"], rec  # MuJoCo accepts it: the harness has to catch it
    assert rec["load_plant"] == "ModelError" and rl.one_line(rec["message"]), rec
    assert rec["cli_exit"] == 2 and len(rec["cli_stderr"].strip().splitlines()) == 1, rec
    assert rec["ok"], rec  # the expected words, and harness validate never started a check


@pytest.mark.parametrize("model, text, match", [
    ("two_link_arm", ('<motor name="u2" joint="q2" gear="1"', '<motor name="u2" joint="q2" gear="1" forcerange="-1 1"'),
     "must not be limited"),
    ("two_link_arm", ('<joint name="q1"/>', '<joint name="q1" actuatorfrcrange="-2 2"/>'), "must not be limited"),
    ("mass_on_car", ('<flag contact="disable"', '<flag actuation="disable" contact="disable"'),
     "actuation must not be disabled"),
])
def test_limited_or_disabled_actuation_is_rejected(tmp_path, model, text, match):
    """Found by the MJCF campaign: these loaded and passed the dynamics cross-check (which
    never actuates) although the runner's u would be clamped or ignored."""
    path = tmp_path / "m.xml"
    path.write_text(rl.MODELS[model].read_text().replace(*text))
    assert path.read_text() != rl.MODELS[model].read_text()
    with pytest.raises(ModelError, match=match):
        load_plant(model, mjcf_path=path)


def test_scenario_mutants_resolve_or_are_rejected(tmp_path):
    res = C.row_scenarios(tmp_path, n=200, seed=1, run_fraction=0.2)
    c = res["counts"]
    assert res["failures"] == [], res["failures"][:3]
    assert c["bad_error"] == c["crashed"] == c["hung"] == c["bad_log"] == 0
    assert c["accepted"] >= 10 and c["rejected"] >= 100 and c["ran"] >= 1, c


# Each of these raised a TypeError/ValueError/OverflowError traceback before (found by the
# scenario campaign); now a one-line InputError naming the key. (path, value) on arm-nfctsm.
REGRESSIONS = {
    "table given as a number": ((("model",), 2), "[model] must be a table"),
    "initial as a number": ((("initial",), 5), "[initial] must be a table"),
    "reference as a bool": ((("reference",), False), "[reference] must be a table"),
    "controller as a list": ((("controller",), [1, 2]), "[controller] must be a table"),
    "mismatch as a number": ((("disturbance", "mismatch"), 5), "[disturbance.mismatch] must be a table"),
    "model name a list": ((("model", "name"), [1]), "unknown model"),
    "law a list": ((("controller", "law"), [True]), "unknown controller law"),
    "string controller value": ((("controller", "gamma1"), "abc"), "gamma1 must be a number"),
    "bool gain": ((("controller", "k1"), True), "k1 must be a number"),
    "list for a scalar field": ((("controller", "Tf"), [True, 0.5]), "Tf must be a number"),
    "string disturbance amplitude": ((("disturbance", "amplitude"), "abc"), "disturbance.amplitude must be a number"),
    "table as amplitude": ((("disturbance", "amplitude"), {"q": 1.0}), "disturbance.amplitude must be a number"),
    "phase/omega mismatch": ((("disturbance", "phase"), [0.0, 1.0, 2.0]), "disturbance.phase"),
    "string t_step": ((("disturbance", "extra"), [{"kind": "step", "amplitude": 1.0, "t_step": "abc"}]),
                      "disturbance.t_step"),
    "noise tones a string": ((("disturbance", "extra"), [{"kind": "noise", "amplitude": 1.0, "tones": "abc"}]),
                             "disturbance.tones"),
    "noise tones 1e12": ((("disturbance", "extra"), [{"kind": "noise", "amplitude": 1.0, "tones": 10**12}]),
                         "disturbance.tones"),
    "noise seed -1": ((("disturbance", "extra"), [{"kind": "noise", "amplitude": 1.0, "seed": -1}]),
                      "disturbance.seed"),
    "sensor tones 0": ((("disturbance", "sensor_noise"), {"q_std": 0.1, "tones": 0}), "sensor_noise.tones"),
    "sensor tones NaN": ((("disturbance", "sensor_noise"), {"q_std": 0.1, "tones": math.nan}), "sensor_noise.tones"),
    "sensor seed a string": ((("disturbance", "sensor_noise"), {"q_std": 0.1, "seed": "x"}), "sensor_noise.seed"),
    "u_max a string": ((("disturbance", "u_max"), "abc"), "disturbance.u_max must be a number"),
    "u_max nested": ((("disturbance", "u_max"), [[]]), "disturbance.u_max must be a number"),
    "integrator a list": ((("simulation", "integrator"), ["RK4"]), "simulation.integrator must be one of"),
    "1e300 s control period": ((("simulation", "control_period"), 1e300), "control_period"),
    "5e-324 s timestep": ((("simulation", "timestep"), 5e-324), "steps"),
    "log rate 1e300 Hz": ((("logging", "rate_hz"), 1e300), "logging.rate_hz"),
    "components adding up beyond 1e10": ((("disturbance", "extra"), [{"kind": "constant", "amplitude": [6e9, 0.0]},
                                                                      {"kind": "step", "amplitude": [6e9, 0.0]}]),
                                         "beyond 1e10"),
}


@pytest.mark.parametrize("case", sorted(REGRESSIONS))
def test_scenario_wrong_types_are_one_line_input_errors(case):
    (path, value), match = REGRESSIONS[case]
    raw = scenario.load_file(scenario.registered()["arm-nfctsm-disturbed"])
    table = raw
    for p in path[:-1]:
        table = table.setdefault(p, {})
    table[path[-1]] = value
    with pytest.raises(InputError) as info:
        scenario.resolve(raw, "x")
    assert match in str(info.value) and rl.one_line(str(info.value))


@pytest.mark.parametrize("variant, match", [({"mass_scale": "heavy"}, "mass_scale must be a number"),
                                            ({"payload_mass": {"kg": 1}}, "payload_mass must be a number"),
                                            ({"payload_mass": [0.1, 0.2]}, "payload_mass must be a number"),
                                            ({"mass_scale": [1.0, 2.0, 3.0]}, "mass_scale must be one number or 2")])
def test_variant_values_of_the_wrong_type_are_model_errors(variant, match):
    """Found by the scenario campaign (a mismatch value reached math.isfinite / np.asarray)."""
    with pytest.raises(ModelError, match=match):
        load_plant("two_link_arm", variant=variant)


def test_tiny_log_rate_does_not_overflow_the_engine_loop(tmp_path):
    """Found by the scenario campaign: rate 1e-300 Hz made the log period ~1e303 control ticks,
    an OverflowError in the compiled loop's int64 after the log file was created."""
    sc = scenario.load("arm-computed-torque", ["logging.rate_hz=1e-300"], 0.01)
    r = runner.run(sc, "engine", out_dir=tmp_path)
    assert r.status == "completed" and len(r.records) == 1  # only t = 0 is logged


def test_bad_inputs_exit_2_before_any_step_and_leave_no_log(tmp_path):
    res = C.row_cli_rejections(tmp_path, subprocess_cases=2)
    bad = [(r["case"], r["exit"], r["stderr"][:200], r["stepped"], r["files"]) for r in res["failures"]]
    assert not bad, bad
    assert len(res["cases"]) >= 90


def _law_fields():
    return [(law, field) for law, ranges in C.RANGES.items() for field in ranges]


WHOLE_LINE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10),
                       st.integers(-10**6, 10**6), st.sampled_from([0.0, -0.0, 0.5, 1.0, 0.05, 3.0, math.nan]))


@pytest.mark.parametrize("law_name, field", _law_fields())
@settings(max_examples=40, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(value=WHOLE_LINE)
def test_controller_ranges_over_the_whole_real_line(law_name, field, value):
    """Inside the documented range: accepted; outside (±inf, NaN included): InvalidParameter
    naming the field (``row_params`` runs the same property with 2000 examples per field)."""
    from el_harness import controllers
    lo, hi, lo_open, hi_open = C.RANGES[law_name][field]
    inside = C.in_range(float(value), lo, hi, lo_open, hi_open)
    law = controllers.get(law_name)
    if inside:
        law.Params(**{field: value})
    else:
        with pytest.raises(InvalidParameter) as info:
            law.Params(**{field: value})
        assert field in str(info.value) and rl.one_line(str(info.value))


@pytest.mark.parametrize("law_name, field", _law_fields())
def test_controller_range_bounds_exactly(law_name, field):
    """The bounds themselves and their floating-point neighbours."""
    from el_harness import controllers
    law = controllers.get(law_name)
    lo, hi, lo_open, hi_open = C.RANGES[law_name][field]
    for b in (lo, hi):
        if not math.isfinite(b):
            continue
        for v in (math.nextafter(b, -math.inf), b, math.nextafter(b, math.inf)):
            if C.in_range(v, lo, hi, lo_open, hi_open):
                law.Params(**{field: v})
            else:
                with pytest.raises(InvalidParameter, match=field):
                    law.Params(**{field: v})


def test_per_output_gains():
    from el_harness.controllers import nfctsm

    nfctsm.Params(k1=(1.0, 2.0))
    for bad in ((1.0, -2.0), (1.0, math.nan), (), ((1.0,), (2.0,)), ("a", 1.0), (True, 1.0)):
        with pytest.raises(InvalidParameter, match="k1"):
            nfctsm.Params(k1=bad)
    with pytest.raises(InvalidParameter, match="k1 must be a scalar or have 2 entries"):
        scenario.load("arm-nfctsm", ["controller.k1=[1.0, 2.0, 3.0]"])


def test_initial_error_at_rho0_is_rejected_just_below_is_accepted(tmp_path):
    """|e(0)| >= rho(0) is rejected before any step (and before the log): exactly at the bound."""
    import numpy as np

    base = scenario.load("car-nfctsm", [], 0.01)
    nominal, _ = runner.plants(base)
    yd0 = float(base.reference[0, 0] * np.sin(base.reference[0, 2]) + base.reference[0, 3])
    rho0 = float(base.law_params.rho0 + base.law_params.rho_T)
    x_above = yd0 + rho0 * (1 + 1e-9)
    sc = scenario.load("car-nfctsm", [f"initial.qpos=[{x_above!r}, 0.0]"], 0.01)
    with pytest.raises(InvalidParameter, match=r"rho\(0\)"):
        runner.run(sc, "engine", out_dir=tmp_path / "above")
    assert not (tmp_path / "above").exists() or not list((tmp_path / "above").iterdir())
    x_below = yd0 + rho0 * (1 - 1e-6)
    sc = scenario.load("car-nfctsm", [f"initial.qpos=[{x_below!r}, 0.0]"], 0.01)
    runner.check_start(sc, nominal)  # accepted


def test_sweep_file_mutants_parse_or_are_rejected(tmp_path):
    res = C.row_sweeps(tmp_path, n=60, seed=1)
    if res.get("skipped"):
        pytest.skip(res["figure"])
    c = res["counts"]
    assert res["failures"] == [], res["failures"][:3]
    assert c["bad_error"] == c["crashed"] == c["hung"] == 0
    assert c["rejected"] >= 20, c


SWEEP_BUGS = {
    "range num 2**63 - 1": {"controller.kd": {"start": 1.0, "stop": 2.0, "num": 2**63 - 1}},
    "random num 1e30": {"disturbance.omega": {"random": {"low": 0.5, "high": 5.0, "num": 10**30}}},
    "range start a 1e30 int": {"controller.kd": {"start": 10**30, "stop": 2.0, "num": 3}},
}


# Found by the sweep campaign: a huge num or an integer beyond int64 reached numpy and raised
# IndexError / ValueError / UFuncTypeError instead of InputError.
@pytest.mark.parametrize("case", sorted(SWEEP_BUGS))
def test_sweep_grids_too_large_or_beyond_int64_are_input_errors(case):
    sweepspec = pytest.importorskip("el_harness.sweep.spec")
    with pytest.raises(InputError):
        sweepspec.parse({"base": "arm-computed-torque", "params": SWEEP_BUGS[case]}, None)
