"""Reliability, determinism and load (CI sample of tests/reliability/reliability_campaigns.py).

Same scenario and seed: bit-identical logged signals; a log recorded with other versions is
reported by replay --verify; a long engine run and many runs in one process do not grow
memory or open files; a large log's summary prints in under a second.
"""

import numpy as np

import reliability_campaigns as C
import reliability_lib as rl


def test_same_scenario_and_seed_give_bit_identical_logs(tmp_path):
    res = C.row_determinism(tmp_path, cases=C.DETERMINISM_CASES[:2] + C.DETERMINISM_CASES[3:4], cross_process=1)
    assert not res["failures"], res["failures"]
    assert res["control_differs"]  # the comparison can fail: another noise seed is seen


def test_replay_verify_reports_other_versions(tmp_path):
    res = C.row_versions(tmp_path)
    assert res["ok"], res["output"] + "\n---\n" + res["control_output"]


def test_long_engine_run_memory(tmp_path):
    # 2e5 steps here (1 s of arm-nfctsm); the campaign runs 1e6
    res = C.row_memory(tmp_path, steps=200_000)
    assert res["ok"], res


def test_many_runs_in_one_process(tmp_path):
    res = C.row_many_runs(tmp_path, n=60)
    assert res["ok"], res["figure"]
    assert res["statuses"] == {"completed": 60}


def test_big_log_summary_in_under_a_second(tmp_path):
    # ~25 MB here (a 7 s engine run at 10 kHz); the campaign builds 1 GB
    res = C.row_big_log(tmp_path, size_mb=25, repeats=3)
    assert res["ok"], res["figure"]


def test_memory_and_fd_probes_see_a_leak(tmp_path):
    """The probes the load rows rely on can fail: 32 MB held, one file left open."""
    import mmap

    before, fds = rl.proc_status()["VmRSS"], rl.open_fds()
    held = mmap.mmap(-1, 32 << 20)  # fresh pages (a numpy array could reuse freed heap pages)
    view = np.frombuffer(held, dtype=np.uint8)
    view[::4096] = 1  # touch every page
    del view
    f = open(tmp_path / "x", "w")
    try:
        assert (rl.proc_status()["VmRSS"] - before) / 1024 > 30
        assert rl.open_fds() == fds + 1
    finally:
        f.close()
        held.close()
