"""Scenario files: defaults in one place, unknown keys named with a suggestion, bad values."""

import codecs
import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import same_bits
from el_harness.sim import scenario
from el_harness.errors import InputError, InvalidParameter

BASE = {"model": {"name": "two_link_arm"}, "controller": {"law": "computed-torque"}}


def resolve(**tables):
    raw = {**BASE, **tables}
    return scenario.resolve(raw, "test")


@pytest.mark.parametrize("name", sorted(scenario.registered()))
def test_every_registered_scenario_resolves_and_round_trips(name, tmp_path):
    sc = scenario.load(name)
    text = scenario.to_toml(sc.config)
    path = tmp_path / "copy.toml"
    path.write_text(text)
    again = scenario.load(str(path))
    assert again.config == sc.config


@pytest.mark.parametrize("name", sorted(scenario.registered()))
def test_show_config_toml_holds_every_value_bit_for_bit(name):
    """``to_toml`` (tomli-w) loses nothing: the TOML it prints parses to the resolved config with
    every float's bits; the comparison itself tells a 15-digit writer's floats from the true ones."""
    config = scenario.toml_plain(scenario.load(name).config)
    assert same_bits(tomllib.loads(scenario.to_toml(config)), config)
    assert not same_bits(float(f"{0.1 + 0.2:.15g}"), 0.1 + 0.2) and not same_bits(-0.0, 0.0)


@settings(max_examples=300, deadline=None)
@given(x=st.floats(allow_nan=False) | st.floats(min_value=-1e-300, max_value=1e-300))
def test_show_config_toml_holds_any_float_bit_for_bit(x):
    config = {"controller": {"epsilon": x, "k1": [x, -x]}}
    assert same_bits(tomllib.loads(scenario.to_toml(config)), config)


def test_names_follow_model_law():
    names = set(scenario.registered())
    for law in ("nfctsm", "funnel-blr2018", "funnel-bir2021", "funnel-hackl2013", "computed-torque"):
        assert f"arm-{law}" in names and f"arm-{law}-disturbed" in names
    for law in ("nfctsm", "funnel-blr2018", "funnel-bir2021", "computed-torque"):
        assert f"car-{law}" in names and f"car-{law}-disturbed" in names


def test_defaults_fill_in():
    sc = resolve()
    assert sc.duration == scenario.SIMULATION_DEFAULTS["duration"]
    assert sc.control_period == sc.timestep
    assert sc.config["controller"]["kp"] == 100.0  # from controllers/computed_torque.Params
    assert sc.reference[:, 1].tolist() == [1.0, 2.0]  # the model's reference (paper: sin t, sin 2t)


@pytest.mark.parametrize("tables,match", [
    ({"simulaton": {}}, "did you mean 'simulation'"),
    ({"simulation": {"timestpe": 1e-3}}, "did you mean 'timestep'"),
    ({"controller": {"law": "computed-torque", "kq": 1.0}}, "did you mean 'kp'"),
    ({"controller": {"law": "nfctsm", "gamma": 0.9}}, "did you mean 'gamma1'|'gamma2'"),
    ({"controller": {"law": "funel-blr2018"}}, "did you mean 'funnel-blr2018'"),
    ({"disturbance": {"amplitud": 1.0}}, "did you mean 'amplitude'"),
    ({"disturbance": {"mismatch": {"payload": 0.2}}}, "did you mean 'payload_mass'"),
    ({"logging": {"rate": 10}}, "did you mean 'rate_hz'"),
])
def test_unknown_keys_suggest_the_nearest(tables, match):
    with pytest.raises(InputError, match=match):
        resolve(**tables)


@pytest.mark.parametrize("tables,exc,match", [
    ({"simulation": {"timestep": 0}}, InputError, "timestep must be > 0"),
    ({"simulation": {"timestep": "fast"}}, InputError, "timestep must be a number"),
    ({"simulation": {"duration": float("nan")}}, InputError, "duration must be finite"),
    ({"simulation": {"timestep": 1e-4, "control_period": 1.5e-4}}, InvalidParameter, "whole multiple"),
    ({"simulation": {"integrator": "rk4"}}, InputError, "RK4"),
    ({"initial": {"qpos": [float("nan"), 0.0]}}, InputError, "initial.qpos must be finite"),
    ({"initial": {"qpos": [0.0]}}, InputError, "list of 2"),
    ({"reference": {"amplitude": [float("inf"), 1.0]}}, InputError, "finite"),
    ({"disturbance": {"kind": "constant", "amplitude": 1e11}}, InvalidParameter, "1e10"),
    ({"disturbance": {"kind": "constant", "amplitude": float("nan")}}, InvalidParameter, "finite"),
    ({"disturbance": {"kind": "sinusoid", "amplitude": 1.0, "omega": -1.0}}, InvalidParameter, "omega"),
    ({"disturbance": {"kind": "wind"}}, InvalidParameter, "kind must be one of"),
    ({"disturbance": {"u_max": 0.0}}, InvalidParameter, "u_max"),
    ({"logging": {"enabled": "yes"}}, InputError, "true or false"),
    ({"model": {"name": "no_such_model"}}, InputError, "unknown model"),
    ({"model": {}}, InputError, "needs name"),
])
def test_bad_values_name_the_key(tables, exc, match):
    with pytest.raises(exc, match=match):
        resolve(**tables)


def test_missing_controller_table():
    with pytest.raises(InputError, match=r"\[controller\] needs law"):
        scenario.resolve({"model": {"name": "two_link_arm"}}, "x")


def test_overrides_parse_toml_values():
    sc = scenario.load("arm-nfctsm", ["controller.epsilon=0.01", "simulation.integrator=RK4",
                                      "controller.k1=[2.0, 3.0]"], duration=0.5)
    assert sc.law_params.epsilon == 0.01 and sc.integrator == "RK4" and sc.duration == 0.5
    assert sc.law_params.k1 == (2.0, 3.0)
    with pytest.raises(InputError, match="dotted.key=value"):
        scenario.load("arm-nfctsm", ["controller.epsilon"])


def test_unknown_scenario_suggests():
    with pytest.raises(InputError, match="did you mean 'arm-nfctsm'"):
        scenario.load("arm-nfctms")


def test_disturbance_composition_and_noise_std():
    import numpy as np

    sc = resolve(disturbance={"kind": "step", "amplitude": [1.0, 0.0], "t_step": 0.5, "bias": [0.1, 0.2],
                              "extra": [{"kind": "noise", "amplitude": [0.0, 0.3], "bandwidth": 30.0,
                                         "tones": 64, "seed": 3}]})
    t = np.linspace(0, 200, 200001)
    d = sc.forces.evaluate(t)
    assert d[0, 0] == pytest.approx(0.1) and d[-1, 0] == pytest.approx(1.1)
    assert np.std(d[:, 1]) == pytest.approx(0.3, rel=0.05)  # band-limited noise has the stated std
    again = resolve(disturbance={"kind": "noise", "amplitude": 0.3, "seed": 3})
    other = resolve(disturbance={"kind": "noise", "amplitude": 0.3, "seed": 4})
    assert not np.array_equal(again.forces.tones, other.forces.tones)
    assert math.isinf(sc.u_max[0])


@pytest.mark.parametrize("law,field,bad", [
    ("funnel-blr2018", "psi0", 0.0), ("funnel-blr2018", "psi_inf", 5.0), ("funnel-bir2021", "decay", -1.0),
    ("funnel-hackl2013", "psi1_scale", 0.0), ("computed-torque", "kp", -1.0), ("computed-torque", "kd", 0.0),
    ("nfctsm", "gamma1", 1.2), ("nfctsm", "epsilon", 0.0),
])
def test_out_of_range_law_parameters(law, field, bad):
    with pytest.raises(InvalidParameter, match=field):
        resolve(controller={"law": law, field: bad})


@pytest.mark.parametrize("value", [3, 0, 1.5])
def test_simulation_seed_is_an_unknown_key_that_names_the_component_seeds(value, tmp_path):
    """It never had an effect (each component has its own seed), so it is not accepted."""
    with pytest.raises(InputError, match=r"unknown key 'simulation.seed'.*never had an effect.*disturbance.seed"):
        resolve(simulation={"seed": value})
    with pytest.raises(InputError, match="simulation.seed"):
        scenario.load("arm-nfctsm", [f"simulation.seed={value}"])
    path = tmp_path / "old.toml"
    text = scenario.to_toml(scenario.load("arm-nfctsm").config)
    path.write_text(text.replace("[simulation]\n", f"[simulation]\nseed = {value}\n", 1))
    with pytest.raises(InputError, match="unknown key 'simulation.seed'"):
        scenario.load(str(path))
    assert "seed" not in scenario.resolve(BASE, "x").config["simulation"]


def test_a_log_record_with_simulation_seed_resolves_as_before_with_a_note():
    """Logs written before the key was removed record it in their scenario: ``from_log`` drops it."""
    sc = scenario.load("arm-nfctsm-disturbed", duration=0.5)
    assert sc.notes == ()
    old = {**sc.config, "simulation": {**sc.config["simulation"], "seed": 7}}
    again = scenario.resolve(old, sc.name, from_log=True)
    assert again.config == sc.config and "seed" not in again.config["simulation"]
    assert len(again.notes) == 1
    assert "simulation.seed" in again.notes[0] and "never had an effect" in again.notes[0]
    assert np.array_equal(again.forces.tones, sc.forces.tones) and np.array_equal(again.noise, sc.noise)
    assert scenario.resolve(sc.config, sc.name, from_log=True).notes == ()  # a log written after
    with pytest.raises(InputError, match="simulation.seed"):
        scenario.resolve(old, sc.name)  # only a log's record may carry it


@pytest.mark.parametrize("duration,timestep,steps", [
    (1.6e-3, 1e-3, 1),    # not a whole number of steps: the last whole step not past the duration
    (2.5e-3, 1e-3, 2),
    (3e-3, 1e-3, 3),
    (0.3, 0.1, 3),        # 0.3 / 0.1 = 2.9999999999999996: floating error, 3 steps
    (0.7, 0.1, 7),        # 6.999999999999999
    (1e-3, 1e-3, 1),
    (10.0, 5e-6, 2_000_000),  # 1999999.9999999998
])
def test_whole_steps_floors_with_a_tolerance_for_floating_error(duration, timestep, steps):
    assert scenario.whole_steps(duration, timestep) == steps


# --- files that once crashed the reader, and --show-config's TOML ---------------------------

@pytest.mark.parametrize("content, why", [
    (b"\xff\xfe[\x00m\x00", "UTF-16"),
    (b"[model]\nname = '\xff'\n", "not UTF-8"),
    (("a = " + "[" * 5000 + "]" * 5000).encode(), "nested too deeply"),
    (b"[model\n", "not valid TOML"),
])
def test_unreadable_files_are_one_line(tmp_path, content, why):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(InputError, match=why) as err:
        scenario.load(str(path))
    assert "\n" not in str(err.value)


def test_special_files_are_refused_without_reading(tmp_path):
    os.mkfifo(tmp_path / "fifo.toml")  # opening it for reading would wait for a writer forever
    for path in ("/dev/zero", str(tmp_path / "fifo.toml"), str(tmp_path)):
        with pytest.raises(InputError, match="not a regular file"):
            scenario.load_file(Path(path))
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (scenario.MAX_FILE_BYTES + 1))
    with pytest.raises(InputError, match="larger than"):
        scenario.load_file(big)


def test_a_utf8_byte_order_mark_is_skipped(tmp_path):
    text = scenario.registered()["arm-nfctsm"].read_bytes()
    path = tmp_path / "bom.toml"
    path.write_bytes(codecs.BOM_UTF8 + text)
    assert scenario.load(str(path)).config == scenario.load("arm-nfctsm").config


@settings(max_examples=200, deadline=None)
@given(description=st.text(), key=st.text(min_size=1))
def test_show_config_toml_reads_back_for_any_string_and_key(description, key):
    config = {"meta": {"description": description}, "model": {"name": "two_link_arm", "variant": {key: 1.0}}}
    assert tomllib.loads(scenario.to_toml(config)) == config
