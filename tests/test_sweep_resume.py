"""Sweep resume (issue #14): a row is reused only for the run it is the result of, and nothing is lost.

A run's key covers its resolved scenario, backend and the harness's sources; a table with
other columns is refused in one line; rows of a superseded configuration are moved to
``superseded.jsonl``; a reused row takes the run's current index; a run whose log is gone
runs again.
"""

import json
from pathlib import Path

import pytest

from conftest import run_cli
from el_harness import _numba_cache
from el_harness.sim import scenario
from el_harness.sweep import execute as sweep, spec as sweepspec, table as sweeptable
from el_harness.errors import InputError

# Two runs of 5 ms (1000 steps at the scenario's 5 µs) on a copy of a registered scenario.
SPEC = """
base = "base.toml"
duration = 0.005
log_rate_hz = 1000.0
collect = ["max_abs_error", "peak_abs_u"]
plots = false
[params]
"controller.epsilon" = [0.002, 0.05]
"""


def write(folder: Path, spec_text: str = SPEC, base_text: str | None = None, name: str = "s.toml"):
    """A sweep file in ``folder`` (and its base scenario, unless there already); returns the parsed spec."""
    base = folder / "base.toml"
    if base_text is not None or not base.exists():
        base.write_text(base_text or scenario.registered()["arm-nfctsm"].read_text())
    (folder / name).write_text(spec_text)
    return sweepspec.load(folder / name)


def rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in open(out / "results.jsonl")]


@pytest.fixture
def out(tmp_path):
    """A finished sweep; each test changes something and runs it again (same paths: only what
    the test changes differs)."""
    summary = sweep.run_sweep(write(tmp_path), tmp_path / "out", workers=1)
    assert summary["executed"] == 2 and summary["missing"] == 0
    return tmp_path / "out"


def test_nothing_changed_reuses_every_row_without_starting_workers(out):
    before = {r["key"]: r for r in rows(out)}
    summary = sweep.run_sweep(write(out.parent), out, workers=1)
    assert (summary["skipped"], summary["executed"], summary["superseded"]) == (2, 0, 0)
    assert summary["workers"] is None  # nothing to run
    after = rows(out)
    assert [r["index"] for r in after] == [0, 1]
    for r in after:  # the rows as they were
        assert r == before[r["key"]] and Path(r["log"]).is_file()


def test_an_edited_base_scenario_reruns_every_row_and_keeps_the_old_ones(out):
    old = rows(out)
    base = (out.parent / "base.toml").read_text()
    assert "k1 = 2.0" in base
    spec = write(out.parent, base_text=base.replace("k1 = 2.0", "k1 = 4.0"))  # the sweep file is unchanged
    summary = sweep.run_sweep(spec, out, workers=1)
    new = rows(out)
    assert all(n["peak_abs_u"] != o["peak_abs_u"] for n, o in zip(new, old))  # the new gains' results
    assert (summary["skipped"], summary["executed"], summary["superseded"]) == (0, 2, 2)
    assert [r["index"] for r in new] == [0, 1] and not {r["key"] for r in new} & {r["key"] for r in old}
    moved = [json.loads(line) for line in open(out / "superseded.jsonl")]
    assert summary["superseded_jsonl"] == str(out / "superseded.jsonl")
    assert [{k: v for k, v in r.items() if k not in ("superseded_at", "log")} for r in moved] == \
        [{k: v for k, v in r.items() if k != "log"} for r in old]
    assert all(Path(r["log"]).is_file() for r in new + moved)


def test_a_changed_sources_hash_reruns_every_row(out, monkeypatch):
    monkeypatch.setattr(_numba_cache, "sources_sha256", lambda: "f" * 64)
    summary = sweep.run_sweep(write(out.parent), out, workers=1)
    assert (summary["skipped"], summary["executed"], summary["superseded"]) == (0, 2, 2)
    assert [r["index"] for r in rows(out)] == [0, 1]


def test_a_prepended_grid_value_moves_the_indexes_and_loses_no_row(out):
    old = {r["controller.epsilon"]: r for r in rows(out)}
    spec = write(out.parent, SPEC.replace("[0.002, 0.05]", "[0.01, 0.002, 0.05]"))
    summary = sweep.run_sweep(spec, out, workers=1)
    new = rows(out)
    assert [r["index"] for r in new] == [0, 1, 2]
    assert (summary["skipped"], summary["executed"], summary["superseded"]) == (2, 1, 0)
    assert [r["controller.epsilon"] for r in new] == [0.01, 0.002, 0.05]
    for r in new:
        assert Path(r["log"]).is_file() and Path(r["log"]).name == f"{r['index']:05d}-{r['key']}.mcap"
    for r in new[1:]:  # reused, not rerun
        assert r["wall_time_share"] == old[r["controller.epsilon"]]["wall_time_share"]
    csv_rows = sweeptable.read_csv(out / "results.csv")
    assert [int(r["index"]) for r in csv_rows] == [0, 1, 2]


def test_replaced_grid_values_move_the_old_rows_to_superseded(out):
    old = rows(out)
    summary = sweep.run_sweep(write(out.parent, SPEC.replace("[0.002, 0.05]", "[0.01]")), out, workers=1)
    assert [r["controller.epsilon"] for r in rows(out)] == [0.01]
    moved = [json.loads(line) for line in open(out / "superseded.jsonl")]
    assert [r["key"] for r in moved] == [r["key"] for r in old]
    assert (summary["skipped"], summary["executed"], summary["superseded"]) == (0, 1, 2)


def test_a_run_whose_log_was_deleted_runs_again(out):
    old = rows(out)
    Path(old[1]["log"]).unlink()
    summary = sweep.run_sweep(write(out.parent), out, workers=1)
    new = rows(out)
    assert all(Path(r["log"]).is_file() for r in new)
    assert (summary["skipped"], summary["executed"], summary["log_missing"]) == (1, 1, 1)
    assert [r["key"] for r in new] == [r["key"] for r in old]
    assert new[0]["wall_time_share"] == old[0]["wall_time_share"]


def test_a_changed_collect_list_is_refused_and_out_is_untouched(out):
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    spec = write(out.parent, SPEC.replace('"peak_abs_u"]', '"peak_abs_u", "control_energy"]'))
    with pytest.raises(InputError, match=r"collecting \[max_abs_error, peak_abs_u\]; this sweep collects "
                                         r"\[control_energy, max_abs_error, peak_abs_u\]: use another --out"):
        sweep.run_sweep(spec, out, workers=1)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_a_different_table_into_the_same_out_is_one_line_and_exit_2(out):
    before = (out / "results.jsonl").read_bytes()
    other = out.parent / "other.toml"
    other.write_text(SPEC.replace('"controller.epsilon" = [0.002, 0.05]', '"controller.kappa" = [0.4, 0.5, 0.6, 0.7]'))
    p = run_cli("sweep", str(other), "--out", str(out), "--workers", "1")
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "varies [controller.kappa]" in p.stderr and "another --out" in p.stderr
    assert "[controller.epsilon]" in p.stderr
    assert (out / "results.jsonl").read_bytes() == before


def test_a_table_without_a_manifest_is_refused(out):
    (out / sweeptable.MANIFEST).unlink()  # as an older harness left it: rows keyed on the spec alone
    before = (out / "results.jsonl").read_bytes()
    with pytest.raises(InputError, match=r"holds sweep rows but no sweep\.json beside them .* use another --out"):
        sweep.run_sweep(write(out.parent), out, workers=1)
    assert (out / "results.jsonl").read_bytes() == before


def test_a_manifest_without_rows_does_not_refuse_another_table(tmp_path):
    """A sweep stopped before its first row leaves nothing another table could be mixed with."""
    sweeptable.write_manifest(tmp_path, ["controller.kappa"], ["peak_abs_u"])
    (tmp_path / "results.jsonl").write_text('{"index": 0, "ke')  # a torn first line: no row
    assert sweeptable.check_identity(tmp_path, ["controller.epsilon"], ["max_abs_error"]) is None
    (tmp_path / sweeptable.SUPERSEDED).write_text('{"index": 0, "key": "k"}\n')
    with pytest.raises(InputError, match=r"varying \[controller.kappa\]; this sweep varies \[controller.epsilon\]"):
        sweeptable.check_identity(tmp_path, ["controller.epsilon"], ["max_abs_error"])
