"""A pure-Python law (``PYTHON = True``, controllers/contract.py) runs on every backend from
the compiled loops, and gives what the same law compiled with numba gives.

The law here is a class instance whose kernel is a bound method keeping Python state and
reading its gains from a dict (nothing numba compiles), PD with model feed-forward on the
two-link arm (so it reads the nominal model's M, C q̇, G and passive terms). Its numba twin
does the same arithmetic in the same order: every logged value must be bit-identical. Runs
go through the CLI and the public API only (``el_harness.sim.load``/``run``), and the crossing
itself through the dispatch entry points (``controllers.kernels``), never the loops' own
argument lists.
"""

import itertools
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from el_harness.replay import VOLATILE_METRICS

from el_harness import controllers
from el_harness.controllers import contract, kernels
from el_harness.controllers.contract import LawError, LawOut, Measured, Nominal, Reference

BACKENDS = ("engine", "engine-ode", "analytic")

COMMON = '''
import dataclasses
import math

import numpy as np

from el_harness.controllers.band import BandParams
from el_harness.controllers.base import no_initial_state, no_state_names, no_state_size
from el_harness.controllers.performance import rho


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params(BandParams):
    kp: float = 40.0
    kd: float = 8.0
    fail_at: float = math.inf
    """The Python law raises ValueError from its kernel once t reaches this (negative control)."""

    def as_array(self, ny):
        return np.array([self.kp, self.kd, *self.band_array(), self.fail_at])
'''

PYLAW = COMMON + '''
import os

# each call's K_p, one a line, in the order of the calls (runs stepped together interleave)
TRACE = open(os.environ["PYLAW_TRACE"], "a", buffering=1) if os.environ.get("PYLAW_TRACE") else None


class FeedForwardPD:
    """u = M ÿ_d + C q̇ + G − passive − K_p e − K_d ė, as a Python object."""

    NAME = "pylaw-pdff"
    USES_DYNAMICS = True
    PYTHON = True
    Params = Params
    state_size, initial_state, state_names = (staticmethod(no_state_size), staticmethod(no_initial_state),
                                              staticmethod(no_state_names))

    def __init__(self, python=True):
        self.PYTHON = python
        self.calls = 0
        self.kept = None  # a list: the kernel keeps every x.y it is given, with a copy of its value

    def signals(self, ny):
        return {"ff": ny, "band": 1}

    def time_params(self, ny):
        return 2, 6

    def time_terms(self, par, ny, t):
        r, _ = rho.py_func(par[2], par[3], par[4], par[5], t)
        return r, t, 0.0  # t itself: the kernel's clock

    def kernel(self, par, tt, x, ref, nom, z, out):
        self.calls += 1
        if TRACE is not None:
            TRACE.write(f"{par[0]:g}\\n")
        if self.kept is not None:
            self.kept.append((x.y, x.y.copy()))
        gains = {"kp": par[0], "kd": par[1], "fail_at": par[6]}
        if tt[1] >= gains["fail_at"]:
            raise ValueError(f"gain schedule ends at t = {gains['fail_at']:g} s")
        ny = x.y.shape[0]
        for i in range(ny):
            ff = nom.c[i] + nom.g[i] - nom.p[i]
            for j in range(ny):
                ff += nom.M[i, j] * ref.yd2[j]
            out.sg[i] = ff
            out.u[i] = ff - gains["kp"] * (x.y[i] - ref.yd[i]) - gains["kd"] * (x.ydot[i] - ref.yd1[i])
        out.sg[ny] = tt[0]
        return 1.0


LAW = FeedForwardPD()
UNDECLARED = FeedForwardPD(python=False)  # a Python kernel without PYTHON = True
BADFLAG = FeedForwardPD(python="yes")
'''

NBLAW = COMMON + '''
from numba import njit

NAME = "pylaw-pdff-numba"
USES_DYNAMICS = True
state_size, initial_state, state_names = no_state_size, no_initial_state, no_state_names


def signals(ny):
    return {"ff": ny, "band": 1}


def time_params(ny):
    return 2, 6


@njit(cache=True)
def time_terms(par, ny, t):
    r, _ = rho(par[2], par[3], par[4], par[5], t)
    return r, t, 0.0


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
name = "two_link_arm"
[controller]
law = "{law}"
kp = 40.0
kd = 8.0
rho0 = 1.0
[simulation]
duration = 0.2
"""

UNTIMED = set(VOLATILE_METRICS)  # what measures the machine (and compiling), not the run


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("pylaw")
    (root / "pylaw.py").write_text(textwrap.dedent(PYLAW))
    (root / "nblaw.py").write_text(textwrap.dedent(NBLAW))
    (root / "python.toml").write_text(SCENARIO.format(law="pylaw.py:LAW"))
    (root / "numba.toml").write_text(SCENARIO.format(law="nblaw.py"))
    return root


def harness(project, *args, env=None):
    return subprocess.run([sys.executable, "-m", "el_harness", *args], cwd=project, capture_output=True, text=True,
                          timeout=600, env={**os.environ, **(env or {})})


@pytest.fixture(scope="module")
def runs(project):
    """backend -> kind (python, numba) -> (the run's JSON, its log)."""
    out = {}
    for backend in BACKENDS:
        for kind in ("python", "numba"):
            logs = project / "logs" / f"{kind}-{backend}"
            proc = harness(project, "run", f"{kind}.toml", "--backend", backend, "--out", str(logs), "--json")
            assert proc.returncode == 0, proc.stderr[-3000:]
            (log,) = logs.glob("*.mcap")
            out.setdefault(backend, {})[kind] = (json.loads(proc.stdout), log)
    return out


def _read(log):
    from el_harness.log import read_log

    return read_log(log)


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_python_law_gives_the_numba_laws_run_bit_for_bit(runs, backend):
    (py, py_log), (nb, nb_log) = runs[backend]["python"], runs[backend]["numba"]
    assert py["status"] == nb["status"] == "completed"
    assert py["steps"] == nb["steps"]  # ODE: the same right-hand-side evaluations
    metrics = lambda r: {k: v for k, v in r["metrics"].items() if k not in UNTIMED}  # noqa: E731
    assert metrics(py) == metrics(nb) and py["final_state"] == nb["final_state"]
    a, b = _read(py_log), _read(nb_log)
    assert a.channels.keys() == b.channels.keys() and "/control" in a.channels
    for topic, fields in b.channels.items():
        for name, values in fields.items():
            assert np.array_equal(a.channels[topic][name], values, equal_nan=True), (topic, name)
    u = b.channels["/control"]["u"]
    assert u.shape[0] > 100 and np.all(np.isfinite(u)) and np.ptp(u, axis=0).min() > 0  # it did control
    assert a.metadata["plugins"]["law"]["name"] == "pylaw-pdff"


@pytest.mark.parametrize("backend", ["engine", "analytic"])
def test_a_python_law_that_raises_is_one_line_and_its_log_reads_up_to_there(project, runs, backend):
    """ValueError is also what the ODE path takes for a failing solver step (status diverged,
    exit 1): a law's exception must not pass for the plant's divergence."""
    logs = project / "logs" / f"fail-{backend}"
    proc = harness(project, "run", "python.toml", "--backend", backend, "--out", str(logs),
                   "--set", "controller.fail_at=0.12")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr[-3000:]
    line = proc.stderr.strip()
    assert "pylaw.py:LAW': kernel raised ValueError: gain schedule ends at t = 0.12 s (" in line
    (log,) = logs.glob("*.mcap")
    data = _read(log)
    assert data.metadata["run"]["status"] == "error" and "gain schedule ends" in data.metadata["run"]["message"]
    t = data.channels["/state"]["t"]
    assert t.size > 1 and t[-1] < 0.12  # what was computed before the error, and nothing after it
    whole = _read(runs[backend]["python"][1]).channels["/state"]
    n = t.shape[0]
    assert np.array_equal(whole["t"][:n], t) and np.array_equal(whole["q"][:n], data.channels["/state"]["q"])


def test_the_kernel_runs_as_python_and_what_it_keeps_holds_its_calls_values(project, runs):
    """In-process (the loops load from numba's cache, compiled by the runs above): the
    kernel's Python body is what ran, and an array it keeps is never written again after its
    call, although the engine loop hands it borrowed scratch that it reuses every step."""
    from el_harness.sim import load, run

    sc = load(str(project / "python.toml"), ["logging.enabled=false"])
    law = sc.law
    law.calls, law.kept = 0, []
    try:
        result = run(sc, "engine")
    finally:
        kept, law.kept = law.kept, None
    assert result.status == "completed"
    assert law.calls == len(kept) >= sc.physics_steps
    values = np.array([copy for _, copy in kept])
    assert np.unique(values[:, 0]).size > 100  # the output moved: aliasing would show
    assert all(np.array_equal(array, copy) for array, copy in kept)
    assert np.array_equal(result.records, run(sc, "engine").records, equal_nan=True)  # keeping changed nothing


def test_an_edited_python_law_compiles_nothing_again(project, runs):
    """The loops hold none of a Python law's code, so its tag does not change with its source
    (contract.compiled_sha256) and a run of an edited copy loads every loop from numba's cache
    (its debug output names each index it reads and each entry it saves)."""
    edited = project / "edited"
    edited.mkdir()
    (edited / "pylaw.py").write_text((project / "pylaw.py").read_text().replace(
        "self.calls += 1", "self.calls += 1  # edited"))
    (edited / "python.toml").write_text((project / "python.toml").read_text())
    env = {**os.environ, "NUMBA_DEBUG_CACHE": "1"}
    for backend in ("engine", "analytic"):
        proc = subprocess.run([sys.executable, "-m", "el_harness", "run", "python.toml", "--backend", backend,
                               "--set", "logging.enabled=false"], cwd=edited, capture_output=True, text=True,
                              env=env, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "[cache] index loaded" in proc.stdout  # numba reports on its cache here
        assert "[cache] data saved" not in proc.stdout, [l for l in proc.stdout.splitlines() if "saved" in l]


def test_a_batched_sweep_gives_the_rows_it_gives_one_by_one(project, runs):
    """A batch that fails falls back to runs one by one (el_harness.sweep.execute): the law's
    trace of calls shows which ran, the two runs' calls interleaved or one run's after the other's."""
    rows, streak = {}, {}
    for batch in (1, 2):
        (project / f"sweep{batch}.toml").write_text(
            f'base = "python.toml"\nduration = 0.05\nbatch_size = {batch}\ncollect = ["max_abs_error", "peak_abs_u"]\n'
            f'[params]\n"controller.kp" = [20.0, 40.0]\n')
        out, trace = project / f"sweep{batch}", project / f"trace{batch}.txt"
        proc = harness(project, "sweep", f"sweep{batch}.toml", "--out", str(out), "--workers", "1",
                       env={"PYLAW_TRACE": str(trace)})
        assert proc.returncode == 0, proc.stderr[-3000:]
        rows[batch] = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
        kp = trace.read_text().split()
        assert set(kp) == {"20", "40"}
        streak[batch] = max(len(list(same)) for _, same in itertools.groupby(kp))
    # the longest stretch of one run's calls: a whole run (50 steps), or a step or a few
    assert streak[1] >= 50 and streak[2] < 10, streak
    assert [r["status"] for r in rows[2]] == ["completed", "completed"]
    keys = ("controller.kp", "max_abs_error[0]", "max_abs_error[1]", "peak_abs_u", "steps")
    assert [[r[k] for k in keys] for r in rows[1]] == [[r[k] for k in keys] for r in rows[2]]
    assert rows[2][0]["peak_abs_u"] != rows[2][1]["peak_abs_u"]  # the gains reached the law


def test_a_python_kernel_without_the_declaration_is_refused_in_one_line(project):
    for attr, what in (("UNDECLARED", "or set PYTHON = True for a pure-Python law"),
                       ("BADFLAG", "PYTHON (must be True or False, got 'yes')")):
        proc = harness(project, "run", "python.toml", "--set", f'controller.law="pylaw.py:{attr}"')
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr[-3000:]
        assert what in proc.stderr and f"pylaw.py:{attr}" in proc.stderr


class Probe:
    """Records what its kernel is given (the arrays themselves, and copies of them on entry)
    and writes outputs that depend on every input; the shapes differ (nv 4, ny 2, nu 3), so a
    transposed or misplaced array shows."""

    NAME = "pylaw-probe"
    PYTHON = True
    USES_DYNAMICS = True
    Params = None
    state_size = initial_state = state_names = signals = time_params = None

    def __init__(self):
        self.seen = []
        self.terms = None

    def time_terms(self, par, ny, t):
        return self.terms if self.terms is not None else (t, 2.0 * t, float(par[0] * ny))

    def kernel(self, par, tt, x, ref, nom, z, out):
        self.seen.append(((par, tt, x, ref, nom, z, out), (par.copy(), [a.copy() for a in (*x, *ref, *nom, z, *out)])))
        out.u[:] = _probe_u(par, tt, x, ref, nom)
        out.zdot[:] = 2.0 * z + out.zdot
        out.sg[:] = out.sg + x.ydot.sum()
        return 0.25


def _probe_u(par, tt, x, ref, nom):
    return (nom.binv @ (x.y + ref.yd + ref.yd1 + ref.yd2 + nom.f) + nom.B.T @ (x.q + x.qvel + nom.c + nom.g + nom.p)
            + nom.M.sum() + par.sum() + sum(tt))


def _bundles(rng, nv=4, ny=2, nu=3, nz=1, nsig=3):
    r = lambda *s: rng.normal(size=s)  # noqa: E731
    return (r(5), Measured(r(nv), r(nv), r(ny), r(ny)), Reference(r(ny), r(ny), r(ny)),
            Nominal(r(nv, nv), r(nv), r(nv), r(nv), r(nv, nu), r(ny), r(nu, ny)), r(nz), LawOut(r(nu), r(nz), r(nsig)))


def test_the_crossing_hands_over_every_array_and_returns_the_outputs():
    probe = Probe()
    controllers.register(probe)
    tag = controllers.tag(probe)
    assert contract.in_python(probe, "kernel") and contract.in_python(probe, "time_terms")
    rng = np.random.default_rng(5)
    calls = []
    for _ in range(2):
        par, x, ref, nom, z, out = _bundles(rng)
        tt = kernels.law_time(tag, par, 2, 0.5)
        assert tt == (0.5, 1.0, float(par[0] * 2))
        given = [a.copy() for a in (*x, *ref, *nom, z, *out)]
        expect = (_probe_u(par, tt, x, ref, nom), 2.0 * z + out.zdot, out.sg + x.ydot.sum())
        assert kernels.law_given_time(tag, par, tt, x, ref, nom, z, out) == 0.25
        for got, want in zip(out, expect):
            assert np.array_equal(got, want)
        calls.append((given, par.copy(), tt))
    assert len(probe.seen) == 2
    for (kept, (par_copy, copies)), (given, par, tt) in zip(probe.seen, calls):
        par_k, tt_k, x_k, ref_k, nom_k, z_k, out_k = kept
        assert isinstance(x_k, Measured) and isinstance(ref_k, Reference) and isinstance(nom_k, Nominal)
        assert isinstance(out_k, LawOut) and tt_k == tt and isinstance(tt_k, tuple)
        arrays = [*x_k, *ref_k, *nom_k, z_k, *out_k]
        assert [a.shape for a in arrays] == [a.shape for a in given]
        # on entry the kernel saw what the caller passed (out: what it held before the call)
        assert all(np.array_equal(a, b) for a, b in zip(copies, given)) and np.array_equal(par_copy, par)
        # and what it kept (all but out, which it wrote) still holds that after the later call
        assert all(np.array_equal(a, b) for a, b in zip(arrays[:-3], given[:-3])) and np.array_equal(par_k, par)


def test_what_a_python_function_returns_or_raises_is_one_line():
    probe = Probe()
    probe.NAME = "pylaw-probe-errors"
    controllers.register(probe)
    tag = controllers.tag(probe)
    par = np.ones(5)
    probe.terms = (1.0, 2.0)
    with pytest.raises(LawError, match=r"time_terms must return three numbers, got \(1.0, 2.0\)$"):
        kernels.law_time(tag, par, 2, 0.0)
    probe.time_terms = lambda par, ny, t: 1.0 / t
    with pytest.raises(LawError, match=r"time_terms raised ZeroDivisionError: float division by zero "
                                       r"\(.*test_python_law.py:\d+\) at t = 0 s$"):
        kernels.law_time(tag, par, 2, 0.0)
    _, x, ref, nom, z, out = _bundles(np.random.default_rng(6))
    before = [a.copy() for a in out]
    probe.kernel = lambda *args: None
    with pytest.raises(LawError, match="kernel must return its margin, a number, got None$"):
        kernels.law_given_time(tag, par, (0.0, 0.0, 0.0), x, ref, nom, z, out)

    def writes_then_raises(par, tt, x, ref, nom, z, out):
        out.u[:] = 7.0
        raise KeyError("kp")

    probe.kernel = writes_then_raises
    with pytest.raises(LawError, match=r"kernel raised KeyError: 'kp' \(.*test_python_law.py:\d+\)$") as err:
        kernels.law_given_time(tag, par, (0.0, 0.0, 0.0), x, ref, nom, z, out)
    assert isinstance(err.value.__cause__, KeyError)
    assert all(np.array_equal(a, b) for a, b in zip(out, before))  # a call that failed wrote nothing
