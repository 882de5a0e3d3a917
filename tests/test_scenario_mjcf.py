"""A scenario names its plant's own MJCF file: ``[model] mjcf``, relative to the scenario file."""

import hashlib
import os
import shutil

import pytest

from conftest import ROOT, run_cli
from el_harness.errors import InputError, ModelError
from el_harness.log import read_log
from el_harness.sim import runner, scenario

ARM_XML = ROOT / "models" / "two_link_arm.xml"


def heavier_arm(path, m2="1.5"):
    """The registered arm with the second tip mass changed: a different, still fitting plant."""
    text = ARM_XML.read_text()
    marker = '<body name="link2" pos="1 0 0">'
    head, tail = text.split(marker)
    tail = tail.replace('mass="1"', f'mass="{m2}"', 1)
    path.write_text(head + marker + tail)
    return path


def scenario_file(folder, mjcf="arm.xml", extra=""):
    (folder / "s.toml").write_text(f'[model]\nname = "two_link_arm"\nmjcf = "{mjcf}"\n{extra}\n'
                                   '[controller]\nlaw = "computed-torque"\n[simulation]\nduration = 0.05\n')
    return folder / "s.toml"


def test_the_file_is_found_beside_the_scenario_and_runs(tmp_path, monkeypatch):
    folder = tmp_path / "project"
    folder.mkdir()
    heavier_arm(folder / "arm.xml")
    monkeypatch.chdir(tmp_path)  # not the scenario's folder: the path is relative to the file
    sc = scenario.load(str(scenario_file(folder)))
    assert sc.mjcf_path == folder.resolve() / "arm.xml"
    assert sc.config["model"]["mjcf_sha256"] == hashlib.sha256((folder / "arm.xml").read_bytes()).hexdigest()
    nominal, true = runner.plants(sc)
    assert nominal.params.m2 == true.params.m2 == 1.5  # both the controller's model and the plant
    default = runner.plants(scenario.load("arm-computed-torque"))[1]
    assert default.params.m2 == 1.0


def test_a_changed_file_changes_the_resolved_scenario(tmp_path):
    heavier_arm(tmp_path / "arm.xml", "1.5")
    first = scenario.load(str(scenario_file(tmp_path))).config
    heavier_arm(tmp_path / "arm.xml", "1.25")
    second = scenario.load(str(scenario_file(tmp_path))).config
    assert first["model"]["mjcf"] == second["model"]["mjcf"]
    assert first["model"]["mjcf_sha256"] != second["model"]["mjcf_sha256"]  # a sweep's resume key sees it


def test_the_pin_refuses_another_content(tmp_path):
    heavier_arm(tmp_path / "arm.xml")
    digest = hashlib.sha256((tmp_path / "arm.xml").read_bytes()).hexdigest()
    assert scenario.load(str(scenario_file(tmp_path, extra=f'mjcf_sha256 = "{digest}"'))).mjcf_path
    heavier_arm(tmp_path / "arm.xml", "2")
    with pytest.raises(InputError, match="pins"):
        scenario.load(str(scenario_file(tmp_path, extra=f'mjcf_sha256 = "{digest}"')))


@pytest.mark.parametrize("value, match", [("missing.xml", "no such file"), (".", "not a regular file"),
                                          ("", "must be the path"), (3, "must be the path")])
def test_bad_paths_are_one_line(tmp_path, value, match):
    (tmp_path / "s.toml").write_text(f'[model]\nname = "two_link_arm"\nmjcf = {value!r}\n'.replace("'", '"')
                                     + '[controller]\nlaw = "computed-torque"\n')
    with pytest.raises(InputError, match=match):
        scenario.load(str(tmp_path / "s.toml"))


def test_a_file_that_does_not_fit_the_twin_fails_at_the_run_in_one_line(tmp_path):
    (tmp_path / "arm.xml").write_text(ARM_XML.read_text().replace('name="q2"', 'name="elbow"'))
    sc = scenario.load(str(scenario_file(tmp_path)))
    with pytest.raises(ModelError):
        runner.plants(sc)


def test_a_log_verifies_from_its_attachment_after_the_file_is_gone(tmp_path):
    heavier_arm(tmp_path / "arm.xml")
    proc = run_cli("run", str(scenario_file(tmp_path)), "--out", str(tmp_path / "logs"))
    assert proc.returncode == 0, proc.stderr
    (log,) = (tmp_path / "logs").glob("*.mcap")
    data = read_log(log)
    assert data.metadata["scenario"]["config"]["model"]["mjcf"] == str((tmp_path / "arm.xml").resolve())
    assert 'mass="1.5"' in data.attachments["model.xml"].decode()
    os.remove(tmp_path / "arm.xml")
    shutil.rmtree(tmp_path / "logs" / "verify", ignore_errors=True)
    check = run_cli("replay", str(log), "--verify")
    assert check.returncode == 0, check.stdout + check.stderr
