"""Run logs end to end: what the runner writes, replay/verify, salvage after SIGKILL, signals."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, run_cli
from el_harness import replay
from el_harness.log import runlog
from el_harness.sim import runner, scenario
from el_harness.log import RunLogWriter, read_log, read_summary, recover


@pytest.fixture(scope="module")
def engine_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runlog")
    sc = scenario.load("arm-nfctsm-disturbed", duration=1.2)  # several 0.5 s flush windows
    r = runner.run(sc, "engine", out_dir=out)
    return sc, r


def test_log_name_and_round_trip(engine_run):
    sc, r = engine_run
    path = Path(r.log)
    assert path.suffix == ".mcap" and path.name.startswith("arm-nfctsm-disturbed-engine-")
    assert not Path(str(path) + ".partial").exists()
    data = read_log(path)
    fresh = runlog.channel_arrays(r.layout, r.records, "engine")
    for topic, fields in fresh.items():
        for f, arr in fields.items():
            assert np.array_equal(data.channels[topic][f], arr), (topic, f)


def test_counts_metadata_and_attachments(engine_run):
    sc, r = engine_run
    data = read_log(r.log)
    run = data.metadata["run"]
    assert run["message_counts"] == data.message_counts
    assert run["status"] == "completed" and run["scenario_sha256"] == runlog.scenario_sha256(sc.config)
    assert data.metadata["scenario"]["config"] == json.loads(json.dumps(sc.config))
    assert set(data.metadata["versions"]) >= {"harness", "git_commit", "mujoco", "dm_control", "numpy", "scipy",
                                               "python", "platform"}
    assert b"payload" in data.attachments["model.xml"]  # the mismatch is in the engine's MJCF
    assert b"payload" not in data.attachments["nominal.xml"]
    names = [e["name"] for e in data.events]
    assert names[0] == "start" and names[-1] == "end"
    assert data.metadata["metrics"]["peak_abs_u"] == r.metrics["peak_abs_u"]


def test_summary_without_reading_chunks(engine_run):
    _, r = engine_run
    s = replay.summary(r.log)
    assert s["status"] == "completed" and s["channels"]["/state"] == len(r.records)


def test_verify_passes_on_a_fresh_log(engine_run):
    _, r = engine_run
    v = replay.verify(r.log)
    assert v["passed"] and v["bit_identical"] and not v["versions_differ"] and not v["harness_differs"]


def _reencode_with_one_change(src: Path, dst: Path, *, value=True, versions=None):
    """A valid MCAP (fresh CRCs) with the same content except one logged value (``value``)
    and/or the recorded versions updated with ``versions``."""
    data = read_log(src)
    with RunLogWriter(dst) as w:
        for topic, widths in data.fields.items():
            w.add_channel(topic, widths)
        for name, rec in data.metadata.items():
            if name == "versions" and versions:
                rec = {**rec, **versions}
            w.metadata(name, rec)
        for name, blob in data.attachments.items():
            w.attachment(name, "application/xml", blob)
        for topic, fields in data.channels.items():
            arrays = {k: v.copy() for k, v in fields.items() if k != "t"}
            if topic == "/tracking" and value:
                arrays["e"][len(arrays["e"]) // 2, 0] += 1e-9
            w.write(topic, fields["t"], **arrays)
        for ev in data.events:
            w.event(ev["t"], {1: "DEBUG", 2: "INFO", 3: "WARNING", 4: "ERROR", 5: "FATAL"}[ev["level"]],
                    ev["name"], ev["message"])
    return dst


def test_verify_fails_on_a_changed_value(engine_run, tmp_path):
    _, r = engine_run
    bad = _reencode_with_one_change(Path(r.log), tmp_path / "changed.mcap")
    read_log(bad)  # a valid file: only the comparison can catch it
    v = replay.verify(bad)
    assert not v["passed"] and not v["bit_identical"]
    assert v["channels"]["/tracking"]["e"]["max_abs_diff"] == pytest.approx(1e-9, rel=1e-3)
    assert v["channels"]["/state"]["q"]["identical"]
    proc = run_cli("replay", str(bad), "--verify")
    assert proc.returncode == 1 and "FAIL" in proc.stdout


def test_verify_names_another_harness_build_and_still_compares_bit_for_bit(engine_run, tmp_path):
    _, r = engine_run
    old = {"git_commit": "0" * 40}
    same = _reencode_with_one_change(Path(r.log), tmp_path / "old_build.mcap", value=False, versions=old)
    v = replay.verify(same)
    assert v["passed"] and v["bit_identical"] and v["tolerance"] == 0.0 and not v["versions_differ"]
    assert v["harness_differs"]["git_commit"][0] == "0" * 40
    proc = run_cli("replay", str(same), "--verify")
    assert proc.returncode == 0 and "written by another harness build: git_commit 0000" in proc.stdout
    changed = _reencode_with_one_change(Path(r.log), tmp_path / "old_build_changed.mcap", versions=old)
    v = replay.verify(changed)
    assert not v["passed"] and v["tolerance"] == 0.0  # a build that changes results fails, and says why
    assert "git_commit" in v["harness_differs"]


def test_replay_cli_and_plot(engine_run, tmp_path):
    _, r = engine_run
    proc = run_cli("replay", r.log, "--plot", str(tmp_path / "figs"), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert all(Path(f).stat().st_size > 1000 for f in out["figures"])
    proc = run_cli("replay", str(tmp_path / "missing.mcap"))
    assert proc.returncode == 2 and "not found" in proc.stderr


def test_damaged_log_is_a_one_line_error(engine_run, tmp_path):
    _, r = engine_run
    blob = Path(r.log).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: len(blob) // 2])
    proc = run_cli("replay", str(cut))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    proc = run_cli("recover", str(cut), str(tmp_path / "salvaged.mcap"), "--json")
    assert proc.returncode == 0, proc.stderr
    kept = json.loads(proc.stdout)["kept"]
    assert 0 < kept["/state"] < len(r.records)


CHILD = """
import sys, json
from el_harness.sim import runner, scenario
sc = scenario.load("arm-nfctsm", duration=10.0)
def progress(frac):
    print(frac * sc.duration, flush=True)
runner.run(sc, "engine", log_file=sys.argv[1], progress=progress)
"""


def test_sigkill_then_recover_keeps_a_prefix_of_the_run(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True, env={**os.environ})
    t_seen = 0.0
    deadline = time.monotonic() + 120
    while t_seen < 1.3 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        t_seen = float(line)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = Path(str(path) + ".partial")
    assert partial.exists() and not path.exists()
    out = tmp_path / "salvaged.mcap"
    kept = recover(partial, out).kept
    data = read_log(out)
    t = data.channels["/state"]["t"]
    assert kept["/state"] == len(t) > 0
    # At most one flush interval (0.5 s of sim time) plus the block being encoded and the one
    # queued for the writer thread is lost.
    assert t[-1] >= t_seen - runlog.FLUSH_INTERVAL - 2 * runner.BLOCK_SECONDS - 1e-3
    # The salvaged prefix is exactly the same run's first part.
    ref = runner.run(scenario.load("arm-nfctsm", duration=float(t[-1]) + 0.01), "engine", out_dir=tmp_path / "ref")
    fresh = runlog.channel_arrays(ref.layout, ref.records, "engine")
    n = len(t)
    for topic in ("/state", "/tracking", "/internals"):
        for f, arr in data.channels[topic].items():
            assert np.array_equal(arr, fresh[topic][f][:n]), (topic, f)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_close_the_log(tmp_path, sig):
    path = tmp_path / "stopped.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    t_seen = 0.0
    while t_seen < 0.3:
        line = proc.stdout.readline()
        if not line:
            break
        t_seen = float(line)
    proc.send_signal(sig)
    proc.communicate(timeout=60)
    data = read_log(path)  # complete, CRC-checked
    assert data.metadata["run"]["status"] == "interrupted"
    assert data.events[-2]["name"] == "interrupted"
    assert data.metadata["run"]["message_counts"] == data.message_counts


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_cli_run_exits_130_or_143(tmp_path, sig, code):
    # A 60 s horizon (over 10 s of stepping) so the signal lands inside the run however fast
    # the engine is: a 10 s run once finished before a fixed 4 s sleep did.
    proc = subprocess.Popen([sys.executable, "-m", "el_harness", "run", "arm-nfctsm", "--duration", "60", "--out",
                             str(tmp_path), "--json"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob("*.mcap.partial")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    time.sleep(0.5)  # some steps into the run
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert json.loads(out)["status"] == "interrupted"
    assert err.strip().splitlines()[-1:] == [] or "Traceback" not in err


def test_sigterm_to_a_command_without_its_own_handler_exits_143(tmp_path):
    """validate has no handler of its own: SIGTERM used to end it at once (exit -15)."""
    proc = subprocess.Popen([sys.executable, "-m", "el_harness", "validate", "--samples", "1000000"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4)  # inside the sampling or the checks
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and err.strip().splitlines() == ["harness: interrupted (SIGTERM)"], err


def test_failed_run_still_leaves_a_readable_log(tmp_path):
    sc = scenario.load("arm-computed-torque", ["controller.kp=1e8", "controller.kd=1e5", "simulation.timestep=1e-3"], 1.0)
    r = runner.run(sc, "engine", out_dir=tmp_path)
    assert r.status == "diverged"
    data = read_log(r.log)
    assert data.metadata["run"]["status"] == "diverged"
    assert any(e["name"] == "divergence" for e in data.events)
    assert len(data.channels["/state"]["t"]) == len(r.records) > 0


def test_summary_of_partial_log_says_unfinished(tmp_path):
    path = tmp_path / "x.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    while True:
        line = proc.stdout.readline()
        if not line or float(line) > 0.8:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    out = tmp_path / "s.mcap"
    recover(Path(str(path) + ".partial"), out)
    assert replay.summary(out)["status"].startswith("unfinished")


def test_a_run_that_raises_leaves_a_log_that_says_so(tmp_path, monkeypatch):
    """An unexpected error inside a backend: the log is readable, its run record says error
    and why (before, it was a finished-looking .mcap with no run record)."""
    def broken(sc, nominal, true, layout, sink, progress, intr):
        raise RuntimeError("backend\nfailed")

    monkeypatch.setattr(runner, "run_engine", broken)
    sc = scenario.load("arm-computed-torque", duration=0.05)
    with pytest.raises(RuntimeError):
        runner.run(sc, "engine", log_file=tmp_path / "broken.mcap")
    data = read_log(tmp_path / "broken.mcap")
    run = data.metadata["run"]
    assert run["status"] == "error" and run["message"] == "RuntimeError: backend failed"
    assert run["message_counts"] == data.message_counts
    assert replay.summary(tmp_path / "broken.mcap")["status"] == "error"


def test_numba_jit_disabled_is_one_line_and_leaves_no_log(tmp_path):
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    for backend in ("engine", "engine-ode"):
        proc = subprocess.run([sys.executable, "-m", "el_harness", "run", "arm-computed-torque", "--backend", backend,
                               "--duration", "0.01", "--out", str(tmp_path / "out")], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert "NUMBA_DISABLE_JIT" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_run_out_that_is_a_file_is_one_line(tmp_path):
    (tmp_path / "afile").write_text("keep")
    proc = run_cli("run", "arm-computed-torque", "--duration", "0.01", "--out", str(tmp_path / "afile"))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "not a folder" in proc.stderr
