"""Reliability, sweeps (CI sample of rows_sweep.py's campaigns).

A damaged OUT is refused in one line and left as it is, or resumed correctly; an edit between
two invocations reruns exactly the changed runs and loses no row; SIGINT and SIGTERM keep every
finished row, exit 130/143 and leave no process behind.
"""

import rows_sweep as R


def test_sweep_tables_sample(tmp_path):
    res = R.row_sweep_tables(tmp_path, n=40, seed=1)
    assert res["ok"], res["failures"][:3]
    assert res["counts"]["refused"] and res["counts"]["resumed"]  # both outcomes were drawn


def test_sweep_resume_sample(tmp_path):
    res = R.row_sweep_resume(tmp_path, n=4, seed=1)
    assert res["ok"], res["failures"][:3]


def test_sweep_signals_sample(tmp_path):
    res = R.row_sweep_signals(tmp_path, n=3, seed=1)
    assert res["ok"], res["failures"][:3]
