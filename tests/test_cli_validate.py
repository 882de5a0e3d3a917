"""``harness validate``: JSON shape, exit codes, one-line errors."""

import json

import pytest

from conftest import ROOT, run_cli
from test_numfmt import long_numbers


@pytest.fixture(scope="module")
def validate_json():
    proc = run_cli("validate", "--json", "--samples", "200")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_json_has_every_check_per_model(validate_json):
    assert validate_json["passed"] is True
    assert set(validate_json["models"]) == {"two_link_arm", "mass_on_car"}
    for model in validate_json["models"].values():
        for name in ("mass_matrix", "bias", "passive", "inverse_dynamics", "spd", "skew", "power_balance"):
            check = model["checks"][name]
            for key in ("max_abs_error", "max_rel_error", "tolerance", "passed", "reason",
                        "tolerance_derivation", "threshold", "scale", "unit"):
                assert key in check
            assert check["passed"] and check["negative_control"]["failed"]
            # Each tolerance says how it was derived from the model's own scale.
            assert check["tolerance_derivation"].startswith("tolerance ")
            assert check["threshold"] == pytest.approx(check["tolerance"] * check["scale"])
        assert "probe_scales" in model["checks"]["mass_matrix"]
        acc = model["accuracy"]
        assert set(acc["orders"]) == {"Euler", "implicit", "implicitfast", "RK4"}


def test_done_when_numbers(validate_json):
    for model in validate_json["models"].values():
        assert model["checks"]["mass_matrix"]["max_rel_error"] <= 1e-8
        assert model["checks"]["bias"]["max_rel_error"] <= 1e-10
        assert model["checks"]["passive"]["max_rel_error"] <= 1e-10


def test_table_output():
    proc = run_cli("validate", "--model", "mass_on_car", "--samples", "50", "--no-accuracy")
    assert proc.returncode == 0
    assert "mass_matrix" in proc.stdout and "ALL CHECKS PASSED" in proc.stdout
    assert "= 1000 × eps × max|M| (5 kg)" in proc.stdout  # the tolerance with its derivation
    assert "samples:  mass_on_car.SAMPLE_SCALE" in proc.stdout
    assert long_numbers(proc.stdout.replace(str(ROOT), "ROOT")) == []  # alpha=0.785398 had 6 digits


def test_small_arm_passes_with_scaled_tolerances(tmp_path):
    """A correct 50 g / 10 cm arm from a user's MJCF: before the tolerances followed the
    model's scale it failed mass_matrix (its control blind under a 1 SI-unit floor) and the
    power balance (fixed 20 N m probe forces)."""
    from el_harness.models import two_link_arm as arm

    path = tmp_path / "small_arm.xml"
    text = (arm.XML_PATH.read_text().replace('fromto="0 0 0 1 0 0"', 'fromto="0 0 0 0.1 0 0"')
            .replace('pos="1 0 0"', 'pos="0.1 0 0"').replace('mass="1"', 'mass="0.05"'))
    path.write_text(text)
    proc = run_cli("validate", "--model", "two_link_arm", "--mjcf", str(path), "--samples", "50",
                   "--no-accuracy", "--json")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr
    checks = json.loads(proc.stdout)["models"]["two_link_arm"]["checks"]
    assert checks["mass_matrix"]["scale"] == pytest.approx(0.05 * 0.1**2 * 5, rel=1e-3)
    assert all(c["passed"] and c["negative_control"]["failed"] for c in checks.values())


@pytest.mark.parametrize("args,match", [
    (("validate", "--model", "arm"), "unknown model 'arm'"),
    (("validate", "--samples", "0"), "positive integer"),
    (("validate", "--samples", "x"), "positive integer"),
    (("validate", "--model", "two_link_arm", "--mjcf", "/nonexistent.xml"), "not found"),
    (("validate", "--mjcf", "/nonexistent.xml"), "not found"),
    (("frobnicate",), "invalid choice"),
])
def test_bad_input_exits_2_with_one_line(args, match):
    proc = run_cli(*args)
    assert proc.returncode == 2
    assert match in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr


def test_malformed_mjcf_exits_2(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text("<mujoco><worldbody><body></mujoco>")
    proc = run_cli("validate", "--model", "two_link_arm", "--mjcf", str(path))
    assert proc.returncode == 2 and "does not compile" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_failing_check_exits_1(tmp_path):
    from el_harness.models import two_link_arm as arm

    path = tmp_path / "armature.xml"
    path.write_text(arm.XML_PATH.read_text().replace('armature="0"', 'armature="0.01"'))
    proc = run_cli("validate", "--model", "two_link_arm", "--mjcf", str(path), "--samples", "20",
                   "--no-accuracy", "--json")
    assert proc.returncode == 1
    out = json.loads(proc.stdout)
    assert out["passed"] is False
    assert out["models"]["two_link_arm"]["checks"]["mass_matrix"]["passed"] is False
