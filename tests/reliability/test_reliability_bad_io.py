"""Reliability, inputs and outputs that once gave tracebacks (CI sample of rows_bad_io.py)."""

import rows_bad_io as R


def test_bad_files_sample(tmp_path):
    res = R.row_bad_files(tmp_path, n=40, seed=1)
    assert res["ok"], res["failures"][:3]


def test_bad_outputs_sample(tmp_path):
    res = R.row_bad_outputs(tmp_path, n=20, seed=1)  # every command x every kind once
    assert res["ok"], res["failures"][:3]


def test_bad_metadata_sample(tmp_path):
    res = R.row_bad_metadata(tmp_path, n=10, seed=1)
    assert res["ok"], res["failures"][:3]
