"""Reliability campaigns: bad inputs, faults during a run, determinism, load; each row a figure.

    .venv/bin/python tests/reliability/reliability_campaigns.py [--rows a,b] [--out DIR] [--quick]

(``make reliability``). Every row is a function taking its size; ``tests/reliability`` runs
each with a small sample and asserts the same checks, this script runs the full campaign and
prints one figure per row (and writes ``results.json`` under ``--out``). Rows:

  mjcf            >= 1000 seeded MJCF mutants per model through load_plant + a cross-check in a
                  restartable worker: accepted / rejected / detected / silent / crashed / hung
  mjcf-wrong      MJCF that compiles but does not fit the harness: ModelError before any step
  scenarios       seeded scenario mutants (wrong types, unknown keys, missing tables) through
                  resolve (and a run of the accepted ones): only one-line HarnessErrors
  cli-rejections  NaN/Inf states and references, disturbances beyond 1e10, every controller
                  range, |e(0)| >= rho(0), bad scenario files: exit 2, one line, no step, no log
  params          every controller range over the whole real line (hypothesis)
  sweeps          seeded sweep-file mutants (el_harness.sweep.spec) through parse + validate
  divergence      huge gains / too long a control period: stop at the first bad step
  warning         a MuJoCo warning mid-run: status diverged, warning named, time never goes back
  boundary        a funnel boundary reached: status boundary
  sigkill         SIGKILL at random points: recover gives a prefix of the same run
  signals         SIGINT / SIGTERM: complete log, status interrupted, exit 130
  disk-full       a write to a full device: one-line LogError, exit non-zero, partial salvageable
  log-fuzz        bit flips / truncation / garbage into read_log: LogError or exactly the data
  determinism     same scenario and seed: bit-identical logged signals (in and across processes)
  versions        a log claiming other versions: replay --verify says so
  memory          a 1e6-step engine run: RSS growth (logging off / on)
  many-runs       1000 runs in one process: open files and RSS growth
  big-log         a 1 GB log: harness replay prints its summary in under a second
  bad-files, bad-outputs, bad-metadata
                  inputs and outputs that once gave tracebacks (rows_bad_io.py): unreadable
                  scenario/sweep files, unusable --out folders, logs with odd metadata
  recover-outputs, salvage-holes, verify-tamper
  horizons, max-period-horizon
                  data loss and silently wrong results (rows_data_loss.py): recover never
                  replaces or deletes what it did not write; a salvage reports every hole; a
                  tampered log never verifies; the engine's horizon and the period bisection
  sweep-tables, sweep-resume, sweep-signals
                  sweeps (rows_sweep.py): a damaged OUT is refused in one line and left as it
                  is, or resumed correctly; an edit between two invocations reruns exactly the
                  changed runs and loses no row; SIGINT/SIGTERM keep every finished row, exit
                  130/143 and leave no process behind

Figures come from the machine this runs on (the noisy 2-core development VM for the numbers
in docs/reliability.md).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))
os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402

import reliability_lib as rl  # noqa: E402
import rows_bad_io as bad_io  # noqa: E402
import rows_data_loss as data_loss  # noqa: E402
import rows_sweep as sweep_rows  # noqa: E402

ROOT = rl.ROOT


def _result(row: str, ok: bool, figure: str, **details) -> dict:
    return {"row": row, "ok": bool(ok), "figure": figure, **details}


# --- bad input --------------------------------------------------------------------------------

def row_mjcf(workdir: Path, n_per_model: int = 1000, seed: int = 0) -> dict:
    res = rl.mjcf_campaign(n_per_model, seed, Path(workdir) / "mjcf")
    c = res["counts"]
    total = sum(c.values())
    bad = c["silent"] + c["bad_error"] + c["crashed"] + c["hung"]
    figure = (f"{total} mutants ({n_per_model} per model, seed {seed}): {c['accepted']} accepted, "
              f"{c['rejected']} rejected with a one-line HarnessError, {c['detected']} loaded and flagged by "
              f"the cross-check, {c['silent']} silently wrong, {c['bad_error']} other errors, "
              f"{c['crashed']} crashed, {c['hung']} hung ({res['seconds']:.0f} s)")
    return _result("mjcf", bad == 0, figure, **res)


def mjcf_wrong_cases() -> dict[str, tuple[str, str, str]]:
    arm = rl.MODELS["two_link_arm"].read_text()
    car = rl.MODELS["mass_on_car"].read_text()
    return {
        "timestep 0": ("two_link_arm", arm.replace('timestep="1e-3"', 'timestep="0"'), "timestep"),
        "timestep negative": ("two_link_arm", arm.replace('timestep="1e-3"', 'timestep="-1e-3"'), "timestep"),
        "negative damping": ("two_link_arm", arm.replace('damping="0"', 'damping="-1"'), "dof_damping must be >= 0"),
        "negative damping (car)": ("mass_on_car", car.replace('damping="1"', 'damping="-1"'), "dof_damping must be >= 0"),
        "NaN armature": ("two_link_arm", arm.replace('armature="0"', 'armature="nan"'), "dof_armature holds non-finite"),
        "infinite gravity": ("two_link_arm", arm.replace('gravity="0 0 -9.81"', 'gravity="0 0 -inf"'), "gravity must be finite"),
        "NaN gravity": ("mass_on_car", car.replace('gravity="0 0 0"', 'gravity="nan 0 0"'), "gravity must be finite"),
        "joint renamed": ("two_link_arm", arm.replace('name="q2"', 'name="elbow"').replace('joint="q2"', 'joint="elbow"'),
                          "no joint named 'q2'"),
        "hinge made slide": ("two_link_arm", arm.replace('<joint name="q2"/>', '<joint name="q2" type="slide" axis="1 0 0"/>'),
                             "must be a hinge"),
        "slide made hinge": ("mass_on_car", car.replace('<joint name="x" axis="1 0 0"/>', '<joint name="x" type="hinge" axis="0 1 0"/>'),
                             "must be a slide"),
        "extra joint": ("two_link_arm", arm.replace('<site name="tip"', '<body name="b3" pos="1 0 0"><joint name="q3"/>'
                        '<inertial pos="0 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/></body><site name="tip"'),
                        "expected joints"),
        "joint missing": ("mass_on_car", car.replace('<joint name="s" axis="0.70710678118654757 0 0.70710678118654757" '
                                                     'stiffness="2" damping="1"/>', '')
                          .replace('<key name="home" qpos="0 0" qvel="0 0"/>', ''), "expected joints"),
        "force-limited motor": ("two_link_arm", arm.replace('<motor name="u1" joint="q1" gear="1"',
                                                            '<motor name="u1" joint="q1" gear="1" forcerange="-1 1"'),
                                "must not be limited"),
        "actuation disabled": ("mass_on_car", car.replace('<flag contact="disable"', '<flag actuation="disable" contact="disable"'),
                               "actuation must not be disabled"),
        "joint reference not 0": ("two_link_arm", arm.replace('<joint name="q2"/>', '<joint name="q2" ref="0.2"/>'),
                                  "qpos0) must be 0"),
        "gravity pointing up": ("two_link_arm", arm.replace('gravity="0 0 -9.81"', 'gravity="0 0 9.81"'),
                                "gravity must point along -z"),
    }


def row_mjcf_wrong(workdir: Path) -> dict:
    """Each case compiles in MuJoCo (checked) and must be a one-line ModelError from
    load_plant, and exit 2 from ``harness validate --mjcf`` before the validation starts."""
    import mujoco

    from el_harness import validate
    from el_harness.errors import ModelError
    from el_harness.sim.plant import load_plant

    workdir = Path(workdir) / "mjcf-wrong"
    workdir.mkdir(parents=True, exist_ok=True)
    cases, failures = {}, []
    started = []
    real_validate = validate.validate_plant
    for name, (model, text, match) in mjcf_wrong_cases().items():
        path = workdir / (name.replace(" ", "_").replace("(", "").replace(")", "") + ".xml")
        path.write_text(text)
        rec = {"model": model}
        try:
            mujoco.MjModel.from_xml_path(str(path))
            rec["mujoco_compiles"] = True
        except ValueError as e:
            rec["mujoco_compiles"] = False
            rec["mujoco_error"] = " ".join(str(e).split())[:200]
        try:
            load_plant(model, mjcf_path=path)
            rec["load_plant"] = "accepted"
        except ModelError as e:
            rec["load_plant"] = "ModelError"
            rec["message"] = str(e)
        except Exception as e:  # noqa: BLE001
            rec["load_plant"] = f"{type(e).__name__}: {e}"
        validate.validate_plant = lambda *a, **k: started.append(name) or real_validate(*a, **k)
        try:
            code, err = _cli(["validate", "--model", model, "--mjcf", str(path), "--samples", "10", "--no-accuracy"])
        finally:
            validate.validate_plant = real_validate
        rec["cli_exit"], rec["cli_stderr"] = code, err
        ok = (rec["load_plant"] == "ModelError" and match in rec.get("message", "") and rl.one_line(rec["message"])
              and code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("harness: error:")
              and name not in started)
        # "compiles but wrong": MuJoCo itself must accept these (else the case tests MuJoCo, not us)
        ok &= rec["mujoco_compiles"]
        rec["ok"] = ok
        cases[name] = rec
        if not ok:
            failures.append(name)
    figure = (f"{len(cases)} MJCF that MuJoCo compiles but the harness cannot use (timestep <= 0, negative "
              f"damping, NaN armature, non-finite gravity, wrong / missing / extra joints, limited or disabled "
              f"actuation): {len(cases) - len(failures)} rejected by load_plant with a one-line ModelError naming "
              f"the problem and exit 2 from harness validate before any check ran")
    return _result("mjcf-wrong", not failures, figure, cases=cases, failures=failures)


def row_scenarios(workdir: Path, n: int = 2000, seed: int = 0, run_fraction: float = 0.25) -> dict:
    res = rl.scenario_campaign(n, seed, Path(workdir) / "scenarios", run_fraction=run_fraction)
    c = res["counts"]
    bad = c["bad_error"] + c["crashed"] + c["hung"] + c["bad_log"]
    figure = (f"{n} scenario mutants (seed {seed}): {c['accepted']} resolved, {c['rejected']} rejected with a "
              f"one-line HarnessError, {c['bad_error']} other errors, {c['crashed']} crashed, {c['hung']} hung; "
              f"{c['ran'] + c['run_rejected']} of the resolved ones run: {c['ran']} ran, {c['run_rejected']} "
              f"rejected before the first step ({c['run_rejected_with_log']} left a log, {c['bad_log']} a log "
              f"claiming completed) ({res['seconds']:.0f} s)")
    return _result("scenarios", bad == 0, figure, **res)


@contextlib.contextmanager
def _no_step_probe():
    """Records every call into the backends' loops (runner.run_engine / run_ode)."""
    from el_harness.sim import runner

    calls = []
    real = runner.run_engine, runner.run_ode

    def engine(*a, **k):
        calls.append("engine")
        return real[0](*a, **k)

    def ode(*a, **k):
        calls.append("ode")
        return real[1](*a, **k)

    runner.run_engine, runner.run_ode = engine, ode
    try:
        yield calls
    finally:
        runner.run_engine, runner.run_ode = real


def _cli(argv: list[str]) -> tuple[int, str]:
    """``harness ARGV`` in this process: (exit code, stderr)."""
    from el_harness import cli

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = cli.main(argv)
        except SystemExit as e:  # argparse errors
            code = e.code
    return code, err.getvalue()


# Controller ranges, from the Params docstrings (the specification the property test checks
# the code against): field -> (low, high, low_open, high_open). Funnel psi0 >= psi_inf (0.05
# by default) and psi_inf <= psi0 (3.0 by default).
BAND_RANGES = {"rho0": (0, math.inf, True, True), "rho_T": (0, math.inf, True, True),
               "kappa": (0, 1, True, True), "Tf": (0, math.inf, True, True)}
FUNNEL_RANGES = {"psi0": (0.05, math.inf, False, True), "psi_inf": (0, 3.0, True, False),
                 "decay": (0, math.inf, True, True), **BAND_RANGES}
RANGES = {
    "nfctsm": {**{k: (0, math.inf, True, True) for k in ("k1", "k2", "k3", "k4", "p1", "p2", "epsilon")},
               "gamma1": (0.5, 1, True, True), "gamma2": (0, 1, True, True), **BAND_RANGES},
    "funnel-blr2018": FUNNEL_RANGES,
    "funnel-bir2021": FUNNEL_RANGES,
    "funnel-hackl2013": {**FUNNEL_RANGES, "psi1_scale": (0, math.inf, True, True)},
    "computed-torque": {"kp": (0, math.inf, True, True), "kd": (0, math.inf, True, True), **BAND_RANGES},
}
LAW_SCENARIO = {"nfctsm": "arm-nfctsm", "funnel-blr2018": "arm-funnel-blr2018", "funnel-bir2021": "arm-funnel-bir2021",
                "funnel-hackl2013": "arm-funnel-hackl2013", "computed-torque": "arm-computed-torque"}


def in_range(v: float, lo, hi, lo_open, hi_open) -> bool:
    if not math.isfinite(v):
        return False
    return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)


def _outside_value(lo, hi, lo_open, hi_open) -> float:
    return lo if lo_open else math.nextafter(lo, -math.inf)


def cli_rejection_cases() -> list[tuple[str, str, list[str]]]:
    """(what, scenario, --set overrides) that must be rejected before any step."""
    cases = [
        ("NaN initial q", "arm-computed-torque", ["initial.qpos=[nan, 0.0]"]),
        ("Inf initial qdot", "car-computed-torque", ["initial.qvel=[0.0, inf]"]),
        ("initial qdot beyond 1e10", "arm-computed-torque", ["initial.qvel=[1.1e10, 0.0]"]),
        ("NaN reference amplitude", "arm-nfctsm", ["reference.amplitude=[nan, 0.5]"]),
        ("Inf reference omega", "car-funnel-blr2018", ["reference.omega=inf"]),
        ("-Inf reference offset", "arm-computed-torque", ["reference.offset=[-inf, 0.0]"]),
        ("NaN disturbance amplitude", "arm-computed-torque", ["disturbance.kind='constant'", "disturbance.amplitude=nan"]),
        ("disturbance amplitude 1.1e10", "arm-computed-torque", ["disturbance.kind='step'", "disturbance.amplitude=1.1e10"]),
        ("disturbance bias -inf", "car-computed-torque", ["disturbance.bias=[-inf, 0.0]"]),
        ("disturbance omega inf", "arm-computed-torque", ["disturbance.kind='sinusoid'", "disturbance.amplitude=1.0",
                                                          "disturbance.omega=inf"]),
        ("disturbance phase NaN", "arm-computed-torque", ["disturbance.kind='sinusoid'", "disturbance.amplitude=1.0",
                                                          "disturbance.phase=nan"]),
        ("disturbance t_step inf", "arm-computed-torque", ["disturbance.kind='step'", "disturbance.amplitude=1.0",
                                                           "disturbance.t_step=inf"]),
        ("components adding up beyond 1e10", "arm-computed-torque",
         ["disturbance.kind='constant'", "disturbance.amplitude=6e9", "disturbance.bias=6e9"]),
        ("sensor noise std inf", "arm-computed-torque", ["disturbance.sensor_noise.q_std=inf"]),
        ("sensor noise tones 0", "arm-computed-torque", ["disturbance.sensor_noise.q_std=0.01",
                                                         "disturbance.sensor_noise.tones=0"]),
        ("noise seed -1", "arm-computed-torque", ["disturbance.kind='noise'", "disturbance.amplitude=1.0",
                                                  "disturbance.seed=-1"]),
        ("u_max NaN", "arm-computed-torque", ["disturbance.u_max=nan"]),
        ("|e(0)| >= rho(0) (nfctsm)", "arm-nfctsm", ["initial.qpos=[1.5, 0.0]"]),
        ("|e(0)| >= rho(0) (car nfctsm)", "car-nfctsm", ["initial.qpos=[5.0, 0.0]"]),
        ("initial error outside the funnel", "arm-funnel-bir2021", ["controller.psi0=0.06", "initial.qpos=[0.5, 0.0]"]),
        ("timestep 0", "arm-computed-torque", ["simulation.timestep=0.0"]),
        ("1e300 steps", "arm-computed-torque", ["simulation.timestep=1e-300"]),
        ("control period not a multiple", "arm-computed-torque", ["simulation.control_period=1.5e-4"]),
        ("log rate beyond the step rate", "arm-computed-torque", ["logging.rate_hz=1e300"]),
        ("string gain", "arm-computed-torque", ["controller.kp=abc"]),
        ("bool gain", "arm-nfctsm", ["controller.k1=true"]),
        ("list for a scalar", "arm-nfctsm", ["controller.gamma1=[0.7, 0.8]"]),
        ("wrong number of gains", "arm-nfctsm", ["controller.k1=[1.0, 2.0, 3.0]"]),
        ("unknown key", "arm-nfctsm", ["controller.gama1=0.8"]),
        ("unknown table", "arm-nfctsm", ["simulaton.timestep=1e-3"]),
        ("string mass scale", "arm-computed-torque", ["model.mass_scale=heavy"]),
    ]
    for law, ranges in RANGES.items():
        for field, (lo, hi, lo_open, hi_open) in ranges.items():
            cases.append((f"{law} {field} at its excluded bound", LAW_SCENARIO[law],
                          [f"controller.{field}={_outside_value(lo, hi, lo_open, hi_open)!r}"]))
            if math.isfinite(hi):
                bad = hi if hi_open else math.nextafter(hi, math.inf)
                cases.append((f"{law} {field} above its range", LAW_SCENARIO[law], [f"controller.{field}={bad!r}"]))
    return cases


SCENARIO_FILE_CASES = {
    "unknown key": ("[model]\nname = 'two_link_arm'\n[controller]\nlaw = 'computed-torque'\n"
                    "[simulation]\ndurration = 1.0\n", "did you mean 'duration'"),
    "unknown table": ("[model]\nname = 'two_link_arm'\n[controler]\nlaw = 'nfctsm'\n", "unknown key 'controler'"),
    "missing [model]": ("[controller]\nlaw = 'nfctsm'\n", "[model] needs name"),
    "missing [controller]": ("[model]\nname = 'mass_on_car'\n", "[controller] needs law"),
    "table given as a number": ("model = 3\n[controller]\nlaw = 'nfctsm'\n", "[model] must be a table"),
    "wrong type (string duration)": ("[model]\nname = 'two_link_arm'\n[controller]\nlaw = 'nfctsm'\n"
                                     "[simulation]\nduration = 'long'\n", "simulation.duration must be a number"),
    "wrong type (table for a vector)": ("[model]\nname = 'two_link_arm'\n[controller]\nlaw = 'nfctsm'\n"
                                        "[initial]\nqpos = {a = 1}\n", "initial.qpos must be a list"),
    "wrong type (integrator)": ("[model]\nname = 'two_link_arm'\n[controller]\nlaw = 'nfctsm'\n"
                                "[simulation]\nintegrator = ['RK4']\n", "simulation.integrator must be one of"),
    "wrong type (extra component)": ("[model]\nname = 'two_link_arm'\n[controller]\nlaw = 'nfctsm'\n"
                                     "[disturbance]\nextra = 5\n", "array of tables"),
    "not TOML": ("[model\nname = ", "not valid TOML"),
}


SWEEP_FILE_CASES = {
    "unknown key": ("base = 'arm-nfctsm'\nduraton = 0.1\n[params]\n'controller.k1' = [1.0, 2.0]\n",
                    "did you mean 'duration'"),
    "missing [params]": ("base = 'arm-nfctsm'\nduration = 0.1\n", "at least one varied parameter"),
    "missing base": ("[params]\n'controller.k1' = [1.0, 2.0]\n", "a sweep needs base"),
    "wrong type (num a string)": ("base = 'arm-nfctsm'\n[params.'controller.k1']\nstart = 1.0\nstop = 2.0\n"
                                  "num = 'three'\n", "num must be an integer"),
    "a value out of range": ("base = 'arm-nfctsm'\nduration = 0.01\n[params]\n'controller.gamma1' = [0.7, 1.5]\n",
                             "gamma1 must lie in"),
}


def row_cli_rejections(workdir: Path, subprocess_cases: int = 3) -> dict:
    """Every case through ``harness run`` (in this process, and the first few in a real
    subprocess): exit 2, exactly one stderr line ``harness: error: ...``, no backend loop
    entered, nothing written under --out."""
    workdir = Path(workdir) / "cli"
    results, failures = [], []
    cases = [(what, sc, [a for s in sets for a in ("--set", s)], None) for what, sc, sets in cli_rejection_cases()]
    files = workdir / "files"
    files.mkdir(parents=True, exist_ok=True)
    for what, (text, match) in SCENARIO_FILE_CASES.items():
        path = files / (what.replace(" ", "_").replace("(", "").replace(")", "").replace("[", "").replace("]", "") + ".toml")
        path.write_text(text)
        cases.append((f"scenario file: {what}", str(path), [], match))
    try:
        import el_harness.sweep.spec  # noqa: F401
        sweeps = True
    except ImportError:  # sweeps not in this checkout
        sweeps = False
    if sweeps:
        for what, (text, match) in SWEEP_FILE_CASES.items():
            path = files / ("sweep_" + what.replace(" ", "_").replace("(", "").replace(")", "").replace("[", "")
                            .replace("]", "") + ".toml")
            path.write_text(text)
            cases.append((f"sweep file: {what}", str(path), ["sweep"], match))
    for i, (what, scen, extra, match) in enumerate(cases):
        out = workdir / f"out-{i}"
        shutil.rmtree(out, ignore_errors=True)
        # scenario files keep their own duration (a wrong one is the point of some cases)
        if extra == ["sweep"]:
            argv = ["sweep", scen, "--out", str(out)]
        else:
            argv = ["run", scen, *([] if match is not None else ["--duration", "0.05"]), "--out", str(out), *extra]
        with _no_step_probe() as calls:
            code, err = _cli(argv)
        rec = {"case": what, "exit": code, "stderr": err.strip(), "stepped": bool(calls),
               "files": sorted(p.name for p in out.glob("*")) if out.exists() else []}
        if i < subprocess_cases or (match is not None and what.endswith("unknown key")):
            proc = rl.cli(*argv, timeout=120)
            rec["subprocess_exit"], rec["subprocess_stderr"] = proc.returncode, proc.stderr.strip()
            rec["subprocess_files"] = sorted(p.name for p in out.glob("*")) if out.exists() else []
        ok = (code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("harness: error:")
              and "Traceback" not in err and not calls and not rec["files"])
        if match is not None:
            ok &= match in err
        if "subprocess_exit" in rec:
            ok &= (rec["subprocess_exit"] == 2 and len(rec["subprocess_stderr"].splitlines()) == 1
                   and not rec["subprocess_files"])
        rec["ok"] = ok
        results.append(rec)
        if not ok:
            failures.append(rec)
    n_sub = sum("subprocess_exit" in r for r in results)
    figure = (f"{len(results)} bad inputs (non-finite or > 1e10 states, references and disturbances, "
              f"{sum(len(r) for r in RANGES.values())} controller fields at and beyond each bound, |e(0)| >= rho(0), "
              f"{len(SCENARIO_FILE_CASES)} malformed scenario files, {len(SWEEP_FILE_CASES) if sweeps else 0} malformed "
              f"sweep files): {len(results) - len(failures)} gave exit 2 with one "
              f"line on stderr, no backend step and no file under --out ({n_sub} also checked in a subprocess)")
    return _result("cli-rejections", not failures, figure, cases=results, failures=failures)


def row_params(max_examples: int = 200, seed: int = 0) -> dict:
    """For every law and field: values drawn over the whole real line (any float, ±inf, NaN,
    the bounds and their neighbours, integers) are accepted iff inside the documented range,
    otherwise InvalidParameter naming the field. Hypothesis, ``max_examples`` per field."""
    from hypothesis import HealthCheck, given, seed as hseed, settings
    from hypothesis import strategies as st

    from el_harness import controllers
    from el_harness.errors import InvalidParameter

    failures, fields, examples = [], 0, 0
    t0 = time.perf_counter()
    for law_name, ranges in RANGES.items():
        law = controllers.get(law_name)
        for field, (lo, hi, lo_open, hi_open) in ranges.items():
            fields += 1
            edges = [x for b in (lo, hi) if math.isfinite(b)
                     for x in (b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf))]
            values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(edges or [0.0]),
                               st.floats(min_value=-10, max_value=10), st.integers(-10**6, 10**6),
                               st.sampled_from([0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, 1e308]))
            seen = [0]

            @hseed(seed)
            @settings(max_examples=max_examples, database=None, deadline=None, derandomize=False,
                      suppress_health_check=list(HealthCheck))
            @given(v=values)
            def prop(v):
                seen[0] += 1
                inside = in_range(float(v), lo, hi, lo_open, hi_open)
                try:
                    law.Params(**{field: v})
                except InvalidParameter as e:
                    assert not inside, f"{law_name}.{field} = {v!r} is inside the range but rejected: {e}"
                    assert field in str(e), f"{law_name}.{field} = {v!r}: the message does not name the field: {e}"
                    assert rl.one_line(str(e))
                else:
                    assert inside, f"{law_name}.{field} = {v!r} is outside the range but accepted"

            try:
                prop()
            except AssertionError as e:
                failures.append(str(e).splitlines()[0][:300])
            except Exception as e:  # noqa: BLE001 - another exception type is a failure too
                failures.append(f"{law_name}.{field}: {type(e).__name__}: {str(e)[:200]}")
            examples += seen[0]
    figure = (f"{fields} controller fields x {max_examples} hypothesis values each ({examples} in all) over the "
              f"whole real line, +-inf and NaN: inside the range accepted, outside rejected with InvalidParameter "
              f"naming the field; {len(failures)} counterexamples ({time.perf_counter() - t0:.0f} s)")
    return _result("params", not failures, figure, fields=fields, examples=examples, failures=failures)


def row_sweeps(workdir: Path, n: int = 500, seed: int = 0) -> dict:
    """Seeded mutants of a valid sweep file through ``el_harness.sweep.spec.parse`` and ``validate``
    in the restartable worker: each parses or is rejected with a one-line HarnessError."""
    try:
        import el_harness.sweep.spec  # noqa: F401
    except ImportError:
        return _result("sweeps", True, "skipped: harness/sweep/spec.py does not exist", skipped=True)
    res = rl.sweep_campaign(n, seed, Path(workdir) / "sweeps")
    c = res["counts"]
    bad = c["bad_error"] + c["crashed"] + c["hung"]
    figure = (f"{n} sweep-file mutants (seed {seed}): {c['accepted']} parsed and validated, {c['rejected']} "
              f"rejected with a one-line HarnessError, {c['bad_error']} other errors, {c['crashed']} crashed, "
              f"{c['hung']} hung ({res['seconds']:.0f} s)")
    return _result("sweeps", bad == 0, figure, **res)


# --- faults during a run ----------------------------------------------------------------------

DIVERGENCE_CASES = [
    # (what, scenario, overrides, duration)
    ("huge gains (kp 1e12)", "arm-computed-torque", ["controller.kp=1e12", "controller.kd=1e6",
                                                      "simulation.timestep=1e-3"], 1.0),
    ("too long a control period (car PD, 50 ms)", "car-computed-torque",
     ["simulation.timestep=1e-3", "simulation.control_period=0.05", "controller.kd=300"], 2.0),
    ("too long a control period (arm PD, 20 ms): MuJoCo warns first", "arm-computed-torque",
     ["simulation.timestep=1e-3", "simulation.control_period=0.02", "controller.kd=300"], 2.0),
    ("too long a control period (paper law, 0.1 ms)", "arm-nfctsm",
     ["simulation.timestep=1e-5", "simulation.control_period=1e-4"], 0.5),
    ("too long a step (paper law, 0.1 ms)", "arm-nfctsm", ["simulation.timestep=1e-4"], 0.5),
    ("huge gains (car paper law, k3 1e9)", "car-nfctsm", ["controller.k3=1e9", "simulation.timestep=1e-4"], 0.5),
]
WARNING_CASES = [
    ("a 1e10 N m step at t = 0.1 s on a 1 g arm", "arm-computed-torque",
     ["model.mass_scale=1e-3", "simulation.timestep=1e-3", "simulation.u_guard=1e15", "disturbance.kind='step'",
      "disturbance.amplitude=1e10", "disturbance.t_step=0.1"], 1.0),
    ("a 1e10 N step at t = 0.25 s on a 4 g car", "car-computed-torque",
     ["model.mass_scale=1e-3", "simulation.timestep=1e-3", "simulation.u_guard=1e15", "disturbance.kind='step'",
      "disturbance.amplitude=[1e10, 0.0]", "disturbance.t_step=0.25"], 1.0),
]
BOUNDARY_CASES = [
    ("funnel-blr2018, saturated input |u| <= 0.5", "arm-funnel-blr2018", ["disturbance.u_max=0.5"], 3.0),
    ("funnel-bir2021, saturated input |u| <= 0.5", "arm-funnel-bir2021", ["disturbance.u_max=0.5"], 3.0),
    ("funnel-blr2018 on the car, saturated |u| <= 0.05", "car-funnel-blr2018", ["disturbance.u_max=0.05"], 5.0),
    ("paper law, 1 ms control period", "arm-nfctsm", ["simulation.timestep=1e-5", "simulation.control_period=1e-3"], 0.5),
]

STOP_OF = {"guard": "diverged", "nonfinite_u": "diverged", "boundary": "boundary", "nonfinite_state": "diverged",
            "warning": "diverged", "time": "diverged"}


def _check_stopped_run(sc, backend: str, out: Path, expect: str, oracle: bool = True) -> dict:
    """Runs ``sc``; compares where it stopped with the independent loop; checks its log."""
    from el_harness.sim import runner
    from el_harness.log import read_log

    r = runner.run(sc, backend, out_dir=out)
    rec = {"status": r.status, "message": r.message, "t_end": r.t_end, "steps": r.steps}
    ok = r.status == expect
    if oracle and backend == "engine":
        o = rl.oracle_engine(sc)
        rec["oracle"] = o
        firsts = {k: v for k, v in o.items() if k in STOP_OF and v is not None}
        if firsts:
            kind, step = min(firsts.items(), key=lambda kv: kv[1])
            rec["oracle_first"] = {"kind": kind, "step": step, "t": step * sc.timestep}
            # Detected within one control step of the first bad value: here exactly at it.
            rec["late_control_steps"] = (r.steps - step) / sc.steps_per_control
            ok &= r.steps == step and STOP_OF[kind] == r.status
        else:
            ok = False
            rec["oracle_first"] = None
    log = Path(r.log)
    rec["log"] = log.name
    ok &= log.suffix == ".mcap" and log.exists() and not Path(str(log) + ".partial").exists()
    data = read_log(log)
    run = data.metadata["run"]
    rec["log_status"], rec["log_t_end"] = run["status"], run["t_end"]
    ok &= run["status"] == r.status and run["t_end"] == r.t_end
    monotone = True
    last = -1.0
    for topic, arrays in data.channels.items():
        t = arrays["t"]
        monotone &= bool(np.all(np.diff(t) > 0)) if t.size > 1 else True
        if t.size:
            last = max(last, float(t[-1]))
            ok &= float(t[-1]) <= r.t_end + 1e-12
    rec["time_monotone"], rec["last_logged_t"] = monotone, last
    ok &= monotone
    names = [e["name"] for e in data.events]
    rec["events"] = names
    want = {"diverged": "divergence", "boundary": ("funnel_boundary", "constraint_boundary")}[expect]
    ok &= any(n in (want if isinstance(want, tuple) else (want,)) for n in names) and names[-1] == "end"
    rec["ok"] = bool(ok)
    return rec


def _scenario(name, sets, duration):
    from el_harness.sim import scenario

    return scenario.load(name, sets, duration)


def row_divergence(workdir: Path, cases=None) -> dict:
    out = Path(workdir) / "divergence"
    cases = DIVERGENCE_CASES if cases is None else cases
    results = {}
    for what, name, sets, dur in cases:
        results[what] = _check_stopped_run(_scenario(name, sets, dur), "engine", out, "diverged")
    bad = [k for k, v in results.items() if not v["ok"]]
    late = max((v.get("late_control_steps", math.inf) for v in results.values()), default=math.inf)
    figure = (f"{len(results)} diverging runs (huge gains, too long control periods): {len(results) - len(bad)} stopped "
              f"at exactly the physics step where an independent step-by-step loop first sees |u| > guard, a "
              f"non-finite value or a MuJoCo warning (latest: {late:g} control steps after it); every log finished, "
              f"run record status diverged, t_end as reported")
    return _result("divergence", not bad, figure, cases=results, failures=bad)


def row_warning(workdir: Path, cases=None) -> dict:
    out = Path(workdir) / "warning"
    cases = WARNING_CASES if cases is None else cases
    results = {}
    for what, name, sets, dur in cases:
        sc = _scenario(name, sets, dur)
        rec = _check_stopped_run(sc, "engine", out, "diverged")
        t_step = sc.config["disturbance"]["t_step"]
        rec["named"] = "MuJoCo warning BAD" in rec["message"]
        rec["after_the_step"] = t_step < rec["t_end"] <= t_step + 10 * sc.timestep
        rec["ok"] = rec["ok"] and rec["named"] and rec["after_the_step"] and rec["oracle_first"]["kind"] == "warning"
        results[what] = rec
    bad = [k for k, v in results.items() if not v["ok"]]
    msgs = "; ".join(sorted({v["message"].split(" at ")[0] for v in results.values()}))
    figure = (f"{len(results)} runs pushed past MuJoCo's 1e10 limit by a disturbance at a given time: "
              f"{len(results) - len(bad)} stopped with status diverged naming the warning ({msgs}) within 10 steps "
              f"of the disturbance, at the oracle's step; logged time strictly increasing on every channel (no "
              f"reset logged as data)")
    return _result("warning", not bad, figure, cases=results, failures=bad)


def row_boundary(workdir: Path, cases=None, ode: bool = True) -> dict:
    out = Path(workdir) / "boundary"
    cases = BOUNDARY_CASES if cases is None else cases
    results = {}
    for what, name, sets, dur in cases:
        results[what] = _check_stopped_run(_scenario(name, sets, dur), "engine", out, "boundary")
    if ode:
        what, name, sets, dur = cases[0]
        results[what + " (analytic backend)"] = _check_stopped_run(_scenario(name, sets, dur), "analytic", out,
                                                                    "boundary", oracle=False)
    bad = [k for k, v in results.items() if not v["ok"]]
    figure = (f"{len(results)} runs driven into their law's boundary (saturated input, too long a control "
              f"period): {len(results) - len(bad)} stopped with status boundary (engine runs at the oracle's step), "
              f"log finished with the boundary event and run record")
    return _result("boundary", not bad, figure, cases=results, failures=bad)


KILL_SCENARIO = ("arm-computed-torque", 6.0, [])


def _reference_log(workdir: Path, name: str, duration: float, sets: list[str]):
    from el_harness.sim import runner
    from el_harness.log import read_log

    ref_dir = Path(workdir) / "reference"
    r = runner.run(_scenario(name, sets, duration), "engine", out_dir=ref_dir)
    return read_log(r.log)


def _is_prefix(data, ref) -> tuple[bool, dict[str, int]]:
    """Every channel of ``data`` is the first rows of ``ref``'s, bit for bit."""
    lengths = {}
    for topic, arrays in data.channels.items():
        if topic not in ref.channels:
            return False, lengths
        n = arrays["t"].shape[0]
        lengths[topic] = n
        for f, a in arrays.items():
            b = ref.channels[topic][f][:n]
            if a.shape != b.shape or a.tobytes() != b.tobytes():
                return False, lengths
    return True, lengths


def row_sigkill(workdir: Path, trials: int = 50, seed: int = 0) -> dict:
    """SIGKILL the real runner (a child printing its progress) at random sim times and random
    wall-clock delays; recover the .partial; the result must read back and be a bit-exact prefix
    of a complete run of the same scenario, with at most a flush window plus blocks lost."""
    from el_harness.log import runlog
    from el_harness.sim import runner
    from el_harness.log import read_log, recover

    workdir = Path(workdir) / "sigkill"
    name, duration, sets = KILL_SCENARIO
    ref = _reference_log(workdir, name, duration, sets)
    # The documented bound (runlog.ThreadedSink): a flush window plus the block being encoded and
    # the one queued, plus one log row (1 ms at 1 kHz): the last row on disk is one row period
    # before the window boundary.
    row = 1.0 / _scenario(name, sets, duration).log_rate_hz
    budget_doc = runlog.FLUSH_INTERVAL + 2 * runner.BLOCK_SECONDS + row
    budget_brief = runlog.FLUSH_INTERVAL + runner.BLOCK_SECONDS + row  # the issue's "0.5 s + one block"
    rng = random.Random(seed)
    results, failures = [], []
    t0 = time.perf_counter()
    for i in range(trials):
        out = workdir / f"trial-{i}"
        out.mkdir(parents=True, exist_ok=True)
        target = rng.uniform(0.02, duration * 0.9)
        delay = rng.uniform(0.0, 0.03)
        child = rl.progress_child(name, out, duration, sets)
        try:
            t_seen = rl.read_progress(child, target, time.monotonic() + 120)
            time.sleep(delay)
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=60)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
            child.stdout.close()
            child.stderr.close()
        rec = {"trial": i, "target": target, "t_seen": t_seen, "returncode": child.returncode}
        partials = list(out.glob("*.mcap.partial"))
        finished = list(out.glob("*.mcap"))
        rec["files"] = [p.name for p in partials + finished]
        ok = child.returncode == -signal.SIGKILL and len(partials) == 1 and not finished and t_seen >= 0
        if ok:
            salvaged = out / "salvaged.mcap"
            try:
                kept = recover(partials[0], salvaged).kept
                data = read_log(salvaged)
            except Exception as e:  # noqa: BLE001
                rec["error"] = f"{type(e).__name__}: {e}"
                ok = False
            else:
                prefix, lengths = _is_prefix(data, ref)
                # Channel records travel in the first chunk: a kill inside the first flush window
                # leaves metadata and attachments but no channel (nothing of the run, t_last 0).
                t_last = min((float(a["t"][-1]) if a["t"].size else 0.0 for a in data.channels.values()),
                             default=0.0)
                rec.update(prefix=prefix, lengths=lengths, t_last=t_last, lost=t_seen - t_last,
                           run_record="run" in data.metadata,
                           metadata_same=all(data.metadata.get(k) == ref.metadata[k] for k in ("scenario", "versions")),
                           attachments_same=data.attachments == ref.attachments, kept=kept)
                # The scenario and versions records and both MJCF attachments are written before
                # the first step, so every salvaged log says what it was. A run record is on disk
                # only if the kill came while closing: then it must describe what was salvaged
                # (every row of the run, its message counts).
                complete = lengths == {t: ref.message_counts[t] for t in lengths} and bool(lengths)
                claims_ok = (not rec["run_record"]) or (
                    complete and data.metadata["run"]["message_counts"] == data.message_counts)
                rec["killed_while_closing"] = rec["run_record"]
                ok = (prefix and claims_ok and rec["metadata_same"] and rec["attachments_same"]
                      and rec["lost"] <= budget_doc + 1e-9)
        rec["ok"] = ok
        results.append(rec)
        if not ok:
            failures.append(rec)
        shutil.rmtree(out, ignore_errors=True)
    losses = [r["lost"] for r in results if "lost" in r]
    closing = sum(bool(r.get("killed_while_closing")) for r in results)
    worst = max(losses, default=math.nan)
    over_brief = sum(x > budget_brief + 1e-9 for x in losses)
    figure = (f"{trials} SIGKILLs at random points of a {duration:g} s run: {trials - len(failures)} recovered to a "
              f"valid, bit-exact prefix of the same run (scenario, versions and MJCF included); "
              f"sim time lost behind the last reported progress: median {np.median(losses) if losses else math.nan:.3f} s, "
              f"max {worst:.3f} s (bound {budget_doc:g} s = flush 0.5 s + 2 blocks of 0.05 s + one 1 ms row; "
              f"{over_brief} trials over 0.5 s + 1 block + 1 row; {closing} killed while closing: run record "
              f"present and exact) "
              f"({time.perf_counter() - t0:.0f} s)")
    return _result("sigkill", not failures, figure, trials=results, failures=failures, worst_loss=worst,
                   over_one_block=over_brief)


def row_signals(workdir: Path, trials: int = 3, seed: int = 0) -> dict:
    """SIGINT and SIGTERM to ``harness run`` at random points (after the log exists): exit 130 or
    143 (el_harness.signals.EXIT_CODES),
    finished log (read_log), run record status interrupted naming the signal, t_end consistent
    with the last logged row; a signal during start-up leaves no log claiming anything and exits
    130 / 143 (or dies of it, or, before any harness code ran, Python's own exit 1)."""
    from el_harness.log import read_log
    from el_harness.signals import EXIT_CODES

    workdir = Path(workdir) / "signals"
    rng = random.Random(seed)
    results, failures = [], []
    plan = [(s, "running") for _ in range(trials) for s in (signal.SIGINT, signal.SIGTERM)]
    plan += [(signal.SIGINT, "start-up"), (signal.SIGTERM, "start-up")]
    for i, (sig, when) in enumerate(plan):
        out = workdir / f"trial-{i}"
        out.mkdir(parents=True, exist_ok=True)
        proc = subprocess.Popen([*rl.HARNESS, "run", "arm-computed-torque", "--duration", "60", "--out", str(out)],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "MUJOCO_GL": "disable"})
        if when == "running":
            partial = rl.wait_for_partial(out, 120)
            time.sleep(rng.uniform(0.05, 1.5))
        else:
            partial = None
            time.sleep(rng.uniform(0.05, 0.3))
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=120)
        rec = {"signal": sig.name, "when": when, "exit": proc.returncode, "stderr": stderr.strip()[-300:]}
        logs = list(out.glob("*.mcap"))
        partials = list(out.glob("*.partial"))
        if when == "running":
            ok = (partial is not None and proc.returncode == EXIT_CODES[sig.name] and len(logs) == 1
                  and not partials)
            if ok:
                data = read_log(logs[0])
                run = data.metadata["run"]
                t = data.channels["/state"]["t"]
                rec.update(status=run["status"], message=run["message"], t_end=run["t_end"],
                           last_t=float(t[-1]) if t.size else None)
                # rows are logged every 1 ms of sim time (1 kHz); the last one is within 1 ms of t_end
                ok = (run["status"] == "interrupted" and sig.name in run["message"] and t.size > 0
                      and 0 <= run["t_end"] - float(t[-1]) <= 1e-3 + 1e-9
                      and [e["name"] for e in data.events][-2:] == ["interrupted", "end"])
        else:
            claims = rl.log_claims(out)
            rec["logs"] = claims
            # Before the interpreter has run any harness code (site, runpy) a SIGINT ends it with
            # Python's own KeyboardInterrupt traceback and exit 1: no frame of the harness in it.
            before_harness = (sig == signal.SIGINT and proc.returncode == 1
                              and stderr.rstrip().endswith("KeyboardInterrupt") and "harness" not in stderr)
            ok = ((proc.returncode in (EXIT_CODES[sig.name], -sig) or before_harness)
                  and not any(c["status"] == "completed" for c in claims))
        rec["ok"] = ok
        results.append(rec)
        if not ok:
            failures.append(rec)
        shutil.rmtree(out, ignore_errors=True)
    n_run = sum(r["when"] == "running" for r in results)
    figure = (f"{n_run} SIGINT/SIGTERM mid-run: {n_run - sum(f['when'] == 'running' for f in failures)} exited 130 / 143 with "
              f"a finished log, run record status interrupted naming the signal, last row within 1 ms of t_end; "
              f"{len(results) - n_run} during start-up: no log claiming success")
    return _result("signals", not failures, figure, trials=results, failures=failures)


@contextlib.contextmanager
def tiny_tmpfs(path: Path, size: str = "1m"):
    """A ``size`` tmpfs mounted at ``path`` (root only); yields False where mounting is not allowed."""
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True).returncode == 0
    try:
        yield done
    finally:
        if done:
            subprocess.run(["umount", "-l", str(path)], check=False, capture_output=True)


def row_disk_full(workdir: Path) -> dict:
    """(1) ``harness run`` logging onto a 1 MB tmpfs: one-line LogError (ENOSPC), exit 2, the
    .partial stays and recover() gives a bit-exact prefix of the run. (2) The log's file being
    /dev/full: runner.run raises LogError before the first step."""
    from el_harness.sim import runner
    from el_harness.errors import LogError
    from el_harness.log import read_log, recover

    workdir = Path(workdir) / "disk-full"
    details, ok = {}, True
    name, duration, sets = "arm-computed-torque", 5.0, []
    mnt = workdir / "tiny"
    with tiny_tmpfs(mnt) as mounted:
        details["tmpfs"] = mounted
        if mounted:
            proc = rl.cli("run", name, "--duration", str(duration), "--out", str(mnt), timeout=300)
            partials = list(mnt.glob("*.partial"))
            # A loop compiled during the run says so on its own line first (el_harness._compiling).
            err = "\n".join(ln for ln in proc.stderr.strip().splitlines() if not ln.startswith("harness: compiling "))
            details.update(exit=proc.returncode, stderr=err, partials=[p.name for p in partials],
                           finished=[p.name for p in mnt.glob("*.mcap")])
            ok = (proc.returncode == 2 and len(err.splitlines()) == 1 and "No space left on device" in err
                  and err.startswith("harness: error:") and len(partials) == 1 and not details["finished"])
            if partials:
                salvaged = workdir / "salvaged.mcap"
                kept = recover(partials[0], salvaged).kept
                data = read_log(salvaged)
                ref = _reference_log(workdir, name, duration, sets)
                prefix, lengths = _is_prefix(data, ref)
                details.update(salvaged=kept, prefix=prefix, salvaged_t=float(data.channels["/state"]["t"][-1])
                               if lengths.get("/state") else None)
                ok &= prefix and lengths.get("/state", 0) > 0
    # /dev/full as the log file: the writer's first drain fails.
    log = workdir / "full.mcap"
    log.parent.mkdir(parents=True, exist_ok=True)
    Path(str(log) + ".partial").unlink(missing_ok=True)
    Path(str(log) + ".partial").symlink_to("/dev/full")
    with _no_step_probe() as calls:
        try:
            runner.run(_scenario(name, sets, 0.5), "engine", log_file=log)
            details["dev_full"] = "no error"
            ok = False
        except LogError as e:
            details["dev_full"] = str(e)
            ok &= "No space left on device" in str(e) and rl.one_line(str(e)) and not calls
    figure = ((f"1 MB tmpfs: exit {details.get('exit')}, one line '{details.get('stderr', '')[:90]}...', the .partial "
               f"salvaged to a bit-exact prefix ({details.get('salvaged', {}).get('/state', 0)} /state rows, up to "
               f"t = {details.get('salvaged_t')} s); " if mounted else "tmpfs: SKIPPED (mount not permitted); ")
              + f"log on /dev/full: LogError before any step")
    return _result("disk-full", ok, figure, skipped_tmpfs=not mounted, **details)


def small_run_log(workdir: Path, duration: float = 0.05) -> Path:
    from el_harness.sim import runner

    sc = _scenario("arm-nfctsm-disturbed", [], duration)
    return Path(runner.run(sc, "engine", out_dir=Path(workdir) / "small").log)


def row_log_fuzz(workdir: Path, n: int = 10_000, seed: int = 0) -> dict:
    workdir = Path(workdir) / "log-fuzz"
    workdir.mkdir(parents=True, exist_ok=True)
    log = small_run_log(workdir)
    res = rl.fuzz_log(log, n, seed, workdir)
    c = res["counts"]
    ok = c["silent"] == 0 and c["bad_error"] == 0 and c["summary_bad_error"] == 0 and c["raised"] + c["identical"] == n
    figure = (f"{n} damaged copies of a {res['file_bytes'] / 1e3:.0f} kB run log (bit flips, random bytes, "
              f"truncation, deletions, insertions; seed {seed}): {c['raised']} LogError (one line, file named), "
              f"{c['identical']} read back exactly equal, {c['silent']} silent short or wrong reads, "
              f"{c['bad_error']} other exceptions; read_summary: {c['summary_bad_error']} non-LogError "
              f"({res['seconds']:.0f} s)")
    return _result("log-fuzz", ok, figure, **res)


# --- determinism ------------------------------------------------------------------------------

DETERMINISM_CASES = [
    ("arm-nfctsm-disturbed", "engine", [], 0.3),
    ("arm-computed-torque", "engine", ["disturbance.kind='noise'", "disturbance.amplitude=[1.0, 2.0]",
                                       "disturbance.seed=7", "disturbance.sensor_noise.q_std=1e-3",
                                       "disturbance.sensor_noise.seed=3"], 1.0),
    ("car-funnel-blr2018-disturbed", "engine", [], 1.0),
    ("car-nfctsm-disturbed", "analytic", [], 0.5),
    ("arm-funnel-hackl2013-disturbed", "engine-ode", [], 0.2),
]


def row_determinism(workdir: Path, cases=None, cross_process: int = 1) -> dict:
    """Each case run twice in this process (and ``cross_process`` cases once more through the
    CLI in a subprocess): every logged array bit-identical. Negative control: changing the
    noise seed must change the arrays (so the comparison can fail)."""
    from el_harness.sim import runner
    from el_harness.log import read_log

    workdir = Path(workdir) / "determinism"
    cases = DETERMINISM_CASES if cases is None else cases
    results, failures = [], []
    for i, (name, backend, sets, dur) in enumerate(cases):
        logs = []
        for k in range(2):
            r = runner.run(_scenario(name, sets, dur), backend, out_dir=workdir / f"{i}-{k}")
            logs.append(read_log(r.log))
        identical = all(logs[0].channels[t][f].tobytes() == logs[1].channels[t][f].tobytes()
                        for t in logs[0].channels for f in logs[0].channels[t])
        rec = {"case": f"{name} on {backend}", "in_process_identical": identical,
               "rows": logs[0].message_counts.get("/state")}
        ok = identical and logs[0].channels.keys() == logs[1].channels.keys()
        if i < cross_process:
            out = workdir / f"{i}-cli"
            proc = rl.cli("run", name, "--backend", backend, "--duration", repr(dur), "--out", str(out),
                          *[a for s in sets for a in ("--set", s)], timeout=300)
            other = read_log(next(out.glob("*.mcap")))
            rec["cross_process_identical"] = proc.returncode in (0, 1) and all(
                logs[0].channels[t][f].tobytes() == other.channels[t][f].tobytes()
                for t in logs[0].channels for f in logs[0].channels[t])
            ok &= rec["cross_process_identical"]
        rec["ok"] = ok
        results.append(rec)
        if not ok:
            failures.append(rec)
    # negative control: a different noise seed must show up in the comparison
    a = runner.run(_scenario("arm-computed-torque", ["disturbance.kind='noise'", "disturbance.amplitude=1.0",
                                                     "disturbance.seed=7"], 0.2), "engine", out_dir=workdir / "neg")
    b = runner.run(_scenario("arm-computed-torque", ["disturbance.kind='noise'", "disturbance.amplitude=1.0",
                                                     "disturbance.seed=8"], 0.2), "engine", out_dir=workdir / "neg")
    control_differs = read_log(a.log).channels["/state"]["q"].tobytes() != read_log(b.log).channels["/state"]["q"].tobytes()
    n_cross = sum("cross_process_identical" in r for r in results)
    figure = (f"{len(results)} scenario/backend pairs (seeded noise, sensor noise, mismatch; engine, engine-ode, "
              f"analytic) run twice: {sum(r['in_process_identical'] for r in results)} bit-identical in every logged "
              f"array, {sum(r.get('cross_process_identical', False) for r in results)}/{n_cross} also against a run "
              f"in another process; control (noise seed 7 vs 8) {'differs' if control_differs else 'DOES NOT differ'}")
    return _result("determinism", not failures and control_differs, figure, cases=results, failures=failures,
                   control_differs=control_differs)


def reencode(src: Path, dst: Path, *, versions: dict | None = None, pad: bytes | None = None) -> Path:
    """A copy of run log ``src`` written anew with RunLogWriter: same channels, data, events,
    metadata and attachments, except ``versions`` entries replaced (and a ``pad`` attachment)."""
    from el_harness.log.format import LEVELS
    from el_harness.log import RunLogWriter, read_log

    data = read_log(src)
    names = {v: k for k, v in LEVELS.items()}
    with RunLogWriter(dst) as w:
        for topic, fields in data.fields.items():
            w.add_channel(topic, fields)
        for topic, arrays in data.channels.items():
            a = dict(arrays)
            w.write(topic, a.pop("t"), **a)
        for ev in data.events:
            w.event(ev["t"], names[ev["level"]], ev["name"], ev["message"])
        for name, record in data.metadata.items():
            if name == "versions" and versions:
                record = {**record, **versions}
            w.metadata(name, record)
        for name, blob in data.attachments.items():
            w.attachment(name, "application/xml", blob)
        if pad:
            w.attachment("pad.bin", "application/octet-stream", pad)
    return dst


def row_versions(workdir: Path) -> dict:
    """A real log re-encoded with ``versions`` claiming MuJoCo 3.2.0 and numpy 1.26.4: ``harness
    replay LOG --verify`` must print "recorded with other versions" naming both, and still pass
    (bit-identical here). Control: the original log's verify does not print it."""
    from el_harness.sim import runner

    workdir = Path(workdir) / "versions"
    r = runner.run(_scenario("arm-computed-torque-disturbed", [], 0.2), "engine", out_dir=workdir / "run")
    fake = reencode(Path(r.log), workdir / "other-versions.mcap", versions={"mujoco": "3.2.0", "numpy": "1.26.4"})
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        from el_harness import cli

        code = cli.main(["replay", str(fake), "--verify"])
    text = out.getvalue()
    out0 = io.StringIO()
    with contextlib.redirect_stdout(out0), contextlib.redirect_stderr(io.StringIO()):
        code0 = cli.main(["replay", str(r.log), "--verify"])
    line = next((ln.strip() for ln in text.splitlines() if "recorded with other versions" in ln), "")
    import mujoco

    ok = (code == 0 and "mujoco 3.2.0 (now " + mujoco.__version__ + ")" in line and "numpy 1.26.4" in line
          and "verify: PASS" in text and code0 == 0 and "recorded with other versions" not in out0.getvalue()
          and "bit-identical: True" in out0.getvalue())
    figure = f"re-encoded log claiming other versions: replay --verify printed '{line}' (exit {code}); the original: no such line, bit-identical"
    return _result("versions", ok, figure, output=text, control_output=out0.getvalue())


# --- load -------------------------------------------------------------------------------------

MEMORY_CHILD = r"""
import gc, json, sys, time
sys.path.insert(0, sys.argv[1])
import reliability_lib as rl
from el_harness.sim import runner, scenario
name, steps, log_on, out = sys.argv[2], int(sys.argv[3]), sys.argv[4] == "1", sys.argv[5]
sets = [] if log_on else ["logging.enabled=false", "logging.rate_hz=10"]
base = scenario.load(name, sets, None)
warm = scenario.load(name, sets, 2000 * base.timestep)
runner.run(warm, "engine", out_dir=out)   # imports, numba caches, first allocations
gc.collect()
before = rl.proc_status()
rl.reset_peak_rss()
sc = scenario.load(name, sets, steps * base.timestep)
t0 = time.perf_counter()
r = runner.run(sc, "engine", out_dir=out)
wall = time.perf_counter() - t0
records_mb = r.records.nbytes / 1e6
gc.collect()
after = rl.proc_status()
import ctypes
ctypes.CDLL("libc.so.6").malloc_trim(0)  # freed memory glibc kept (fragmentation, thread arenas)
trimmed = rl.proc_status()
print(json.dumps({"steps": r.steps, "status": r.status, "wall": wall, "before_kb": before, "after_kb": after,
                  "trimmed_kb": trimmed, "records_mb": records_mb, "log": r.log}))
"""


def row_memory(workdir: Path, steps: int = 1_000_000, name: str = "arm-nfctsm") -> dict:
    """A ``steps``-step engine run in a fresh process, RSS before (after a warm-up run) and
    after, and the peak (VmHWM reset before the run): logging off (10 Hz rows in memory) and on
    (1 kHz rows + MCAP). Also RSS after ``malloc_trim``: with logging on most of the growth is
    freed memory glibc keeps (tracemalloc sees ~0 bytes retained; repeated runs do not add up,
    see many-runs)."""
    workdir = Path(workdir) / "memory"
    results = {}
    for log_on in (False, True):
        out = workdir / ("on" if log_on else "off")
        out.mkdir(parents=True, exist_ok=True)
        proc = subprocess.run([rl.PYTHON, "-c", MEMORY_CHILD, str(HERE), name, str(steps), "1" if log_on else "0",
                               str(out)], cwd=ROOT, capture_output=True, text=True, timeout=1200,
                              env={**os.environ, "MUJOCO_GL": "disable"})
        if proc.returncode != 0:
            results["on" if log_on else "off"] = {"error": proc.stderr[-2000:]}
            continue
        m = json.loads(proc.stdout.strip().splitlines()[-1])
        m["growth_mb"] = (m["after_kb"]["VmRSS"] - m["before_kb"]["VmRSS"]) / 1024
        m["peak_growth_mb"] = (m["after_kb"]["VmHWM"] - m["before_kb"]["VmRSS"]) / 1024
        m["trimmed_growth_mb"] = (m["trimmed_kb"]["VmRSS"] - m["before_kb"]["VmRSS"]) / 1024
        results["on" if log_on else "off"] = m
        shutil.rmtree(out, ignore_errors=True)
    # 10 MB: the issue's target; rows held in memory at the log rate count against it.
    ok = all("error" not in m and m["status"] == "completed" and m["steps"] == steps and m["growth_mb"] < 10
             and m["peak_growth_mb"] < 10 for m in results.values())

    def fig(m):
        if "error" in m:
            return "ERROR"
        return (f"RSS {m['growth_mb']:+.1f} MB (peak {m['peak_growth_mb']:+.1f} MB; {m['records_mb']:.1f} MB of it the "
                f"rows RunResult keeps; {m['trimmed_growth_mb']:+.1f} MB once malloc_trim returns what glibc kept), "
                f"{m['wall']:.1f} s")
    figure = (f"{steps:.0e}-step engine run ({name}): logging off: {fig(results.get('off', {'error': 1}))}; "
              f"logging on at 1 kHz: {fig(results.get('on', {'error': 1}))} (target < 10 MB)")
    return _result("memory", ok, figure, **results)


MANY_CHILD = r"""
import gc, json, os, shutil, sys, time
sys.path.insert(0, sys.argv[1])
import reliability_lib as rl
from el_harness.sim import runner, scenario
n, out = int(sys.argv[2]), sys.argv[3]
names = ["arm-computed-torque", "car-funnel-blr2018", "arm-nfctsm", "car-nfctsm-disturbed"]
samples = []
t0 = time.perf_counter()
statuses = {}
for i in range(n):
    sc = scenario.load(names[i % len(names)], [], 0.01)
    r = runner.run(sc, "engine", out_dir=out)
    statuses[r.status] = statuses.get(r.status, 0) + 1
    os.unlink(r.log)
    if i % max(1, n // 20) == 0 or i == n - 1:
        gc.collect()
        samples.append({"run": i + 1, "fds": rl.open_fds(), "rss_kb": rl.proc_status()["VmRSS"],
                        "threads": len(os.listdir("/proc/self/task"))})
print(json.dumps({"samples": samples, "wall": time.perf_counter() - t0, "statuses": statuses}))
"""


def row_many_runs(workdir: Path, n: int = 1000) -> dict:
    """``n`` runs (four scenarios in turn, 10 ms each, logging on) in one fresh process; open
    files, threads and RSS sampled 20 times. Growth is measured from the sample after the
    first 10 % of runs (imports, caches and allocator pools warmed) to the last."""
    workdir = Path(workdir) / "many"
    workdir.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run([rl.PYTHON, "-c", MANY_CHILD, str(HERE), str(n), str(workdir)], cwd=ROOT,
                          capture_output=True, text=True, timeout=3600, env={**os.environ, "MUJOCO_GL": "disable"})
    if proc.returncode != 0:
        return _result("many-runs", False, "ERROR: " + proc.stderr[-500:], stderr=proc.stderr[-3000:])
    m = json.loads(proc.stdout.strip().splitlines()[-1])
    s = m["samples"]
    base = next(x for x in s if x["run"] > n // 10) if n >= 20 else s[0]
    last = s[-1]
    fd_growth = last["fds"] - base["fds"]
    rss_growth = (last["rss_kb"] - base["rss_kb"]) / 1024
    thread_growth = last["threads"] - base["threads"]
    leftovers = list(workdir.glob("*"))
    # 5 MB over the measured runs: allocator noise between samples here is ~1-2 MB; a leak of
    # one model or log buffer per run (>= 50 kB) over 900 runs would be >= 45 MB.
    limit = 5.0
    ok = fd_growth <= 0 and thread_growth <= 0 and rss_growth < limit and not leftovers
    figure = (f"{n} runs in one process ({m['wall']:.0f} s): open files {base['fds']} -> {last['fds']} "
              f"({fd_growth:+d}), threads {base['threads']} -> {last['threads']}, RSS {base['rss_kb'] / 1024:.0f} -> "
              f"{last['rss_kb'] / 1024:.0f} MB ({rss_growth:+.1f} MB from run {base['run']} to {last['run']}; limit "
              f"{limit:g} MB)")
    return _result("many-runs", ok, figure, samples=s, statuses=m["statuses"], fd_growth=fd_growth,
                   rss_growth_mb=rss_growth)


def build_big_log(workdir: Path, size_mb: float) -> tuple[Path, float]:
    """A real engine run logged at the step rate (10 kHz, arm-computed-torque) long enough for
    the log to reach ``size_mb`` (3.5 MB per sim second measured here). Returns (path, build s)."""
    from el_harness.sim import runner

    t0 = time.perf_counter()
    seconds = max(0.5, size_mb / 3.5)
    sc = _scenario("arm-computed-torque", ["logging.rate_hz=10000"], seconds)
    r = runner.run(sc, "engine", out_dir=Path(workdir))
    return Path(r.log), time.perf_counter() - t0


def _drop_caches() -> bool:
    try:
        os.sync()
        Path("/proc/sys/vm/drop_caches").write_text("3")
        return True
    except OSError:
        return False


def row_big_log(workdir: Path, size_mb: float = 1024, repeats: int = 3) -> dict:
    """``harness replay LOG`` (the summary path: ``el_harness.replay.summary``) on a ``size_mb`` log:
    the summary call in this process, and the whole command in a fresh process (interpreter start
    and imports included), with the page cache warm and, where allowed, dropped first."""
    from el_harness import replay

    workdir = Path(workdir) / "big-log"
    workdir.mkdir(parents=True, exist_ok=True)
    path, build = build_big_log(workdir, size_mb)
    size = path.stat().st_size
    calls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        s = replay.summary(path)
        calls.append(time.perf_counter() - t0)
    cli_warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        proc = rl.cli("replay", str(path), timeout=120)
        cli_warm.append(time.perf_counter() - t0)
    cold = None
    if _drop_caches():
        t0 = time.perf_counter()
        proc_cold = rl.cli("replay", str(path), timeout=120)
        cold = time.perf_counter() - t0
        ok_cold = proc_cold.returncode == 0
    else:
        ok_cold = True
    ok = (s["status"] == "completed" and s["channels"]["/state"] > 0 and proc.returncode == 0
          and "completed" in proc.stdout and min(cli_warm) < 1.0 and ok_cold and size >= size_mb * 1e6 * 0.95)
    chunks = None
    from el_harness.log import read_summary

    chunks = read_summary(path)["chunk_count"]
    figure = (f"{size / 1e9:.2f} GB log ({s['channels']['/state']} rows x {len(s['channels'])} channels, {chunks} chunks; "
              f"built in {build:.0f} s by a {s['t_end']:.0f} s engine run at 10 kHz): summary call "
              f"{min(calls) * 1e3:.1f} ms; 'harness replay LOG' in a fresh process {min(cli_warm):.2f} s (best of "
              f"{repeats}, page cache warm)" + (f", {cold:.2f} s with the page cache dropped" if cold is not None else "")
              + " (target < 1 s)")
    result = _result("big-log", ok, figure, size=size, summary_call_s=calls, cli_s=cli_warm, cli_cold_s=cold,
                     chunks=chunks, build_s=build)
    path.unlink()
    return result


# --- the command ------------------------------------------------------------------------------

ROWS = {
    "mjcf": lambda w, q: row_mjcf(w, 200 if q else 2500),
    "mjcf-wrong": lambda w, q: row_mjcf_wrong(w),
    "scenarios": lambda w, q: row_scenarios(w, 300 if q else 5000),
    "cli-rejections": lambda w, q: row_cli_rejections(w, 3 if q else 8),
    "params": lambda w, q: row_params(100 if q else 2000),
    "sweeps": lambda w, q: row_sweeps(w, 100 if q else 1000),
    "divergence": lambda w, q: row_divergence(w),
    "warning": lambda w, q: row_warning(w),
    "boundary": lambda w, q: row_boundary(w),
    "sigkill": lambda w, q: row_sigkill(w, 5 if q else 50),
    "signals": lambda w, q: row_signals(w, 1 if q else 5),
    "disk-full": lambda w, q: row_disk_full(w),
    "log-fuzz": lambda w, q: row_log_fuzz(w, 1000 if q else 10_000),
    "determinism": lambda w, q: row_determinism(w, cross_process=1 if q else 3),
    "versions": lambda w, q: row_versions(w),
    "memory": lambda w, q: row_memory(w, 200_000 if q else 1_000_000),
    "many-runs": lambda w, q: row_many_runs(w, 100 if q else 1000),
    "big-log": lambda w, q: row_big_log(w, 50 if q else 1024),
    "bad-files": lambda w, q: bad_io.row_bad_files(w, 100 if q else 1000),
    "bad-outputs": lambda w, q: bad_io.row_bad_outputs(w, 20 if q else 100),
    "bad-metadata": lambda w, q: bad_io.row_bad_metadata(w, 20 if q else 200),
    "recover-outputs": lambda w, q: data_loss.row_recover_outputs(w, 100 if q else 1000),
    "salvage-holes": lambda w, q: data_loss.row_salvage_holes(w, 50 if q else 500),
    "verify-tamper": lambda w, q: data_loss.row_verify_tamper(w, 2 if q else 10),
    "horizons": lambda w, q: data_loss.row_horizons(w, 100 if q else 1000),
    "max-period-horizon": lambda w, q: data_loss.row_max_period_horizon(w, 10 if q else 100),
    "sweep-tables": lambda w, q: sweep_rows.row_sweep_tables(w, 60 if q else 1000),
    "sweep-resume": lambda w, q: sweep_rows.row_sweep_resume(w, 5 if q else 100),
    "sweep-signals": lambda w, q: sweep_rows.row_sweep_signals(w, 4 if q else 40),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default="all", help=f"comma-separated subset of: {', '.join(ROWS)}")
    ap.add_argument("--out", default=None, help="keep work files and results.json here (default: a temp dir)")
    ap.add_argument("--quick", action="store_true", help="small samples (minutes instead of ~20 min)")
    args = ap.parse_args(argv)
    rows = list(ROWS) if args.rows == "all" else args.rows.split(",")
    unknown = [r for r in rows if r not in ROWS]
    if unknown:
        ap.error(f"unknown rows {unknown}")
    try:  # MuJoCo's and dm_control's warnings on the bad inputs are expected here, not news
        from absl import logging as absl_logging

        absl_logging.set_verbosity(absl_logging.ERROR)
    except ImportError:
        pass
    tmp = None
    if args.out:
        work = Path(args.out)
        work.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.mkdtemp(prefix="reliability-")
        work = Path(tmp)
    os.environ["HARNESS_LOG_DIR"] = str(work / "logs")
    print(f"reliability campaigns ({'quick' if args.quick else 'full'}), {time.strftime('%Y-%m-%d %H:%M')}, "
          f"{os.cpu_count()} CPUs; work files in {work}", flush=True)
    results = []
    t_all = time.perf_counter()
    for row in rows:
        t0 = time.perf_counter()
        try:
            res = ROWS[row](work, args.quick)
        except Exception as e:  # noqa: BLE001 - a campaign that cannot run is a failed row
            import traceback

            res = _result(row, False, f"ERROR {type(e).__name__}: {e}", traceback=traceback.format_exc())
        res["wall_s"] = time.perf_counter() - t0
        results.append(res)
        print(f"[{'ok' if res['ok'] else 'FAIL'}] {row} ({res['wall_s']:.0f} s): {res['figure']}", flush=True)
        for f in (res.get("failures") or [])[:5]:
            print(f"      failure: {json.dumps(f, default=str)[:400]}", flush=True)
    (work / "results.json").write_text(json.dumps(results, indent=1, default=str))
    failed = [r["row"] for r in results if not r["ok"]]
    keep = not tmp or failed
    print(f"{len(results) - len(failed)}/{len(results)} rows ok in {time.perf_counter() - t_all:.0f} s"
          + (f"; failed: {', '.join(failed)}" if failed else "")
          + (f"; results in {work / 'results.json'}" if keep else "; work files removed (--out DIR keeps them)"))
    if not keep:
        shutil.rmtree(tmp, ignore_errors=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
