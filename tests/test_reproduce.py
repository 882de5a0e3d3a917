"""``harness reproduce --quick``: every figure, the report with its claims table, an MCAP per run."""

import json
from pathlib import Path

import pytest

from conftest import run_cli
from test_report import html_problems
from el_harness.reproduce import claims, plan as reproduce
from el_harness.log import read_summary


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    proc = run_cli("reproduce", "--quick", "--out", str(out), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out, json.loads((out / "report.json").read_text())


def test_plan_covers_every_part_on_every_backend():
    specs = reproduce.plan(quick=True)
    keys = {(s.key, s.case, s.backend) for s in specs}
    for key in ("p1-tf0.5", "p1-tf1", "p2-blr2018", "p2-bir2021", "p3-nfctsm", "p3-blr2018", "dev-as_printed"):
        for case in ("nominal", "disturbed"):
            for backend in ("analytic", "engine-ode", "engine"):
                assert (key, case, backend) in keys
    assert len(reproduce.plan(quick=False)) > len(specs)


def test_every_run_made_and_logged(quick):
    out, data = quick
    assert len(data["runs"]) == len(reproduce.plan(quick=True))
    for r in data["runs"]:
        assert r["status"] != "error", r["message"]
        s = read_summary(r["log"])
        assert s["metadata"]["run"]["status"] == r["status"]
        assert Path(r["log"]).parent == out / "logs"


def test_every_figure_and_the_report(quick):
    out, data = quick
    names = {f["file"] for f in data["figures"]}
    for fig in ("fig02", "fig03", "fig04", "fig05", "fig06", "fig07", "fig08", "fig09", "fig10", "fig11",
                "fig13", "fig14", "fig15"):
        match = [n for n in names if n.startswith(fig)]
        assert match and (out / match[0]).stat().st_size > 5000
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    for section in ("## Claims", "## Parameters", "## Runs", "## Largest stable control period",
                    "## Engine accuracy", "## Analytic against engine", "## Deviations"):
        assert section in md
    assert "<table>" in html
    assert html.count("<img") == len(data["figures"]) + len(data["map_figures"])
    problems = html_problems(html, out)
    assert not problems, problems


def test_claims_table_is_filled_from_measurements(quick):
    out, data = quick
    ids = [v["id"] for v in data["verdicts"]]
    assert ids == [c.id for c in claims.CLAIMS]
    md = (out / "report.md").read_text()
    for v in data["verdicts"]:
        assert v["verdict"] in ("held", "did not hold", "held only under a stated condition")
        assert all(o["holds"] is not None for o in v["outcomes"].values())
        # its deciding quantity, in every condition, beside the verdict and in the why section
        assert set(v["deciding"]["values"]) == set(v["outcomes"])
        row = next(line for line in md.splitlines() if line.startswith(f"| {v['id']} |"))
        assert row.count("<details><summary>") == 5  # four conditions and the deciding quantity
        assert f"### {v['id']}: {v['verdict']}" in md


def test_every_claim_not_held_has_its_maps_and_sentences(quick):
    out, data = quick
    maps_by = {m["claim"]: m for m in data["maps"]}
    md = (out / "report.md").read_text()
    not_held = [v["id"] for v in data["verdicts"] if v["verdict"] != "held"]
    assert set(maps_by) == set(not_held)
    for cid in not_held:
        m = maps_by[cid]
        assert len(m["x"]["values"]) >= 3 and len(m["y"]["values"]) >= 3  # --quick: at least 3 x 3
        assert {"engine", "analytic"} == set(m["grids"])
        engine = [c for row in m["grids"]["engine"] for c in row]
        assert all(c["state"] is not None for c in engine)  # the engine runs every cell
        ref = m["grids"]["analytic"]
        for ix, iy in [(0, 0), (-1, 0), (0, -1), (-1, -1)] + [tuple(p) for p in m["paper_cells"]]:
            assert ref[iy][ix]["state"] is not None, (cid, ix, iy)  # corners and the paper's point
        for sentence in m["sentences"].values():
            assert f"the claim {sentence}" in md
        assert (out / f"map_{cid}.png").stat().st_size > 5000
    assert data["map_runs"]["failed"] == []


def test_periods_and_agreement(quick):
    _, data = quick
    assert {p["scenario"] for p in data["periods"]} == set(reproduce.PERIOD_SCENARIOS)
    for p in data["periods"]:
        assert p["error"] is None
        if p["min_unstable_period"] is not None:
            assert p["max_stable_period"] < p["min_unstable_period"] <= 1.1 * p["max_stable_period"] * 1.0001
    rows = {(a["key"], a["case"]): a for a in data["agreement"]}
    # engine-ode and analytic differ only by the plant's dynamics (agree to rounding) and the
    # solver's step choices: far below the tracking errors the claims compare.
    assert rows[("p2-blr2018", "nominal")]["engine-ode"]["max_abs_e_diff"] < 1e-4


def test_sigterm_stops_the_workers_finishes_the_logs_and_exits_143(tmp_path):
    """What timeout and batch schedulers send: before, the workers ran on (a forked pool waits
    for every queued run), and the parent died without a word."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from conftest import ROOT
    from el_harness.log import read_log

    out = tmp_path / "rq"
    proc = subprocess.Popen([sys.executable, "-m", "el_harness", "reproduce", "--quick", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and len(list(out.glob("logs/*.mcap"))) < 1:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and err.strip().splitlines() == ["harness: interrupted (SIGTERM)"], err
    time.sleep(0.5)
    with pytest.raises(ProcessLookupError):  # nothing of the command's process group is left
        os.killpg(proc.pid, 0)
    assert not list(out.glob("logs/*.partial"))
    statuses = {read_log(p).metadata["run"]["status"] for p in out.glob("logs/*.mcap")}
    assert statuses <= {"completed", "diverged", "boundary", "interrupted"}
