"""Reliability, data loss and verification (CI sample of rows_data_loss.py's campaigns).

recover never replaces or deletes what it did not write; a salvage reports every hole it
leaves; a tampered log never verifies and an untouched copy does.
"""

import rows_data_loss as R


def test_recover_outputs_sample(tmp_path):
    res = R.row_recover_outputs(tmp_path, n=60, seed=1)
    assert res["ok"], res["failures"][:3]
    assert res["counts"]["allowed"] and res["counts"]["refused"]  # both sides of the rule were drawn


def test_salvage_holes_sample(tmp_path):
    res = R.row_salvage_holes(tmp_path, n=15, seed=1)
    assert res["ok"], res["failures"][:3]


def test_verify_tamper_sample(tmp_path):
    res = R.row_verify_tamper(tmp_path, per_kind=2, seed=1)  # 2: one of each with other versions
    assert res["ok"], (res["failures"][:3], res["controls"])


def test_horizons_sample(tmp_path):
    res = R.row_horizons(tmp_path, n=40, seed=1)
    assert res["ok"], res["failures"][:3]


def test_max_period_horizon_sample(tmp_path):
    res = R.row_max_period_horizon(tmp_path, n=8, seed=1)
    assert res["ok"], res["failures"][:3]
