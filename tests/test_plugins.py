"""A plant and a law from the user's own code, without editing the package (issue #15's
"done when"): a project folder with its own ``models`` and ``controllers`` packages, a plant in
a ``.py`` file beside its scenario and a law in an importable package, through validate, a run
on each backend, ``replay --verify`` and a small sweep. Neither is one of ``examples/``."""

import json
import os
import re
import subprocess
import sys
import textwrap

import pytest

SLIDER_XML = """
<mujoco model="slider">
  <option timestep="1e-3" integrator="RK4" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="cart">
      <joint name="x" type="slide" axis="0.6 0 0.8" damping="0.3" stiffness="2.0"/>
      <geom type="box" size="0.1 0.05 0.05" contype="0" conaffinity="0"/>
      <inertial pos="0 0 0" mass="1.7" diaginertia="1e-3 1e-3 1e-3"/>
    </body>
  </worldbody>
  <actuator><motor name="f" joint="x" gear="1"/></actuator>
</mujoco>
"""

SLIDER_PY = '''
"""A cart on a rail tilted up by asin 0.8, with a spring k and a damper b:
M = m, C = 0, G = 0.8 m g, passive = -k x - b v."""
import dataclasses
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from el_harness.models import base

NAME = "slider"
XML_PATH = Path(__file__).resolve().parent / "slider.xml"
JOINTS = (("x", mujoco.mjtJoint.mjJNT_SLIDE),)
ACTUATED = ("x",)
NV = 1
QPOS0, QVEL0 = (0.0,), (0.0,)
REFERENCE = {"kind": "sinusoid", "amplitude": [0.2], "omega": [2.0], "phase": [0.0], "offset": [0.0]}
NEGATIVE_CONTROL_PARAM = {"mass_matrix": "m", "bias": "g", "passive": "k", "inverse_dynamics": "m"}
C_CONTROL_DESCRIPTION = "C = m v"


@dataclasses.dataclass(frozen=True)
class Params:
    m: float = 1.7
    k: float = 2.0
    b: float = 0.3
    g: float = 9.81

    def as_array(self):
        return np.array([self.m, self.k, self.b, self.g])


@njit(cache=True)
def dynamics_kernel(par, q, qvel, M, c, g, p):
    M[0, 0] = par[0]
    c[0] = 0.0
    g[0] = 0.8 * par[0] * par[3]
    p[0] = -par[1] * q[0] - par[2] * qvel[0]


@njit(cache=True)
def output_kernel(par, q, qvel, y, ydot, f, binv):
    f[0] = (-par[1] * q[0] - par[2] * qvel[0] - 0.8 * par[0] * par[3]) / par[0]
    binv[0, 0] = par[0]
    y[0] = q[0]
    ydot[0] = qvel[0]


def terms(q, qvel, params):
    q, qvel = np.atleast_2d(q), np.atleast_2d(qvel)
    n = q.shape[0]
    return (np.full((n, 1, 1), params.m), np.zeros((n, 1)), np.full((n, 1), 0.8 * params.m * params.g),
            -params.k * q - params.b * qvel)


def M(q, params):
    return np.full((np.atleast_2d(q).shape[0], 1, 1), params.m)


def C(q, qvel, params):
    return np.zeros((np.atleast_2d(q).shape[0], 1, 1))


def C_negative_control(q, qvel, params):
    return params.m * np.atleast_2d(qvel)[:, :, None]


def params_from_model(model):
    dof = base.check_common(model, NAME, JOINTS, ACTUATED)
    return Params(m=float(model.body_mass[1]), k=float(model.jnt_stiffness[0]),
                  b=float(model.dof_damping[dof["x"]]), g=-float(model.opt.gravity[2]))
'''

LAW_PY = '''
"""PD with model feed-forward: u = M(q) ÿ_d + C q̇ + G − passive − K_p e − K_d ė."""
import dataclasses
import os

import numpy as np
from numba import njit

from el_harness.controllers.band import BandParams
from el_harness.controllers.base import no_initial_state, no_state_names, no_state_size
from el_harness.controllers.performance import rho

if os.environ.get("PDFF_MARKER"):  # importing this module leaves a trace: verify must not
    open(os.environ["PDFF_MARKER"], "a").close()

NAME = "pd-feedforward"
USES_DYNAMICS = True


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params(BandParams):
    kp: float = 40.0
    kd: float = 8.0

    def as_array(self, ny):
        return np.array([self.kp, self.kd, *self.band_array()])


state_size, initial_state, state_names = no_state_size, no_initial_state, no_state_names


def signals(ny):
    return {"ff": ny, "band": 1}


def time_params(ny):
    return 2, 6


@njit(cache=True)
def time_terms(par, ny, t):
    r, _ = rho(par[2], par[3], par[4], par[5], t)
    return r, 0.0, 0.0


@njit(cache=True)
def kernel(par, tt, x, ref, nom, z, out):
    ny = x.y.shape[0]
    for i in range(ny):
        ff = nom.c[i] + nom.g[i] - nom.p[i]
        for j in range(ny):
            ff += nom.M[i, j] * ref.yd2[j]
        out.sg[i] = ff
        out.u[i] = ff - par[0] * (x.y[i] - ref.yd[i]) - par[1] * (x.ydot[i] - ref.yd1[i])
    out.sg[ny] = tt[0]
    return 1.0
'''

SCENARIO = """
[model]
name = "slider.py"
[controller]
law = "mylaws.pdff"
rho0 = 0.5
[simulation]
duration = 0.1
"""

# batch_size = 1: runs one by one (the engine loop the runs above compiled), not batched: a
# batch of a new plant and law is one more specialization to compile (~50 s cold here).
SWEEP = """
base = "scenario.toml"
duration = 0.05
batch_size = 1
collect = ["max_abs_error"]
[params]
"controller.kp" = [20.0, 40.0]
"""


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("project")
    for pkg in ("models", "controllers"):  # the user's own packages of these names
        (root / pkg).mkdir()
        (root / pkg / "__init__.py").write_text(f"OWNER = 'the user'\n")
    (root / "mylaws").mkdir()
    (root / "mylaws" / "__init__.py").write_text("")
    (root / "mylaws" / "pdff.py").write_text(textwrap.dedent(LAW_PY))
    (root / "slider.xml").write_text(SLIDER_XML)
    (root / "slider.py").write_text(textwrap.dedent(SLIDER_PY))
    (root / "scenario.toml").write_text(SCENARIO)
    (root / "sweep.toml").write_text(SWEEP)
    return root


def harness(project, *args, pythonpath=True, extra_env=None, cwd=None):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if pythonpath:
        env["PYTHONPATH"] = str(project)
    env.update(extra_env or {})
    return subprocess.run([sys.executable, "-m", "el_harness", *args], cwd=cwd or project, capture_output=True,
                          text=True, env=env, timeout=600)


@pytest.fixture(scope="module")
def runs(project):
    logs = {}
    for backend in ("engine", "engine-ode", "analytic"):
        out = project / "logs" / backend
        proc = harness(project, "run", "scenario.toml", "--backend", backend, "--out", str(out), "--json")
        assert proc.returncode == 0, proc.stderr[-2000:]
        result = json.loads(proc.stdout)
        assert result["status"] == "completed"
        (logs[backend],) = out.glob("*.mcap")
    return logs


def test_validate_checks_the_users_plant_three_ways(project):
    proc = harness(project, "validate", "--model", "slider.py", "--no-accuracy", "--samples", "200")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "[engine-pinocchio]" in proc.stdout and "[twin-pinocchio]" in proc.stdout


def test_validate_runs_the_accuracy_study_on_the_users_plant(project):
    """The study integrates the twin one state at a time; the contract's ``terms`` is over a
    batch (n, nv) and ``DRIFT_QPOS0`` optional: this plant has only the batch form and no
    ``DRIFT_QPOS0`` (the study used to call terms on one unbatched state and read the name)."""
    proc = harness(project, "validate", "--model", "slider.py", "--samples", "200", "--json")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    (result,) = json.loads(proc.stdout)["models"].values()
    acc = result["accuracy"]
    assert acc["orders"]["Euler"]["order"] == pytest.approx(1.0, abs=0.3)
    assert acc["orders"]["RK4"]["order"] == pytest.approx(4.0, abs=0.3)
    assert acc["energy_drift"] == {}  # no DRIFT_QPOS0: no drift runs


def test_a_plant_without_a_c_control_fails_the_skew_check_saying_so(project, tmp_path):
    """``C_negative_control`` is optional in the contract; without it the skew identity has no
    negative control, which fails the check (it cannot show it detects anything), in one line."""
    bare = re.sub(r"\ndef C_negative_control\(.*?\n\n\n", "\n", textwrap.dedent(SLIDER_PY), flags=re.S)
    assert "C_negative_control" not in bare and "def params_from_model" in bare
    (project / "bare_slider.py").write_text(bare.replace('NAME = "', 'NAME = "bare_'))
    proc = harness(project, "validate", "--model", "bare_slider.py", "--no-accuracy", "--samples", "200")
    assert proc.returncode != 0, proc.stdout[-3000:]
    # the twin's skew row (the Pinocchio section's own skew check builds its control itself)
    skew = [line for line in proc.stdout.splitlines() if line.split()[:1] == ["skew"]]
    assert "FAIL" in skew[0] and "defines no C_negative_control" in skew[0], skew
    assert not [line for line in proc.stdout.splitlines() if " FAIL " in line and line.split()[:1] != ["skew"]]
    assert "Traceback" not in proc.stderr


def test_each_backend_runs_and_verifies(project, runs):
    for backend, log in runs.items():
        proc = harness(project, "replay", str(log), "--verify")
        assert proc.returncode == 0, (backend, proc.stdout[-2000:], proc.stderr[-2000:])


def test_the_log_records_references_and_hashes_and_attaches_the_sources(runs):
    from el_harness.log import read_log

    data = read_log(runs["engine"])
    rec = data.metadata["plugins"]
    assert rec["law"]["reference"] == "mylaws.pdff" and rec["law"]["name"] == "pd-feedforward"
    assert rec["plant"]["reference"].endswith("slider.py") and len(rec["plant"]["sources_sha256"]) == 64
    assert {"plugin/plant/slider.py", "plugin/law/__init__.py", "plugin/law/pdff.py"} <= set(data.attachments)


def test_a_small_sweep(project):
    proc = harness(project, "sweep", "sweep.toml", "--out", str(project / "sweep"), "--workers", "1", "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [json.loads(line) for line in (project / "sweep" / "results.jsonl").read_text().splitlines()]
    assert [r["status"] for r in rows] == ["completed", "completed"]


def test_verify_without_the_plugin_is_one_line_and_runs_nothing(project, runs, tmp_path):
    marker = tmp_path / "imported"
    elsewhere = tmp_path / "elsewhere"  # not the project: python -m puts the working folder on the path
    elsewhere.mkdir()
    proc = harness(project, "replay", str(runs["engine"]), "--verify", pythonpath=False,
                   extra_env={"PDFF_MARKER": str(marker)}, cwd=elsewhere)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "not importable here" in proc.stderr and "mylaws.pdff" in proc.stderr
    assert not marker.exists()  # the attached source, which would leave it, never ran


def test_verify_after_the_plugin_changed_is_one_line(project, runs, tmp_path):
    law = project / "mylaws" / "pdff.py"
    text = law.read_text()
    marker = tmp_path / "imported"
    try:
        law.write_text(text + "\n# edited\n")
        proc = harness(project, "replay", str(runs["engine"]), "--verify", extra_env={"PDFF_MARKER": str(marker)})
    finally:
        law.write_text(text)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "has changed since the log was written" in proc.stderr
    assert not marker.exists()  # checked before importing


def test_a_plugin_that_breaks_the_contract_is_one_line(project):
    (project / "broken.py").write_text("NAME = 'broken'\n")
    proc = harness(project, "run", "scenario.toml", "--set", 'controller.law="broken.py"')
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "lacks Params" in proc.stderr


def test_an_installed_entry_point_is_found_by_its_name(project, tmp_path):
    """A package that declares [project.entry-points."el_harness.laws"] (here its installed
    metadata, written by hand) is found by name, recorded by its reference."""
    site = tmp_path / "site"
    (site / "eplaw-0.1.dist-info").mkdir(parents=True)
    (site / "eplaw-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: eplaw\nVersion: 0.1\n")
    (site / "eplaw-0.1.dist-info" / "entry_points.txt").write_text("[el_harness.laws]\nmy-ep-law = ep_law\n")
    (site / "ep_law.py").write_text(textwrap.dedent(LAW_PY).replace('NAME = "pd-feedforward"', 'NAME = "my-ep-law"'))
    script = ("from el_harness import controllers\n"
              "law = controllers.get('my-ep-law')\n"
              "print(law.NAME, controllers.reference(law), 'my-ep-law' in controllers.known())\n")
    env = {**os.environ, "PYTHONPATH": str(site)}
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, env=env,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["my-ep-law", "ep_law", "True"]


def test_on_dask_a_plugin_the_workers_cannot_import_is_a_one_line_row(project, tmp_path):
    """The client imports the law (PYTHONPATH has the project); the cluster's workers, started
    without it, cannot: each run's row says so in one line, every run has its row, and the
    sweep exits 1 (an error row is a run that produced no result)."""
    distributed = pytest.importorskip("dask.distributed", reason='dask is not installed (pip install ".[cluster]")')
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    with distributed.LocalCluster(n_workers=1, processes=True, threads_per_worker=1, dashboard_address=None,
                                  env=env) as cluster:
        proc = harness(project, "sweep", "sweep.toml", "--out", str(tmp_path / "dask"), "--scheduler",
                       cluster.scheduler_address, "--json")
    assert proc.returncode == 1, proc.stderr[-2000:]
    rows = [json.loads(line) for line in (tmp_path / "dask" / "results.jsonl").read_text().splitlines()]
    assert [r["status"] for r in rows] == ["error", "error"]
    for r in rows:
        assert "\n" not in r["message"] and "'mylaws.pdff' cannot be imported" in r["message"]
        assert "on Dask, on every worker" in r["message"]
