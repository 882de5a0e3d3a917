"""A law without a performance band: no band metrics (absent, not zero), no ρ in the log.

The example PD + gravity-compensation law (examples/pd_gravity.py) declares no ``band``
signal; a law that declares one anywhere but last is refused at registration.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from el_harness import plugins
from el_harness.controllers import contract
from el_harness.log import read_log
from el_harness.sim import runner, scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "pendulum-pd-gravity.toml"


@pytest.fixture(scope="module")
def runs():
    sc = scenario.load(str(EXAMPLE), ["logging.enabled=false"], duration=0.2)
    return sc, {b: runner.run(sc, backend=b) for b in ("engine", "analytic")}


def test_no_band_metrics(runs):
    sc, results = runs
    assert not sc.has_band and sc.rho_T == np.inf
    for backend, r in results.items():
        assert r.status == "completed", (backend, r.message)
        for name in runner.BAND_METRICS:
            assert name not in r.metrics, (backend, name)
        # The other metrics are there and are numbers.
        assert np.all(np.isfinite(r.metrics["max_abs_error"])) and r.metrics["peak_abs_u"] > 0
        cols = r.layout.columns()
        assert np.all(np.isnan(r.records[:, cols["rho"]])) and np.all(np.isnan(r.records[:, cols["margin"]]))
        assert not any(e["name"] == "constraint_violation" for e in r.events)


def test_a_band_law_still_reports_them():
    """The negative control: the same checks see the band metrics of a law with a band."""
    sc = scenario.load("arm-computed-torque", ["logging.enabled=false"], duration=0.02)
    r = runner.run(sc, backend="engine")
    assert sc.has_band and all(name in r.metrics for name in runner.BAND_METRICS)
    assert np.all(np.isfinite(r.records[:, r.layout.columns()["rho"]]))


def test_cli_and_log(tmp_path):
    """The CLI prints no band figures; the log has no ρ, replays, plots and re-verifies."""
    out = subprocess.run([sys.executable, "-m", "el_harness", "run", str(EXAMPLE), "--duration", "0.1",
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "band               none" in out.stdout and "band violations" not in out.stdout
    log = next(tmp_path.glob("*.mcap"))
    data = read_log(log)
    assert "rho" not in data.channels["/tracking"] and "margin" not in data.channels["/tracking"]
    assert "e" in data.channels["/tracking"]
    replay = subprocess.run([sys.executable, "-m", "el_harness", "replay", str(log), "--json", "--verify",
                             "--plot", str(tmp_path / "plots")], capture_output=True, text=True, timeout=600)
    assert replay.returncode == 0, replay.stderr
    assert json.loads(replay.stdout)["verify"]["passed"]
    assert (tmp_path / "plots" / "errors.png").is_file()


def test_a_band_not_last_is_a_contract_violation(monkeypatch):
    law = plugins.load(str(ROOT / "examples" / "pd_gravity.py"), "law")
    assert contract.missing(law) == []
    order = "signals: a 'band' signal must come last, of width 1"
    monkeypatch.setattr(law, "signals", lambda ny: {"band": 1, "tau": ny})
    assert contract.missing(law) == [order, NO_RHO_T]  # pd_gravity's Params has no ρ_T either
    monkeypatch.setattr(law, "signals", lambda ny: {"tau": ny, "band": 2})
    assert contract.missing(law) == [order, NO_RHO_T]


NO_RHO_T = ("Params.rho_T (a law with a 'band' signal states its final band ρ_T, which the settling and "
            "steady-state metrics are measured against)")


def test_a_band_without_rho_T_is_a_contract_violation(monkeypatch):
    """A law that reports a band must state its final band ρ_T (its Params' ``rho_T``): the band
    metrics are measured against it. Without, a one-line contract error, not a traceback at
    the scenario's load."""
    import dataclasses

    law = plugins.load(str(ROOT / "examples" / "pd_gravity.py"), "law")
    monkeypatch.setattr(law, "signals", lambda ny: {"tau": ny, "band": 1})
    assert contract.missing(law) == [NO_RHO_T]

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class WithBand:
        rho_T: float = 0.01

    monkeypatch.setattr(law, "Params", WithBand)
    assert contract.missing(law) == []
