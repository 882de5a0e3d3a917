"""Run outcomes (el_harness.status), their exit codes and events, and the law attributes that
replaced the runner's checks of a law's name."""

import dataclasses
import json
import types

import pytest

from el_harness import cli, controllers, signals
from el_harness.controllers import contract
from el_harness.errors import InvalidParameter
from el_harness.sim import runner, scenario
from el_harness.status import Status

LAWS = sorted(controllers.LAWS)


def test_values_are_the_strings_logs_and_tables_hold():
    """Logs and sweep tables written before the enum hold these strings; a renamed value would
    make them unreadable or their status unequal."""
    assert [s.value for s in Status] == ["completed", "diverged", "boundary", "interrupted", "error"]
    assert json.dumps({"status": Status.BOUNDARY}) == '{"status": "boundary"}'
    assert f"status {Status.DIVERGED}" == "status diverged"
    assert Status("completed") is Status.COMPLETED and "completed" == Status.COMPLETED


@pytest.mark.parametrize("status", list(Status), ids=str)
def test_every_status_has_an_exit_code(status):
    code = cli.exit_code(status)
    if status == Status.COMPLETED:
        assert code == 0
    elif status == Status.INTERRUPTED:
        assert code == signals.exit_code()
    else:
        assert code == 1


@pytest.mark.parametrize("status", [s for s in Status if s not in (Status.COMPLETED, Status.ERROR)], ids=str)
@pytest.mark.parametrize("name", LAWS)
def test_stop_events_keep_their_names(name, status):
    """The names logs written before the law attributes carry (NFCTSM's boundary is its band)."""
    law = controllers.get(name)
    want = {Status.DIVERGED: "divergence", Status.INTERRUPTED: "interrupted",
            Status.BOUNDARY: "constraint_boundary" if name == "nfctsm" else "funnel_boundary"}[status]
    assert runner.stop_event(law, status) == want


def test_a_law_names_its_own_boundary_event():
    law = types.SimpleNamespace(**{**vars(controllers.get("funnel-bir2021")), "BOUNDARY_EVENT": "my_boundary"})
    assert runner.stop_event(law, Status.BOUNDARY) == "my_boundary"
    assert contract.missing(law) == []
    for bad in ("", 3):
        law.BOUNDARY_EVENT = bad
        assert any(m.startswith("BOUNDARY_EVENT") for m in contract.missing(law))


def test_start_inside_band_must_be_a_bool():
    law = types.SimpleNamespace(**vars(controllers.get("nfctsm")))
    assert contract.missing(law) == []
    law.START_INSIDE_BAND = "yes"
    assert any(m.startswith("START_INSIDE_BAND") for m in contract.missing(law))


def test_a_law_that_starts_inside_its_band_refuses_a_start_outside_it():
    """|e(0)| >= rho(0): refused by the band check when the law declares START_INSIDE_BAND,
    otherwise only by its kernel's margin (negative control: the message tells them apart)."""
    start = ["logging.enabled=false", "initial.qpos=[0.3, -0.2]"]
    probe = scenario.load("arm-nfctsm", start, 0.01)
    nominal, _ = runner.plants(probe)
    e0 = max(abs(e) for e in runner.initial_error(probe, nominal))
    assert e0 > 0
    inside = scenario.load("arm-nfctsm", [*start, f"controller.rho0={2 * e0}", f"controller.rho_T={e0 / 4}"], 0.01)
    outside = scenario.load("arm-nfctsm", [*start, f"controller.rho0={e0 / 2}", f"controller.rho_T={e0 / 4}"], 0.01)
    runner.check_start(inside, nominal)
    with pytest.raises(InvalidParameter, match="must be below rho"):
        runner.check_start(outside, nominal)
    undeclared = types.SimpleNamespace(**{**vars(outside.law), "START_INSIDE_BAND": False})
    with pytest.raises(InvalidParameter, match="outside the law's funnel"):
        runner.check_start(dataclasses.replace(outside, law=undeclared), nominal)
