"""``harness replay --plot``'s figures (``el_harness.plots``): |e| on a log axis with the band and
funnel the log has, in the plant's units read from the log's MJCF."""

import mujoco
import pytest

from conftest import ROOT, run_cli
from el_harness import models, plots, plugins
from el_harness.log import read_log
from el_harness.sim.plant import load_plant

UNIT_OF = {mujoco.mjtJoint.mjJNT_HINGE: "rad", mujoco.mjtJoint.mjJNT_SLIDE: "m"}


def declared_units(module) -> list:
    """The actuated joints' units as the plant's module declares its joints (JOINTS, ACTUATED):
    a source independent of the compiled MJCF that ``plots.units`` reads."""
    kinds = dict(module.JOINTS)
    return [UNIT_OF[kinds[j]] for j in module.ACTUATED]


@pytest.mark.parametrize("name", ["two_link_arm", "mass_on_car", "examples/pendulum/pendulum.py"])
def test_units_come_from_the_plants_joints(name):
    module = plugins.load(str(ROOT / name), "plant") if name.endswith(".py") else models.get(name)
    nu = len(module.ACTUATED)
    y, u = plots.units(module.XML_PATH.read_text(), nu, nu)
    assert y == declared_units(module)
    assert u == [{"rad": "N m", "m": "N"}[x] for x in y]


def test_units_stay_unknown_where_they_cannot_be_derived():
    xml = load_plant("two_link_arm").xml
    assert plots.units(xml, 1, 2) == ([None], ["N m", "N m"])  # outputs not paired with inputs
    assert plots.units(None, 2, 2) == ([None, None], [None, None])
    assert plots.units("<mujoco><worldbody>", 1, 1) == ([None], [None])  # does not compile
    tendon = """<mujoco><worldbody><body><joint name="j" type="hinge"/><geom size="0.1" mass="1"/></body></worldbody>
      <tendon><fixed name="t"><joint joint="j" coef="1"/></fixed></tendon><actuator><motor tendon="t"/></actuator></mujoco>"""
    assert plots.units(tendon, 1, 1) == ([None], [None])


def _lines(ax) -> list[str]:
    return [line.get_label() for line in ax.get_lines()]


@pytest.mark.parametrize("name,ny,band,funnel,unit", [
    ("arm-nfctsm", 2, True, False, "rad"), ("car-funnel-blr2018", 1, True, True, "m"),
    ("pendulum-pd-gravity", 1, False, False, "rad")])
def test_error_figure_is_logarithmic_with_what_the_log_has(sample_logs, name, ny, band, funnel, unit):
    data = read_log(sample_logs[name])
    assert ("rho" in data.channels["/tracking"]) == band and ("psi" in data.channels["/internals"]) == funnel
    y_units, u_units = plots.units(data.attachments["model.xml"], ny, data.channels["/control"]["u"].shape[1])
    fig = plots.error_figure(data.channels, name, y_units)
    axes = fig.axes
    assert len(axes) == ny
    for i, ax in enumerate(axes):
        assert ax.get_yscale() == "log" and ax.get_ylabel() == f"|e{i + 1}| [{unit}]"
        labels = _lines(ax)
        assert labels[0] == f"|e{i + 1}|"
        assert ("ρ(t) (band)" in labels) == band and ("ψ(t) (funnel)" in labels) == funnel
    fig = plots.control_figure(data.channels, name, u_units)
    assert [ax.get_ylabel() for ax in fig.axes] == [f"u{i + 1} [{'N m' if unit == 'rad' else 'N'}]"
                                                   for i in range(len(fig.axes))]


def test_replay_plot_writes_the_figures_from_the_log(sample_logs, tmp_path):
    proc = run_cli("replay", sample_logs["car-funnel-blr2018"], "--plot", str(tmp_path), "--json")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["control.png", "errors.png"]
    assert all(p.stat().st_size > 1000 for p in tmp_path.iterdir())
