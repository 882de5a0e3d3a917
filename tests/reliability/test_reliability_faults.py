"""Reliability, faults during a run (CI sample of tests/reliability/reliability_campaigns.py).

Divergence, a MuJoCo warning mid-run and a funnel boundary each stop the run at the step an
independent step-by-step loop says, with a finished log saying so; SIGKILL leaves a
recoverable prefix of the same run; SIGINT/SIGTERM a complete log; a full disk a one-line
LogError and a salvageable partial file; damaged logs only LogError or exactly the data.
"""

import copy

import numpy as np
import pytest

import reliability_campaigns as C
import reliability_lib as rl
from el_harness.sim import runner, scenario


def _check(res):
    bad = {k: {x: v[x] for x in ("status", "message", "steps", "oracle_first", "log_status", "time_monotone",
                                 "events") if x in v} for k, v in res["cases"].items() if not v["ok"]}
    assert not bad, bad


def test_divergence_stops_at_the_first_bad_step(tmp_path):
    res = C.row_divergence(tmp_path)
    _check(res)
    for v in res["cases"].values():
        assert v["late_control_steps"] == 0 and v["log_status"] == "diverged"


def test_oracle_sees_nothing_on_a_healthy_run():
    """The independent loop is not trigger-happy: a completed run has no stop event in it."""
    sc = scenario.load("car-computed-torque", ["simulation.timestep=1e-3"], 0.5)
    o = rl.oracle_engine(sc)
    assert all(o[k] is None for k in C.STOP_OF), o
    assert o["steps_run"] == 500
    assert runner.run(sc, "engine").status == "completed"


def test_mujoco_warning_mid_run_is_a_divergence_not_a_reset(tmp_path):
    res = C.row_warning(tmp_path)
    _check(res)
    for v in res["cases"].values():
        assert "BADQACC" in v["message"] or "BADQVEL" in v["message"], v["message"]
        assert v["time_monotone"] and v["last_logged_t"] < v["t_end"]


def test_funnel_boundary_reached(tmp_path):
    res = C.row_boundary(tmp_path)
    _check(res)
    assert {v["status"] for v in res["cases"].values()} == {"boundary"}


def test_sigkill_at_random_points_leaves_a_prefix_of_the_run(tmp_path):
    res = C.row_sigkill(tmp_path, trials=3, seed=1)
    assert not res["failures"], res["failures"]
    assert all(t["prefix"] and t["lengths"]["/state"] > 0 for t in res["trials"])


def test_sigint_and_sigterm_finish_the_log(tmp_path):
    res = C.row_signals(tmp_path, trials=1, seed=1)
    assert not res["failures"], res["failures"]
    assert {t["signal"] for t in res["trials"] if t["when"] == "running"} == {"SIGINT", "SIGTERM"}


def test_disk_full_on_a_tmpfs_and_on_dev_full(tmp_path):
    res = C.row_disk_full(tmp_path)
    assert res["ok"], {k: v for k, v in res.items() if k != "figure"}
    if res["skipped_tmpfs"]:
        pytest.skip("cannot mount a tmpfs here (needs root): only the /dev/full part ran, and passed")


def test_damaged_logs_raise_log_error_or_read_exactly(tmp_path):
    res = C.row_log_fuzz(tmp_path, n=400, seed=1)
    assert res["ok"], (res["counts"], res["failures"][:5])


def test_same_log_sees_a_one_bit_difference(tmp_path):
    """The fuzz's equality check can fail: one changed bit of one float, one changed event."""
    from el_harness.log import read_log

    data = read_log(C.small_run_log(tmp_path, 0.02))
    assert rl.same_log(data, copy.deepcopy(data))
    other = copy.deepcopy(data)
    q = other.channels["/state"]["q"]
    q.view(np.uint64)[3, 1] ^= 1
    assert not rl.same_log(data, other)
    other = copy.deepcopy(data)
    other.events[-1]["message"] += "!"
    assert not rl.same_log(data, other)
    other = copy.deepcopy(data)
    other.channels["/control"] = {k: v[:-1] for k, v in other.channels["/control"].items()}
    assert not rl.same_log(data, other)


def test_run_record_never_reaches_disk_ahead_of_the_data_it_counts(tmp_path):
    """Found by the SIGKILL campaign (a kill between the run record and the rename): metadata
    was written to the file while the chunk holding the last events was still in memory, so
    a salvaged log's run record claimed events it did not have. What is on disk right after
    ``metadata()`` (what a SIGKILL leaves) must hold everything written before it."""
    import shutil

    from el_harness.log import RunLogWriter, read_log, recover

    w = RunLogWriter(tmp_path / "run.mcap", flush_interval=0.5)
    w.add_channel("/state", {"q": 2})
    t = np.arange(100) * 1e-2  # 0 .. 0.99 s: two flush windows
    w.write("/state", t, q=np.column_stack([t, -t]))
    w.event(0.0, "INFO", "runner", "start")
    w.event(1.0, "INFO", "runner", "end")  # a new window: in a chunk of its own, in memory
    w.metadata("run", {"status": "completed", "events": 2})
    killed = tmp_path / "killed.mcap.partial"
    shutil.copy(w.partial_path, killed)  # the file as a SIGKILL here would leave it
    w.close()
    kept = recover(killed, tmp_path / "salvaged.mcap").kept
    data = read_log(tmp_path / "salvaged.mcap")
    # a run record that states no message counts cannot vouch for the data: status salvaged
    assert data.metadata["run"] == {"status": "salvaged", "recorded_status": "completed", "events": 2}
    assert kept == {"/events": 2, "/state": 100} and [e["message"] for e in data.events] == ["start", "end"]
