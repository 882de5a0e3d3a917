"""Sweep files: grids, ranges, seeded samples, the run set, and errors that name the key."""

import math

import pytest

from conftest import ROOT, same_bits
from el_harness.sim import runner, scenario
from el_harness.sweep import spec as sweepspec
from el_harness.errors import InputError


def spec(text, tmp_path, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return sweepspec.load(p)


BASE = 'base = "arm-nfctsm"\nduration = 0.01\n'


def test_grid_range_and_random_values_and_the_product(tmp_path):
    s = spec(BASE + """
[params]
"controller.epsilon" = {start = 1e-3, stop = 1e-1, num = 3, log = true}
"simulation.timestep" = [5e-6, 1e-5]
"disturbance.seed" = {random = {low = 0, high = 1000, num = 2, seed = 4}}
"disturbance.amplitude" = {start = 0.0, stop = 1.0, num = 3}
""", tmp_path)
    eps, h, seed, amp = s.params
    assert eps.values == pytest.approx((1e-3, 1e-2, 1e-1), rel=1e-12) and eps.log
    assert eps.values[0] == 1e-3 and eps.values[-1] == 1e-1  # endpoints exact
    assert h.values == (5e-6, 1e-5) and h.kind == "values"
    assert all(isinstance(v, int) and 0 <= v <= 1000 for v in seed.values)
    assert amp.values == (0.0, 0.5, 1.0) and not amp.log
    runs = s.runs()
    assert len(runs) == 3 * 2 * 2 * 3
    assert runs[1].values == {"controller.epsilon": eps.values[0], "simulation.timestep": 5e-6,
                              "disturbance.seed": seed.values[0], "disturbance.amplitude": 0.5}  # last fastest
    assert {r.key for r in runs} == {None}  # keyed once resolved
    keys = run_keys(s)
    assert len(set(keys)) == len(runs)
    # Same file, same samples and keys (seeded); a changed fixed setting changes every key.
    assert run_keys(spec(open(tmp_path / "s.toml").read(), tmp_path, "t.toml")) == keys
    other = spec(open(tmp_path / "s.toml").read().replace("duration = 0.01", "duration = 0.02"), tmp_path, "u.toml")
    assert not set(run_keys(other)) & set(keys)


def run_keys(s):
    runs = s.runs()
    return [r.key for r in s.keyed(runs, sweepspec.validate(s, runs))]


def test_the_key_covers_the_resolved_scenario_backend_and_sources(tmp_path, monkeypatch):
    """Not the spec's text: the base file as it reads now, the backend and the harness's sources."""
    from el_harness import _numba_cache

    base = tmp_path / "base.toml"
    base.write_text(open(scenario.registered()["arm-nfctsm"]).read())
    text = 'base = "base.toml"\nduration = 0.01\n[params]\n"controller.epsilon" = [0.002, 0.05]\n'
    keys = run_keys(spec(text, tmp_path))
    assert run_keys(spec(text, tmp_path)) == keys
    base.write_text(base.read_text().replace("k1 = 2.0", "k1 = 2.5"))  # the spec is the same file
    edited = run_keys(spec(text, tmp_path))
    assert not set(edited) & set(keys)
    assert not set(run_keys(spec('backend = "analytic"\n' + text, tmp_path))) & set(edited)
    monkeypatch.setattr(_numba_cache, "sources_sha256", lambda: "0" * 64)
    assert not set(run_keys(spec(text, tmp_path))) & set(edited)


def test_runs_that_resolve_to_the_same_scenario_are_an_error(tmp_path):
    s = spec(BASE + '[params]\n"controller.epsilon" = [0.002, 0.05]\n', tmp_path)
    runs = s.runs()
    sc = sweepspec.validate(s, runs)[0]
    with pytest.raises(InputError, match=r"sweep runs 0 and 1 resolve to the same scenario"):
        s.keyed(runs, [sc, sc])


def test_dotted_toml_tables_and_integer_ranges(tmp_path):
    s = spec(BASE + """
[params.controller]
epsilon = [0.01, 0.02]
[params."disturbance.seed"]
start = 0
stop = 6
num = 4
""", tmp_path)
    assert [p.key for p in s.params] == ["controller.epsilon", "disturbance.seed"]
    assert s.params[1].values == (0, 2, 4, 6)


def test_overrides_round_trip_through_the_scenario_loader(tmp_path):
    s = spec(BASE + """
log_rate_hz = 50.0
[set]
"disturbance.kind" = "sinusoid"
[params]
"disturbance.amplitude" = [[1.0, 2.5], 0.5]
"controller.epsilon" = [0.011]
""", tmp_path)
    run = s.runs()[0]
    sc = scenario.load(s.base, s.overrides(run), s.duration)
    assert sc.config["disturbance"]["amplitude"] == [1.0, 2.5]
    assert sc.config["disturbance"]["kind"] == "sinusoid"
    assert sc.law_params.epsilon == 0.011 and sc.log_rate_hz == 50.0 and sc.duration == 0.01
    assert "--set 'controller.epsilon=0.011'" in s.command(run)


def test_log_spaced_grids_are_detected_for_log_axes():
    assert sweepspec.log_spaced([5e-6, 2e-5, 1e-4])
    assert sweepspec.log_spaced([1e-3, 1e-1])
    assert not sweepspec.log_spaced([1, 2, 3, 4])
    assert not sweepspec.log_spaced([-1.0, 1.0, 2.0])


@pytest.mark.parametrize("text, match", [
    ('base = "arm-nfctsm"\nbackedn = "engine"\n[params]\n"controller.epsilon" = [1e-2]',
     r"unknown key 'backedn'; did you mean 'backend'\?"),
    (BASE + '[params]\n"controller.epsilon" = {valuse = [1e-2]}',
     r"unknown key 'params.controller.epsilon.valuse'; did you mean 'values'\?"),
    (BASE + '[params]\n"controller.epsilon" = []', r"params.controller.epsilon: empty grid"),
    (BASE + '[params]\n"controller.epsilon" = {start = 1e-3, stop = 1e-2, num = 0}',
     r"params.controller.epsilon: empty grid"),
    (BASE + '[params]\n"controller.epsilon" = {random = {low = 1, high = 2, num = 0}}',
     r"params.controller.epsilon: empty grid"),
    (BASE + '[params]\n"controller.epsilon" = {random = {low = 1, hihg = 2, num = 3}}',
     r"unknown key 'params.controller.epsilon.random.hihg'; did you mean 'high'\?"),
    (BASE + '[params]\n"controller.epsilon" = [1e-2, 1e-2]', r"appears twice"),
    (BASE + '[params]\n"controller.epsilon" = {values = [1e-2], start = 1}', r"exactly one of"),
    (BASE + '[params]\n"simulation.duration" = [1.0]', r"simulation.duration.*'duration'"),
    (BASE + 'collect = ["max_abs_eror"]\n[params]\n"controller.epsilon" = [1e-2]',
     r"unknown key 'collect: max_abs_eror'; did you mean 'max_abs_error'\?"),
    ('base = "arm-nfctms"\n[params]\n"controller.epsilon" = [1e-2]', r"did you mean 'arm-nfctsm'\?"),
    (BASE, r"at least one varied parameter"),
    (BASE + 'backend = "engnie"\n[params]\n"controller.epsilon" = [1e-2]', r"did you mean 'engine'\?"),
])
def test_bad_files_are_one_line_errors_naming_the_key(text, match, tmp_path):
    with pytest.raises(InputError, match=match) as exc:
        spec(text, tmp_path)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("param, match", [
    ('"controller.epsilno" = [1e-2]', r"sweep run 0 \(controller.epsilno=0.01\).*'controller.epsilno'.*'epsilon'"),
    ('"controller.epsilon" = [1e-2, -1.0]', r"sweep run 1 \(controller.epsilon=-1.0\): epsilon must lie in"),
    ('"disturbance.mismatch.mass_scale" = [1.0, -2.0]', r"sweep run 1 .*mass_scale must be positive"),
    ('"initial.qpos" = [[0.0, 0.0], [2.0, 0.0]]', r"sweep run 1 .*initial error"),
])
def test_every_run_is_validated_before_any_starts(param, match, tmp_path):
    s = spec(BASE + "[params]\n" + param, tmp_path)
    with pytest.raises(InputError, match=match):
        sweepspec.validate(s)


def test_the_metric_names_are_those_of_a_run_result():
    r = runner.run(scenario.load("arm-nfctsm", ["logging.enabled=false"], 1e-4))
    names = set()
    for k, v in r.metrics.items():
        if isinstance(v, dict):
            names |= {f"{k}.{kk}" for kk in v}
        elif k != "steps_kind":
            names.add(k)
    assert names == set(sweepspec.METRICS)
    assert set(sweepspec.DEFAULT_COLLECT) <= names


def test_toml_values_parse_back_to_the_same_value():
    import tomllib

    for v in (1e-5, 0.1 + 0.2, 3, True, "a \"b\"", "line\nbreak\x7f", [1.0, 2], [[1.0, -0.0], []], math.inf,
              -math.inf, math.nan, -0.0, 5e-324, 1.7976931348623157e308):
        assert same_bits(tomllib.loads(f"v = {sweepspec.toml_value(v)}")["v"], v), v
    for bad in (None, {"a": 1.0}, [None]):
        with pytest.raises(InputError, match="cannot use .* as a scenario value"):
            sweepspec.toml_value(bad)


@pytest.mark.parametrize("path", sorted((ROOT / "docs" / "examples").glob("sweep_*.toml")), ids=lambda p: p.name)
def test_every_shipped_sweep_reaches_its_runs_bit_for_bit(path):
    """Each run's values and ``[set]`` go to the run as TOML text (``overrides``); what the run's
    scenario holds is the spec's value with every bit, and the file itself survives tomli-w."""
    import tomllib

    import tomli_w

    raw = tomllib.loads(path.read_text())
    assert same_bits(tomllib.loads(tomli_w.dumps(raw)), raw)
    s = sweepspec.load(path)
    for run in s.runs():
        for key, value in {**s.fixed, **run.values}.items():
            sets = {}
            scenario.apply_override(sets, f"{key}={sweepspec.toml_value(value)}")
            for part in key.split("."):
                sets = sets[part]
            assert same_bits(sets, value), (run.index, key, value)
