"""Inputs and outputs that once crashed a command: each is exit 2 and one line on stderr."""

import subprocess
import sys

import pytest

from conftest import ROOT, run_cli


def one_line_error(proc, code=2):
    lines = proc.stderr.strip().splitlines()
    return proc.returncode == code and len(lines) == 1 and lines[0].startswith("harness: error:")


def test_closed_stdout_and_full_device():
    pipe = subprocess.run(f"{sys.executable} -m harness list --json | true", shell=True, cwd=ROOT,
                          capture_output=True, text=True)
    assert "Traceback" not in pipe.stderr and "Exception ignored" not in pipe.stderr, pipe.stderr
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "el_harness", "list"], cwd=ROOT, stdout=full,
                              stderr=subprocess.PIPE, text=True)
    assert one_line_error(proc) and "No space left on device" in proc.stderr


@pytest.mark.parametrize("args, why", [
    (["validate", "--seed", "-1"], "--seed"),
    (["validate", "--samples", "1e9"], "--samples"),
    (["validate", "--samples", "2000000000"], "at most"),
    (["reproduce", "--out", "/proc/harness-test/x"], "--out"),
])
def test_bad_arguments_are_one_line(args, why):
    proc = run_cli(*args)
    assert one_line_error(proc) and why in proc.stderr, proc.stderr


def test_replay_plot_into_a_file_or_without_tracking(tmp_path):
    sys.path.insert(0, str(ROOT / "tests"))
    import tamper
    from el_harness.sim import runner, scenario
    from el_harness.log import read_log

    log = runner.run(scenario.load("arm-computed-torque", duration=0.02), "engine", out_dir=tmp_path).log
    (tmp_path / "afile").write_text("keep")
    proc = run_cli("replay", log, "--plot", str(tmp_path / "afile"))
    assert one_line_error(proc) and "not a folder" in proc.stderr
    d = tamper.copy_of(read_log(log))
    del d.channels["/tracking"], d.fields["/tracking"]
    bare = tamper.write(d, tmp_path / "no-tracking.mcap")
    proc = run_cli("replay", str(bare), "--plot", str(tmp_path / "figs"))
    assert one_line_error(proc) and "/tracking.e" in proc.stderr and not (tmp_path / "figs").exists()


def test_show_config_json_is_json_and_says_what_the_toml_says():
    import json
    import tomllib

    as_json = run_cli("run", "arm-nfctsm", "--show-config", "--json")
    as_toml = run_cli("run", "arm-nfctsm", "--show-config")
    assert as_json.returncode == 0 and as_toml.returncode == 0
    config = json.loads(as_json.stdout)
    assert config["controller"]["law"] == "nfctsm"
    assert config.keys() == tomllib.loads(as_toml.stdout).keys()
