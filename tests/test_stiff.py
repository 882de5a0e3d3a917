"""The stiff solvers with direct LAPACK calls (harness/sim/stiff.py) are scipy's, bit for bit."""

import warnings

import numpy as np
import pytest
import scipy.integrate as si
from scipy.integrate._ivp import bdf as scipy_bdf
from scipy.integrate._ivp import radau as scipy_radau
from scipy.linalg import LinAlgWarning

from el_harness.sim import stiff

PAIRS = [(si.Radau, stiff.Radau), (si.BDF, stiff.BDF)]


def robertson(t, y):
    """Robertson's chemical kinetics: the classic stiff test (rates spanning 9 decades)."""
    return np.array([-0.04 * y[0] + 1e4 * y[1] * y[2],
                     0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2,
                     3e7 * y[1] ** 2])


def oscillator(t, y):
    """A stiff damped oscillator with a slow forcing: complex eigenvalues (Radau's complex LU)."""
    return np.array([y[1], -1e6 * y[0] - 50.0 * y[1] + np.sin(t)])


def trajectory(cls, fun, y0, t_end, **kw):
    solver = cls(fun, 0.0, np.array(y0, dtype=float), t_end, **kw)
    ts, ys = [solver.t], [solver.y.copy()]
    while solver.status == "running":
        solver.step()
        ts.append(solver.t)
        ys.append(solver.y.copy())
    return solver, np.array(ts), np.array(ys)


@pytest.mark.parametrize("scipy_cls, ours", PAIRS, ids=["Radau", "BDF"])
@pytest.mark.parametrize("problem", [(robertson, [1.0, 0.0, 0.0], 40.0), (oscillator, [1.0, 0.0], 0.05)],
                         ids=["robertson", "oscillator"])
def test_steps_are_scipys_bit_for_bit(scipy_cls, ours, problem):
    fun, y0, t_end = problem
    ref, t_ref, y_ref = trajectory(scipy_cls, fun, y0, t_end, rtol=1e-6, atol=1e-10)
    got, t_got, y_got = trajectory(ours, fun, y0, t_end, rtol=1e-6, atol=1e-10)
    assert ref.status == got.status == "finished"
    assert len(t_ref) > 20  # a stiff problem: many steps, many factorizations
    assert np.array_equal(t_ref, t_got) and np.array_equal(y_ref, y_got)
    assert (ref.nfev, ref.njev, ref.nlu) == (got.nfev, got.njev, got.nlu)
    # the dense output too (what the ODE backends sample the 1 kHz log from)
    tm = 0.5 * (t_ref[-2] + t_ref[-1])
    assert np.array_equal(ref.dense_output()(tm), got.dense_output()(tm))


@pytest.mark.parametrize("module, ours", [(scipy_radau, stiff.Radau), (scipy_bdf, stiff.BDF)], ids=["Radau", "BDF"])
def test_scipys_wrappers_are_not_called(monkeypatch, module, ours):
    """The replacement is in effect: with scipy's lu_factor and lu_solve broken in the solver's
    module, our solver still runs (it fails if scipy stopped calling ``self.lu``/``solve_lu``
    and went back to its wrappers, whose cost the module exists to avoid)."""
    def broken(*a, **k):
        raise AssertionError("scipy's wrapper called")

    monkeypatch.setattr(module, "lu_factor", broken)
    monkeypatch.setattr(module, "lu_solve", broken)
    solver, _, _ = trajectory(ours, robertson, [1.0, 0.0, 0.0], 1.0, rtol=1e-6, atol=1e-10)
    assert solver.status == "finished" and solver.nlu > 0
    with pytest.raises(AssertionError, match="wrapper called"):
        trajectory(getattr(si, ours.__name__), robertson, [1.0, 0.0, 0.0], 1.0, rtol=1e-6, atol=1e-10)


@pytest.mark.parametrize("scipy_cls, ours", PAIRS, ids=["Radau", "BDF"])
def test_non_finite_system_raises_like_scipy(scipy_cls, ours):
    """A NaN reaching a Newton matrix or right-hand side raises scipy's ValueError (the ODE
    backends report it as a diverged run), not a LAPACK result computed from NaN."""
    messages = []
    for cls in (scipy_cls, ours):
        solver = cls(robertson, 0.0, np.array([1.0, 0.0, 0.0]), 1.0)
        with pytest.raises(ValueError) as info:
            solver.lu(np.array([[1.0, np.nan], [0.0, 1.0]]))
        messages.append(str(info.value))
        LU = solver.lu(np.eye(3))
        with pytest.raises(ValueError) as info:
            solver.solve_lu(LU, np.array([1.0, np.inf, 0.0]))
        messages.append(str(info.value))
    assert messages[:2] == messages[2:]
    assert "infs or NaNs" in messages[0]


def test_singular_factor_warns_like_scipy():
    """A zero pivot warns scipy's LinAlgWarning and returns the same factors."""
    solver = stiff.Radau(robertson, 0.0, np.array([1.0, 0.0, 0.0]), 1.0)
    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        ours = solver.lu(singular.copy(order="F"))
        theirs = si.Radau(robertson, 0.0, np.array([1.0, 0.0, 0.0]), 1.0).lu(singular.copy(order="F"))
    assert [w.category for w in seen] == [LinAlgWarning, LinAlgWarning]
    assert str(seen[0].message) == str(seen[1].message)
    assert np.array_equal(ours[0], theirs[0]) and np.array_equal(ours[1], theirs[1])


def test_reference_run_uses_them_and_is_unchanged(monkeypatch, tmp_path):
    """A harness reference run: with scipy's wrappers broken in Radau's module the runner's
    solver still runs (it is this module's), and its log rows equal those of scipy's own Radau
    bit for bit."""
    import types

    from el_harness.sim import runner, scenario

    sc = scenario.load("arm-nfctsm", ["simulation.rtol=1e-5", "simulation.atol=1e-7"], 0.05)
    with monkeypatch.context() as m:
        m.setattr(runner, "stiff", types.SimpleNamespace(Radau=si.Radau, BDF=si.BDF))
        theirs = runner.run(sc, "analytic", log_file=tmp_path / "scipy.mcap")

    def broken(*a, **k):
        raise AssertionError("scipy's wrapper called")

    monkeypatch.setattr(scipy_radau, "lu_factor", broken)
    monkeypatch.setattr(scipy_radau, "lu_solve", broken)
    ours = runner.run(sc, "analytic", log_file=tmp_path / "ours.mcap")
    assert ours.status == theirs.status == "completed", ours.message
    assert ours.records.shape == theirs.records.shape and len(ours.records) > 40
    assert np.array_equal(ours.records, theirs.records, equal_nan=True)
    assert ours.steps == theirs.steps  # right-hand-side evaluations: the same solver path
