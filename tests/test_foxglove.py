"""Foxglove layouts made for a log (``el_harness.foxglove``, ``harness replay --foxglove-layout``):
every message path they draw exists in the log they are for.

The layout is built from the log's summary (field widths); the check reads the log's channels
back with ``read_log``, the reader every other consumer uses.
"""

import json

import pytest

from conftest import ROOT, run_cli
from el_harness import foxglove
from el_harness.log import read_log, read_summary

DOCS_LAYOUT = ROOT / "docs" / "foxglove_layout.json"
REGENERATE = ("rm -rf /tmp/fg && harness run arm-nfctsm --duration 0.05 --out /tmp/fg && "
              "harness replay /tmp/fg/*.mcap --foxglove-layout docs/foxglove_layout.json --force")


def fields_of(log) -> dict:
    return {topic: ch["fields"] for topic, ch in read_summary(log)["channels"].items() if ch["fields"]}


def missing_paths(layout: dict, log) -> list[str]:
    """The layout's message paths (and its Log panel's topic) that ``log`` does not have."""
    data = read_log(log)
    missing = []
    for path in foxglove.layout_paths(layout):
        m = foxglove.PATH.fullmatch(path)
        if m is None or m["modifier"] not in (None, ".@negative"):
            missing.append(f"{path} (not a path this check understands)")
            continue
        arr = data.channels.get(m["topic"], {}).get(m["field"])
        if arr is None or arr.ndim != 2 or int(m["index"]) >= arr.shape[1]:
            missing.append(path)
    for pid, cfg in layout["configById"].items():
        if pid.startswith("RosOut!") and cfg["topicToRender"] not in data.message_counts:
            missing.append(cfg["topicToRender"])
    return missing


def leaves(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return leaves(node["first"]) + leaves(node["second"])


@pytest.mark.parametrize("name", ["arm-nfctsm", "car-funnel-blr2018", "pendulum-pd-gravity"])
def test_every_path_of_a_logs_layout_exists_in_the_log(sample_logs, name):
    log = sample_logs[name]
    layout = foxglove.layout(fields_of(log))
    assert missing_paths(layout, log) == []
    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])  # every panel placed once
    assert set(layout) == {"configById", "globalVariables", "userNodes", "linkedGlobalVariables", "playbackConfig",
                           "layout"}  # the keys of Foxglove's layout file (and of the hand-written one it replaced)


@pytest.mark.parametrize("name,band,funnel", [("arm-nfctsm", True, False), ("car-funnel-blr2018", True, True),
                                              ("pendulum-pd-gravity", False, False)])
def test_the_error_plot_has_every_output_and_both_sides_of_band_and_funnel(sample_logs, name, band, funnel):
    data = read_log(sample_logs[name])
    paths = set(foxglove.layout_paths(foxglove.layout(fields_of(sample_logs[name]))))
    ny, nu = data.channels["/tracking"]["e"].shape[1], data.channels["/control"]["u"].shape[1]
    assert {f"/tracking.e[{i}]" for i in range(ny)} | {f"/control.u[{i}]" for i in range(nu)} <= paths
    assert ({"/tracking.rho[0]", "/tracking.rho[0].@negative"} <= paths) == band
    assert ({"/internals.psi[0]", "/internals.psi[0].@negative"} <= paths) == funnel
    if not band:
        assert not any(p.startswith("/tracking.rho") for p in paths)  # a bandless log has no ρ to draw
    for field, arr in data.channels["/internals"].items():  # every internal signal has its plot
        if field != "t":
            assert {f"/internals.{field}[{i}]" for i in range(arr.shape[1])} <= paths, field


def test_a_layout_for_another_log_fails_the_check(sample_logs):
    """Negative control: the two-output band law's layout does not fit the one-output bandless log."""
    layout = foxglove.layout(fields_of(sample_logs["arm-nfctsm"]))
    missing = missing_paths(layout, sample_logs["pendulum-pd-gravity"])
    assert "/tracking.e[1]" in missing and "/tracking.rho[0].@negative" in missing


def test_the_documented_layout_is_the_generated_one(sample_logs):
    want = foxglove.text(foxglove.layout(fields_of(sample_logs["arm-nfctsm"])))
    assert DOCS_LAYOUT.read_text() == want, f"regenerate docs/foxglove_layout.json: {REGENERATE}"


def test_replay_writes_the_layout_as_a_new_file(sample_logs, tmp_path):
    log = sample_logs["car-funnel-blr2018"]
    target = tmp_path / "car.json"
    proc = run_cli("replay", log, "--foxglove-layout", str(target), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["foxglove_layout"] == str(target)
    assert json.loads(target.read_text()) == foxglove.layout(fields_of(log))
    for args in (["--foxglove-layout", str(target)], ["--force"]):
        proc = run_cli("replay", log, *args)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert run_cli("replay", log, "--foxglove-layout", str(target), "--force").returncode == 0
