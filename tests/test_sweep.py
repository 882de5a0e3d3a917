"""``harness sweep``: local pool and Dask give one table; rows are never lost; resume skips finished runs."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, run_cli
from el_harness.sweep import execute as sweep, spec as sweepspec, table as sweeptable
from el_harness.errors import InputError

# 8 runs of 50 ms: a diverging timestep (1e-2 s: the paper law diverges or reaches its
# boundary within 5 steps) beside a stable one, two smoothing constants, two mass mismatches.
SMALL = """
base = "arm-nfctsm"
duration = 0.05
log_rate_hz = 100.0
collect = ["max_abs_error", "peak_abs_u", "constraint.min_margin"]
plots = false
[params]
"simulation.timestep" = [5e-6, 1e-2]
"controller.epsilon" = [0.002, 0.05]
"disturbance.mismatch.mass_scale" = [1.0, 1.2]
"""
MEASURED = ("wall_time_share", "log")  # differ between two executions of the same run
HOW = ("batch_size",)  # how a run was executed, not what it gave


def write_spec(tmp_path, text=SMALL, name="small.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def table(out):
    return [{k: v for k, v in row.items() if k not in MEASURED + HOW} for row in map(json.loads, open(out / "results.jsonl"))]


def rows(out):
    return [json.loads(line) for line in open(out / "results.jsonl")]


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    s = sweepspec.load(write_spec(tmp))
    summary = sweep.run_sweep(s, tmp / "out", workers=2)
    return s, tmp / "out", summary


def test_every_run_is_a_row_with_its_status_and_log(local_run):
    s, out, summary = local_run
    assert summary["runs"] == summary["executed"] == 8 and summary["missing"] == 0
    rows = sweeptable.read_csv(out / "results.csv")
    assert [int(r["index"]) for r in rows] == list(range(8))
    by_h = {h: {r["status"] for r in rows if float(r["simulation.timestep"]) == h} for h in (5e-6, 1e-2)}
    assert by_h[5e-6] == {"completed"}
    assert by_h[1e-2] <= {"diverged", "boundary"} and by_h[1e-2]  # reported, not fatal
    for r in rows:
        assert os.path.isfile(r["log"]), r
        assert r["max_abs_error[0]"] != "" and r["peak_abs_u"] != ""
    assert set(rows[0]) >= {"simulation.timestep", "controller.epsilon", "disturbance.mismatch.mass_scale",
                            "status", "message", "t_end", "log", "max_abs_error[1]", "constraint.min_margin[0]"}


def test_a_dask_cluster_gives_the_same_table(local_run, tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason='dask is not installed (pip install ".[cluster]")')
    s, out, _ = local_run
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        summary = sweep.run_sweep(s, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert summary["executed"] == 8 and summary["scheduler"] == cluster.scheduler_address
    assert table(tmp_path / "dask") == table(out)


def test_engine_runs_sharing_a_model_are_planned_as_batches(local_run, tmp_path):
    s, _, _ = local_run
    runs = s.runs()
    tasks = sweep.plan(s, list(zip(runs, sweepspec.validate(s, runs))), 2, tmp_path)
    # one batch per timestep: gains and mass mismatch are per simulation
    assert sorted(len(t.runs) for t in tasks) == [4, 4] and all(t.batched for t in tasks)
    assert tasks[0].cost >= tasks[1].cost  # largest first


def test_batched_and_one_by_one_sweeps_give_the_same_table(local_run, tmp_path):
    s, out, _ = local_run
    text = SMALL + "\n"
    one = sweepspec.load(write_spec(tmp_path, text.replace("plots = false", "plots = false\nbatch_size = 1")))
    assert one.batch_size == 1
    sweep.run_sweep(one, tmp_path / "one", workers=2)
    assert table(tmp_path / "one") == table(out)
    assert {r["batch_size"] for r in rows(tmp_path / "one")} == {1} and {r["batch_size"] for r in rows(out)} == {4}


def test_a_batched_runs_wall_time_is_named_its_share_of_its_batch(local_run):
    """Issue #17: a batched row's time is its batch's divided among the batch (runs stepped together
    have no time of their own): equal within a batch, with the batch's size beside it."""
    _, out, _ = local_run
    table_rows = rows(out)
    assert all("wall_time" not in r for r in table_rows)
    for h in (5e-6, 1e-2):  # one batch per timestep (test_engine_runs_sharing_a_model_are_planned_as_batches)
        batch = [r for r in table_rows if r["simulation.timestep"] == h]
        assert {r["batch_size"] for r in batch} == {len(batch)} == {4}
        assert len({r["wall_time_share"] for r in batch}) == 1 and batch[0]["wall_time_share"] > 0
    csv_header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert "wall_time_share" in csv_header and "batch_size" in csv_header


def test_resume_runs_only_what_is_missing(local_run, tmp_path):
    s, out, _ = local_run
    res = tmp_path / "resume"
    res.mkdir()
    (res / sweeptable.MANIFEST).write_bytes((out / sweeptable.MANIFEST).read_bytes())  # the same table
    lines = open(out / "results.jsonl").read().splitlines()
    interrupted = dict(json.loads(lines[3]), status="interrupted", final=False)
    # three finished rows, one interrupted (run again), and a line torn by a kill
    (res / "results.jsonl").write_text("\n".join(lines[:3] + [json.dumps(interrupted)]) + '\n{"index": 5, "ke')
    summary = sweep.run_sweep(s, res, workers=2)
    assert (summary["skipped"], summary["executed"]) == (3, 5)
    assert table(res) == table(out)
    again = sweep.run_sweep(s, res, workers=2)
    assert (again["skipped"], again["executed"]) == (8, 0)


def test_a_scheduler_without_dask_is_a_one_line_error(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if not installed
    s = sweepspec.load(write_spec(tmp_path))
    with pytest.raises(InputError, match=r'pip install "\.\[cluster\]"'):
        sweep.run_sweep(s, tmp_path / "out", scheduler="tcp://127.0.0.1:8786")


def test_a_worker_exception_becomes_an_error_row(tmp_path):
    item = sweep.RunItem(0, "k0", {"controller.epsilon": 0.01}, ("controller.epsilon=0.01",))
    task = sweep.Task(base="no-such-scenario", backend="engine", duration=0.01, runs=(item,), batched=True,
                      threads=1, log_dir=str(tmp_path), collect=("peak_abs_u",), cost=1.0)
    [row] = sweep.execute(task)
    assert row["status"] == "error" and "unknown scenario" in row["message"] and row["final"]


def test_summary_figures(tmp_path):
    text = SMALL.replace("plots = false", "plots = true").replace(
        '"disturbance.mismatch.mass_scale" = [1.0, 1.2]', "")
    s = sweepspec.load(write_spec(tmp_path, text))
    summary = sweep.run_sweep(s, tmp_path / "out", workers=1)
    names = {os.path.basename(f) for f in summary["figures"]}
    assert names == {"max_abs_error.png", "peak_abs_u.png", "constraint.min_margin.png",
                     "stability_controller.epsilon_vs_simulation.timestep.png"}
    assert all(os.path.getsize(f) > 1000 for f in summary["figures"])


def test_cli_reports_bad_input_in_one_line(tmp_path):
    bad = write_spec(tmp_path, SMALL.replace('"controller.epsilon"', '"controller.epsilno"'), "bad.toml")
    p = run_cli("sweep", str(bad), "--out", str(tmp_path / "o"))
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "controller.epsilno" in p.stderr and "epsilon" in p.stderr
    assert not (tmp_path / "o").exists()  # nothing ran


def test_sigint_stops_the_sweep_and_a_rerun_finishes_it(tmp_path):
    """SIGINT: rows of finished runs stay, exit 130; the same command again runs only the rest."""
    spec_path = write_spec(tmp_path, SMALL.replace('[5e-6, 1e-2]', '[5e-6]').replace(
        "duration = 0.05", "duration = 0.3\nbatch_size = 1"), "long.toml")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "el_harness", "sweep", str(spec_path), "--out", str(out), "--workers", "1", "--json"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if (out / "results.jsonl").is_file() and (out / "results.jsonl").read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, stderr
    first = json.loads(stdout)
    assert first["interrupted"] and 1 <= first["status"]["completed"] < 4
    again = json.loads(run_cli("sweep", str(spec_path), "--out", str(out), "--workers", "1", "--json").stdout)
    assert again["skipped"] == first["status"]["completed"]
    assert again["status"]["completed"] == 4 and not again["interrupted"]
