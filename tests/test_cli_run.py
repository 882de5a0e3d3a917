"""``harness list`` and ``harness run``: JSON shape, exit codes, config printing, bad input."""

import json

import numpy as np
import pytest

from conftest import run_cli
from test_numfmt import long_numbers


def test_list():
    proc = run_cli("list", "--json")
    assert proc.returncode == 0
    names = {r["name"] for r in json.loads(proc.stdout)}
    assert "arm-nfctsm" in names and "car-funnel-blr2018-disturbed" in names


def test_run_json_shape():
    proc = run_cli("run", "arm-nfctsm", "--backend", "analytic", "--duration", "0.5", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for key in ("scenario", "backend", "status", "t_end", "log", "metrics", "final_state"):
        assert key in out
    assert out["status"] == "completed" and out["backend"] == "analytic"
    assert set(out["final_state"]) == {"q", "qvel", "xi", "theta_hat"}
    m = out["metrics"]
    for key in ("constraint", "max_abs_error", "final_abs_error", "overshoot", "settling_time", "peak_abs_u",
                "control_energy", "total_variation_u", "wall_time", "steps_per_second"):
        assert key in m


def test_show_config_prints_resolved_toml():
    proc = run_cli("run", "arm-nfctsm", "--show-config", "--set", "controller.epsilon=0.01")
    assert proc.returncode == 0
    assert "epsilon = 0.01" in proc.stdout and "[simulation]" in proc.stdout
    assert "u_guard = 1000000000.0" in proc.stdout  # defaults are shown too


def test_diverged_run_exits_1():
    proc = run_cli("run", "arm-nfctsm", "--duration", "0.5", "--set", "simulation.timestep=1e-3", "--json")
    assert proc.returncode == 1
    assert json.loads(proc.stdout)["status"] in ("diverged", "boundary")


@pytest.mark.parametrize("args,match", [
    (("run", "arm-nfctms"), "did you mean 'arm-nfctsm'"),
    (("run", "arm-nfctsm", "--backend", "gpu"), "unknown backend 'gpu'"),
    (("run", "arm-nfctsm", "--set", "controller.gamma1=1.5"), "gamma1 must lie in (0.5, 1)"),
    (("run", "arm-nfctsm", "--set", "controller.gama1=0.8"), "did you mean 'gamma1'"),
    (("run", "arm-nfctsm", "--duration", "-1"), "--duration must be a positive number"),
    (("run", "/nonexistent/x.toml"), "not found"),
    (("run", "arm-nfctsm", "--set", "initial.qpos=[2.0, 0.0]"), "rho(0)"),
])
def test_bad_input_exits_2_in_one_line(args, match):
    proc = run_cli(*args)
    assert proc.returncode == 2, proc.stdout
    assert match in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_malformed_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[model\nname = 1")
    proc = run_cli("run", str(path))
    assert proc.returncode == 2 and "not valid TOML" in proc.stderr


def test_find_max_period_bisects():
    proc = run_cli("run", "arm-nfctsm", "--duration", "0.02", "--find-max-period", "--period-bounds",
                   "1e-6", "1e-3", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    lo, hi = out["max_stable_period"], out["min_unstable_period"]
    assert 1e-6 <= lo < hi <= 1e-3 and hi / lo <= 1.1
    assert all(p["stable"] == (p["period"] <= lo) for p in out["history"])


def test_find_max_period_reports_bounds_that_do_not_bracket():
    proc = run_cli("run", "car-computed-torque", "--duration", "0.02", "--find-max-period",
                   "--period-bounds", "1e-5", "1e-4")
    assert proc.returncode == 0 and "stable up to the upper bound" in proc.stdout
    assert long_numbers(proc.stdout) == []
    proc = run_cli("run", "arm-nfctsm", "--duration", "0.02", "--find-max-period", "--period-bounds", "1e-3", "1e-2")
    assert proc.returncode == 1 and "unstable already at the lower bound" in proc.stdout
    assert long_numbers(proc.stdout) == []


def _import_interrupted_by_ctrl_c(args):
    """What pybind11 makes of a KeyboardInterrupt inside an extension's initialization."""
    import os
    import signal
    import time

    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)  # the handler raises KeyboardInterrupt here
    except KeyboardInterrupt:
        raise ImportError("initialization failed") from None
    raise AssertionError("no SIGINT arrived")


def _plain_import_error(args):
    raise ImportError("initialization failed")


def test_ctrl_c_that_became_another_exception_exits_130(monkeypatch, capsys):
    """A Ctrl-C during harness run's lazy ``import mujoco`` came out as ImportError: exit 130, one
    line; the same ImportError without a signal is still a traceback (not hidden as an interrupt)."""
    import signal

    from el_harness import cli

    monkeypatch.setattr(cli, "cmd_list", _import_interrupted_by_ctrl_c)
    assert cli.main(["list"]) == 130
    assert capsys.readouterr().err == "harness: interrupted (SIGINT)\n"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    monkeypatch.setattr(cli, "cmd_list", _plain_import_error)
    with pytest.raises(ImportError):
        cli.main(["list"])


def test_find_max_period_with_a_horizon_shorter_than_the_upper_bound_is_bad_input():
    """Probes of fewer than one control period ran zero steps and used to count as stable."""
    proc = run_cli("run", "arm-nfctsm", "--duration", "0.005", "--find-max-period", "--period-bounds", "1e-6", "1e-2")
    assert proc.returncode == 2, proc.stdout
    assert "horizon 0.005 s" in proc.stderr and "0.01 s" in proc.stderr and "stable" not in proc.stdout
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_a_probe_without_a_whole_period_in_the_horizon_never_counts_as_stable():
    from el_harness.sim import periods, scenario
    from el_harness.errors import InputError

    sc = scenario.load("arm-computed-torque", ["logging.enabled=false"], 1e-3)
    with pytest.raises(InputError, match="horizon 0.001 s"):
        periods.stable(sc, 2e-3)


def test_period_bounds_without_find_max_period_is_bad_input():
    proc = run_cli("run", "arm-nfctsm", "--duration", "0.001", "--period-bounds", "1e-6", "1e-3")
    assert proc.returncode == 2, proc.stdout
    assert "--period-bounds" in proc.stderr and "--find-max-period" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_run_says_when_the_engine_stops_before_the_duration():
    args = ("run", "arm-computed-torque", "--duration", "0.0016", "--set", "simulation.timestep=1e-3",
            "--set", "logging.enabled=false")
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    first, note = proc.stdout.splitlines()[:2]
    assert first.endswith("completed at t = 0.001 s")
    assert "not a whole number" in note and "0.0016 s" in note
    out = json.loads(run_cli(*args, "--json").stdout)
    assert out["t_end"] == 0.001 and out["duration"] == 0.0016 and len(out["notes"]) == 1


def test_text_output_formats_settling_times():
    """It printed the raw list: '[np.float64(0.3573), None]' (issue #17's text-output list)."""
    from el_harness import cli
    from el_harness.sim.runner import RunResult

    m = {"constraint": {"violations": [0], "violation_time": [0.0], "first_violation": None, "min_margin": [0.1]},
         "max_abs_error": [0.1], "final_abs_error": [0.01], "settling_time": [np.float64(0.35734), None],
         "peak_abs_u": 1.0, "control_energy": 1.0, "total_variation_u": 1.0, "wall_time": 1.0,
         "steps_per_second": 1.0, "steps_kind": "physics steps"}
    r = RunResult("x", "engine", "completed", "", 1.0, 1, 1.0, m, {}, None, np.zeros((0, 1)), [])
    line = next(ln for ln in cli.format_run(r).splitlines() if "settling" in ln)
    assert line.split(None, 2)[2] == "0.3573 s, not settled"


@pytest.mark.parametrize("backend", ["engine", "analytic"])
def test_run_and_replay_print_numbers_to_4_significant_digits(backend, tmp_path):
    """Issue #17: the final state printed 17 digits, and lists their repr."""
    proc = run_cli("run", "arm-nfctsm", "--backend", backend, "--duration", "0.05", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    log = next(tmp_path.glob("*.mcap"))
    text = proc.stdout.replace(str(log), "LOG")
    assert "final state        q [" in text and long_numbers(text) == [], text
    proc = run_cli("replay", str(log), "--verify")
    assert proc.returncode == 0 and "verify: PASS" in proc.stdout, proc.stdout + proc.stderr
    text = proc.stdout.replace(str(log), "LOG")
    assert "max |e| " in text and long_numbers(text) == [], text
