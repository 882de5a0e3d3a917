"""The reproduction's paper figures draw what the log holds between its rows: the NFCTSM input's
start spike, shorter than a log period, shows in the figure (log format 3's extremes)."""

import dataclasses

import numpy as np
import pytest

from el_harness.reproduce import report
from el_harness.sim import runner, scenario


@pytest.fixture(scope="module")
def spike_log(tmp_path_factory):
    sc = dataclasses.replace(scenario.load("arm-nfctsm", []), duration=0.05)
    res = runner.run(sc, "engine", out_dir=tmp_path_factory.mktemp("logs"))
    return res


def _drawn(monkeypatch, tmp_path, res, figure_file):
    """The matplotlib figure ``draw_figure`` makes for a one-run ``data`` (before it is closed)."""
    data = {"config": {"tf": [1.0]},
            "runs": [{"spec": {"key": "p1-tf1", "case": "nominal", "backend": "engine"}, "log": res.log}]}
    kept = []
    monkeypatch.setattr(report._pyplot(), "close", kept.append)
    index = [f[0] for f in report.FIGURES].index(figure_file)
    report.draw_figure(data, tmp_path, index)
    return kept[0]


def test_the_input_figure_shows_the_start_spike(spike_log, monkeypatch, tmp_path):
    peak = spike_log.metrics["peak_abs_u"]
    u = spike_log.column("u")
    assert np.abs(u).max() < 1e-3 * peak  # the 1 kHz rows miss it: a figure of rows alone would too
    fig = _drawn(monkeypatch, tmp_path, spike_log, "fig04_part1_u1.png")
    ax = fig.axes[0]
    assert ax.collections, "no envelope drawn"
    top = max(np.nanmax(np.abs(c.get_paths()[0].vertices[:, 1])) for c in ax.collections)
    assert top == pytest.approx(peak, rel=1e-12)  # every control tick is in some row's window
    curves = [line for line in ax.lines if line.get_linestyle() != "None"]
    assert max(np.nanmax(np.abs(line.get_ydata())) for line in curves) < 1e-3 * peak
    # a spike's window is a sliver of the axis: a marker shows where it is
    markers = [line for line in ax.lines if line.get_linestyle() == "None"]
    assert len(markers) == 1 and abs(markers[0].get_ydata()[0]) == pytest.approx(peak, rel=1e-12)


def test_the_error_figure_shades_the_peak_error_between_rows(spike_log, monkeypatch, tmp_path):
    fig = _drawn(monkeypatch, tmp_path, spike_log, "fig02_part1_e1.png")
    ax = fig.axes[0]
    assert ax.collections
    e_peak = np.abs(np.concatenate([spike_log.column("min_e")[:, 0], spike_log.column("max_e")[:, 0]])).max()
    top = max(np.nanmax(c.get_paths()[0].vertices[:, 1]) for c in ax.collections)
    assert top == pytest.approx(max(e_peak, report.E_FLOOR), rel=1e-12)


def test_a_log_without_extremes_draws_no_envelope(spike_log, monkeypatch, tmp_path):
    """Logs of format 2 have no min_/max_ fields: the rows only, as before (negative control)."""
    read = report.read_log

    def without_extremes(path, **kw):
        log = read(path, **kw)
        for ch in log.channels.values():
            for k in [k for k in ch if k.startswith(("min_", "max_"))]:
                del ch[k]
        return log

    monkeypatch.setattr(report, "read_log", without_extremes)
    copy = tmp_path / "copy.mcap"  # a path the figures' log cache has not read
    copy.write_bytes(open(spike_log.log, "rb").read())
    fig = _drawn(monkeypatch, tmp_path, dataclasses.replace(spike_log, log=str(copy)), "fig04_part1_u1.png")
    assert not fig.axes[0].collections and all(line.get_linestyle() != "None" for line in fig.axes[0].lines)


@pytest.mark.parametrize("backend", report.FIGURE_BACKENDS)
def test_the_channels_a_run_passes_to_the_figures_are_its_log_bit_for_bit(backend, tmp_path):
    """The figure jobs draw from the channels a run returns instead of decoding its log: they
    must be the log's values exactly (a figure stays traceable to its log), and every field the
    figures draw must be there."""
    from el_harness.log import read_log, runlog

    sc = dataclasses.replace(scenario.load("arm-nfctsm", ["simulation.rtol=1e-5", "simulation.atol=1e-7"]),
                             duration=0.05)
    res = runner.run(sc, backend, out_dir=tmp_path)
    passed = report.figure_channels(runlog.channel_arrays(res.layout, res.records, backend))
    logged = read_log(res.log, channels=list(report.FIGURE_FIELDS)).channels
    assert passed.keys() == logged.keys()
    for topic, fields in passed.items():
        want = {k for k in logged[topic] if k == "t" or k.removeprefix("min_").removeprefix("max_")
                in report.FIGURE_FIELDS[topic]}
        assert fields.keys() == want, topic
        for k, v in fields.items():
            assert v.shape == logged[topic][k].shape and np.array_equal(v, logged[topic][k], equal_nan=True), (topic, k)
            assert np.asarray(v).tobytes() == np.ascontiguousarray(logged[topic][k]).tobytes(), (topic, k)


def test_a_figure_from_passed_channels_is_the_figure_from_the_log(spike_log, monkeypatch, tmp_path):
    from el_harness.log import runlog

    def ydata(fig):
        return [np.asarray(line.get_ydata()) for line in fig.axes[0].lines] + \
               [c.get_paths()[0].vertices for c in fig.axes[0].collections]

    from_log = ydata(_drawn(monkeypatch, tmp_path, spike_log, "fig04_part1_u1.png"))
    channels = report.figure_channels(runlog.channel_arrays(spike_log.layout, spike_log.records, "engine"))
    data = {"config": {"tf": [1.0]},
            "runs": [{"spec": {"key": "p1-tf1", "case": "nominal", "backend": "engine"}, "log": "/nonexistent.mcap",
                      "channels": channels}]}
    kept = []
    monkeypatch.setattr(report._pyplot(), "close", kept.append)
    report.draw_figure(data, tmp_path, [f[0] for f in report.FIGURES].index("fig04_part1_u1.png"))
    passed = ydata(kept[0])
    assert len(passed) == len(from_log) > 0
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(passed, from_log))


PARENT = """
import sys
from el_harness.reproduce import plan, report
plan.prepare_parent(plan.plan(True), plan.QUICK)
print("matplotlib" in sys.modules)
report._pyplot()
print("matplotlib.pyplot" in sys.modules)
"""


def test_the_reproductions_parent_does_not_import_matplotlib():
    """The parent of ``harness reproduce`` plans, tabulates and writes the report; its workers
    draw. It used to import matplotlib with the report's module and carry it through its start
    and its exit; now pyplot comes with the first figure (``report._pyplot``)."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", PARENT], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["False", "True"]
