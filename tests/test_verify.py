"""replay --verify compares everything a log states, and fails when it can compare little or nothing.

Every tampered log here is a valid MCAP (fresh CRCs, consistent summary, ``tests/tamper.py``):
only the comparison with the re-run can catch it.
"""

import zlib
from pathlib import Path

import numpy as np
import pytest

import tamper
from conftest import run_cli
from el_harness import replay
from el_harness.sim import runner, scenario
from el_harness.log import read_log, recover

OTHER_VERSIONS = {"mujoco": "3.2.0", "numpy": "1.26.4"}


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    out = tmp_path_factory.mktemp("verify")
    sc = scenario.load("arm-nfctsm-disturbed", duration=0.3)
    return Path(runner.run(sc, "engine", out_dir=out).log)


def test_an_untouched_copy_passes(log, tmp_path):
    """The positive control: a log rewritten without change verifies (so failures below are the change's)."""
    same = tamper.write(tamper.copy_of(read_log(log)), tmp_path / "same.mcap")
    v = replay.verify(same)
    assert v["passed"] and v["bit_identical"] and not v["problems"], v["problems"]
    assert v["compared"] > 1000
    other = tmp_path / "versions.mcap"
    tamper.tampered(log, other, lambda d, rng: "", None, versions=OTHER_VERSIONS)
    v = replay.verify(other)
    assert v["passed"] and v["versions_differ"] and v["tolerance"] > 0, v["problems"]


@pytest.mark.parametrize("tampering", tamper.TAMPERINGS, ids=lambda f: f.__name__)
def test_every_tampering_fails(log, tmp_path, tampering):
    rng = np.random.default_rng(zlib.crc32(tampering.__name__.encode()))
    bad = tmp_path / "bad.mcap"
    what = tamper.tampered(log, bad, tampering, rng)
    read_log(bad)  # a valid file: only the comparison can catch it
    v = replay.verify(bad)
    assert not v["passed"] and v["problems"], what


@pytest.mark.parametrize("tampering", [t for t in tamper.TAMPERINGS if t not in tamper.SAME_VERSIONS_ONLY],
                         ids=lambda f: f.__name__)
def test_tampering_fails_with_other_versions_too(log, tmp_path, tampering):
    """With other recorded versions a tolerance applies; NaN on one side, a missing channel or a
    forged metric is still a failure (an all-NaN channel once made the scale NaN and passed)."""
    bad = tmp_path / "bad.mcap"
    what = tamper.tampered(log, bad, tampering, np.random.default_rng(3), versions=OTHER_VERSIONS)
    v = replay.verify(bad)
    assert v["versions_differ"] and not v["passed"], what


def test_cli_names_what_is_wrong(log, tmp_path):
    bad = tmp_path / "no_channels.mcap"
    d = tamper.copy_of(read_log(log))
    d.channels, d.fields = {}, {}
    tamper.write(d, bad)
    proc = run_cli("replay", str(bad), "--verify")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "verify: FAIL" in proc.stdout and "channel /state: missing from the log" in proc.stdout
    assert "nothing was compared" in proc.stdout


def test_a_salvaged_log_never_passes(tmp_path):
    """A truncated log recovered without its run record: its rows are genuine but its end unknown."""
    sc = scenario.load("arm-nfctsm-disturbed", duration=1.2)  # several 0.5 s flush windows
    log = Path(runner.run(sc, "engine", out_dir=tmp_path).log)
    cut = tmp_path / "cut.mcap"
    blob = log.read_bytes()
    cut.write_bytes(blob[: len(blob) * 2 // 3])
    salvaged = tmp_path / "salvaged.mcap"
    recover(cut, salvaged)
    v = replay.verify(salvaged)
    assert not v["passed"] and any("no run record" in p for p in v["problems"])
    # the rows that survived are still compared, and are the run's own
    q = v["channels"]["/state"]["q"]
    assert q["common_rows_identical"] and "rows in the log" in q["note"]
    assert not any(p.startswith("/state.q[:") for p in v["problems"])


def test_a_log_from_before_simulation_seed_was_removed_verifies_with_a_note(log, tmp_path):
    """Older builds recorded simulation.seed (which never had an effect) and a run-record seed."""
    from el_harness.log import runlog

    d = tamper.copy_of(read_log(log))
    del d.metadata["scenario"]["log_format"]  # format 1: a run record with seed, without duration and notes
    d.metadata["scenario"]["config"]["simulation"]["seed"] = 0
    run = d.metadata["run"]
    del run["duration"], run["notes"]
    run["seed"] = 0
    run["scenario_sha256"] = runlog.scenario_sha256(d.metadata["scenario"]["config"])
    old = tamper.write(d, tmp_path / "old.mcap")
    v = replay.verify(old)
    assert v["passed"], v["problems"]
    assert any("simulation.seed" in n for n in v["notes"]) and any(n.startswith("run.seed ignored") for n in v["notes"])
    d.metadata["run"]["scenario_sha256"] = "0" * 64  # the record's own hash is still checked
    v = replay.verify(tamper.write(d, tmp_path / "old-forged.mcap"))
    assert not v["passed"] and any("scenario_sha256" in p for p in v["problems"])


@pytest.mark.parametrize("key", ["duration", "notes", "backend", "scenario"])
def test_a_run_record_entry_removed_fails_in_either_format(log, tmp_path, key):
    """Found by the bad-metadata campaign: entries outside a fixed list passed when removed."""
    d = tamper.copy_of(read_log(log))
    del d.metadata["run"][key]
    assert not replay.verify(tamper.write(d, tmp_path / "v2.mcap"))["passed"]
    del d.metadata["scenario"]["log_format"]  # posing as a format-1 log does not help
    assert not replay.verify(tamper.write(d, tmp_path / "v1.mcap"))["passed"]
