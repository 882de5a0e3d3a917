"""Each law's kernel evaluated directly, at chosen states, against its equations.

Computed torque: with a perfect model the closed loop is ë + K_d ė + K_p e = 0 (the kernel's
input put through the plant's own M, C, G and output map; nothing integrated). The funnel
laws: their gains and input at given states, computed here from the formulas of their
docstrings (equations note, section 4), not from the kernel code. Each check has a negative
control that the same comparison fails.
"""

import math

import numpy as np
import pytest

from el_harness.controllers import computed_torque, funnel, funnel_bir2021, funnel_blr2018, funnel_hackl2013
from el_harness.controllers.contract import LawOut, Measured, Nominal, Reference
from el_harness.sim import runner
from el_harness.sim.plant import load_plant

EPS = np.finfo(float).eps
MODELS = ("two_link_arm", "mass_on_car")


def output(plant, par, q, qvel):
    """(y, ẏ, f, B_y⁻¹) of the plant's output map with parameters ``par``."""
    ny = plant.model.nu  # the built-ins have as many outputs as inputs (B_y square)
    y, ydot, f, binv = np.empty(ny), np.empty(ny), np.empty(ny), np.empty((plant.model.nu, ny))
    plant.module.output_kernel(par, q, qvel, y, ydot, f, binv)
    return y, ydot, f, binv


def output_jacobian(plant, par, q):
    """J(q) with ẏ = J q̇, column by column (ẏ is linear in q̇ for any output map)."""
    nv = plant.nv
    return np.column_stack([output(plant, par, q, np.eye(nv)[j])[1] for j in range(nv)])


def computed_torque_residual(plant, law_par, model_par, q, qvel, ref):
    """ë + K_d ė + K_p e of the true plant under the computed-torque input of a law that was
    given the model ``model_par``, and the scale of its terms (for the tolerance)."""
    nv, nu = plant.nv, plant.model.nu
    par = plant.params.as_array()
    y, ydot, _, _ = output(plant, par, q, qvel)
    _, _, f, binv = output(plant, model_par, q, qvel)  # what the law believes
    ny = y.shape[0]
    u, sg = np.empty(nu), np.empty(ny + 1)
    nan = np.full(nv, np.nan)
    tt = computed_torque.time_terms(law_par, ny, 0.0)
    margin = computed_torque.kernel(law_par, tt, Measured(q, qvel, y, ydot), ref,
                                    Nominal(np.full((nv, nv), np.nan), nan, nan, nan, runner.actuation(plant), f,
                                            binv),
                                    np.empty(0), LawOut(u, np.empty(0), sg))
    assert margin == 1.0
    # The true plant: M q̈ + c + g = p + B u, then ÿ = J q̈ (the built-in outputs are linear in
    # q, so J̇ = 0: checked below).
    M, c, g, p = np.empty((nv, nv)), np.empty(nv), np.empty(nv), np.empty(nv)
    plant.module.dynamics_kernel(par, q, qvel, M, c, g, p)
    force = runner.actuation(plant) @ u
    qacc = np.linalg.solve(M, p + force - c - g)
    J = output_jacobian(plant, par, q)
    assert np.array_equal(J, output_jacobian(plant, par, q + 0.37)), "output not linear in q"
    yacc = J @ qacc
    kp, kd = law_par[:ny], law_par[ny:2 * ny]
    e, edot, eacc = y - ref.yd, ydot - ref.yd1, yacc - ref.yd2
    residual = eacc + kd * edot + kp * e
    # Each term is rounded at its own size; solving with M loses up to cond(M) of that.
    forces = np.abs(p) + np.abs(c) + np.abs(g) + np.abs(force)
    scale = np.abs(J) @ (np.abs(np.linalg.inv(M)) @ forces) + np.abs(ref.yd2) + np.abs(kd * edot) + np.abs(kp * e)
    return residual, scale * np.linalg.cond(M)


@pytest.mark.parametrize("model", MODELS)
def test_computed_torque_with_a_perfect_model_gives_the_pd_error_dynamics(model):
    plant = load_plant(model)
    wrong = load_plant(model, variant={"mass_scale": 1.2})  # negative control: a 20 % heavier model
    rng = np.random.default_rng(19)
    nv = plant.nv
    ny = plant.model.nu
    law_par = computed_torque.Params(kp=tuple(rng.uniform(10, 200, ny)), kd=tuple(rng.uniform(2, 40, ny))).as_array(ny)
    worst_ok = worst_wrong = 0.0
    for _ in range(25):
        q, qvel = rng.uniform(-1.5, 1.5, nv), rng.uniform(-3, 3, nv)
        ref = Reference(*(rng.uniform(-2, 2, ny) for _ in range(3)))
        res, scale = computed_torque_residual(plant, law_par, plant.params.as_array(), q, qvel, ref)
        tol = 64 * EPS * scale  # 64 eps: a few dozen roundings of each term, no more
        assert np.all(np.abs(res) <= tol), (res, tol)
        worst_ok = max(worst_ok, float(np.max(np.abs(res) / tol)))
        bad, _ = computed_torque_residual(plant, law_par, wrong.params.as_array(), q, qvel, ref)
        worst_wrong = max(worst_wrong, float(np.max(np.abs(bad) / tol)))
    print(f"{model}: tolerance 64 eps x (sum of |terms| x cond M); worst residual / tol: perfect model "
          f"{worst_ok:.3g}, wrong model {worst_wrong:.3g}")
    assert worst_wrong > 1e3


# --- the funnel laws: gains by hand ------------------------------------------------------------

PSI = dict(psi0=3.0, psi_inf=0.05, decay=2.0)


def psi_by_hand(t):
    """ψ(t) = (ψ0 − ψ∞) e^(−a t) + ψ∞ (equations note, section 3)."""
    return (PSI["psi0"] - PSI["psi_inf"]) * math.exp(-PSI["decay"] * t) + PSI["psi_inf"]


def run_kernel(law, par, t, e, edot, yd2=None):
    """The law's kernel at output error e, ė (reference at zero): (u, signals, margin)."""
    ny = e.shape[0]
    yd = np.zeros(ny)
    sg = np.empty(sum(law.signals(ny).values()))
    u = np.empty(ny)
    nan = np.full(ny, np.nan)
    tt = law.time_terms(par, ny, t)
    margin = law.kernel(par, tt, Measured(e.copy(), edot.copy(), e.copy(), edot.copy()),
                        Reference(yd, yd.copy(), np.zeros(ny) if yd2 is None else yd2),
                        Nominal(np.full((ny, ny), np.nan), nan, nan, nan, np.eye(ny), nan, np.eye(ny)),
                        np.empty(0), LawOut(u, np.empty(0), sg))
    return u, sg, margin


STATES = [(0.0, [0.6, -0.8], [-1.0, -2.0]), (0.4, [0.3, 0.1], [0.2, -0.5]), (1.3, [0.02, -0.03], [0.05, 0.1])]


def test_funnel_time_terms_are_psi_and_rho():
    par = funnel_bir2021.Params(**PSI).as_array(2)
    for t in (0.0, 0.4, 1.3):
        ps, _, phi = funnel.time_terms(par, 2, t)
        assert ps == pytest.approx(psi_by_hand(t), rel=4 * EPS) and phi == pytest.approx(1 / psi_by_hand(t), rel=4 * EPS)
    assert funnel.time_terms(par, 2, 0.4)[0] != pytest.approx(psi_by_hand(0.5), rel=1e-6)  # another time, another ψ


@pytest.mark.parametrize("t, e, edot", STATES)
def test_funnel_bir2021_gains(t, e, edot):
    """w1 = φ e, w2 = φ ė + α(‖w1‖²) w1, u = −α(‖w2‖²) w2, α(s) = 1/(1 − s)."""
    e, edot = np.array(e), np.array(edot)
    par = funnel_bir2021.Params(**PSI).as_array(2)
    phi = 1 / psi_by_hand(t)
    w1 = phi * e
    a1 = 1 / (1 - w1 @ w1)
    w2 = phi * edot + a1 * w1
    a2 = 1 / (1 - w2 @ w2)
    u, sg, margin = run_kernel(funnel_bir2021, par, t, e, edot)
    tol = 64 * EPS  # the gains are O(1) here: a few dozen roundings
    np.testing.assert_allclose(sg[2:4], [a1, a2], rtol=tol)
    np.testing.assert_allclose(sg[:2], w2, rtol=tol, atol=tol)
    np.testing.assert_allclose(u, -a2 * w2, rtol=tol, atol=tol)
    assert margin == pytest.approx(min(1 - w1 @ w1, 1 - w2 @ w2), rel=tol)
    _, other, _ = run_kernel(funnel_bir2021, par, t, 1.1 * e, edot)  # negative control: another state
    assert not np.allclose(other[2:4], [a1, a2], rtol=1e-6)


@pytest.mark.parametrize("t, e, edot", STATES)
def test_funnel_blr2018_gains(t, e, edot):
    """k0 = 1/(1 − φ² ‖e‖²), e1 = ė + k0 e, k1 = 1/(1 − φ² ‖e1‖²), u = −k1 e1."""
    e, edot = np.array(e), np.array(edot)
    par = funnel_blr2018.Params(**PSI).as_array(2)
    phi = 1 / psi_by_hand(t)
    k0 = 1 / (1 - phi**2 * (e @ e))
    e1 = edot + k0 * e
    k1 = 1 / (1 - phi**2 * (e1 @ e1))
    u, sg, margin = run_kernel(funnel_blr2018, par, t, e, edot)
    tol = 64 * EPS
    np.testing.assert_allclose(sg[2:4], [k0, k1], rtol=tol)
    np.testing.assert_allclose(sg[:2], e1, rtol=tol, atol=tol)
    np.testing.assert_allclose(u, -k1 * e1, rtol=tol, atol=tol)
    assert margin == pytest.approx(min(1 - phi**2 * (e @ e), 1 - phi**2 * (e1 @ e1)), rel=tol)
    _, other, _ = run_kernel(funnel_blr2018, par, t, e, 1.1 * edot)  # negative control: another state
    assert not np.allclose(other[3], k1, rtol=1e-6)


@pytest.mark.parametrize("t, e, edot", STATES)
def test_funnel_hackl2013_gains(t, e, edot):
    """k0 = 1/(1 − φ0 ‖e‖), k1 = 1/(1 − φ1 ‖ė‖), φ1 = φ0 / s, u = −k0² e − k1 ė."""
    e, edot = np.array(e), np.array(edot)
    s = 1.5
    par = funnel_hackl2013.Params(**PSI, psi1_scale=s).as_array(2)
    phi0 = 1 / psi_by_hand(t)
    k0 = 1 / (1 - phi0 * math.hypot(*e))
    k1 = 1 / (1 - phi0 / s * math.hypot(*edot))
    u, sg, margin = run_kernel(funnel_hackl2013, par, t, e, edot)
    tol = 64 * EPS
    np.testing.assert_allclose(sg[:2], [k0, k1], rtol=tol)
    np.testing.assert_allclose(u, -k0**2 * e - k1 * edot, rtol=tol, atol=tol)
    assert margin == pytest.approx(min(1 - phi0 * math.hypot(*e), 1 - phi0 / s * math.hypot(*edot)), rel=tol)
    # negative control: the derivative funnel's width matters
    _, other, _ = run_kernel(funnel_hackl2013, funnel_hackl2013.Params(**PSI, psi1_scale=1.0).as_array(2), t, e, edot)
    assert not np.isclose(other[1], k1, rtol=1e-6)


@pytest.mark.parametrize("law", [funnel_bir2021, funnel_blr2018, funnel_hackl2013], ids=lambda m: m.NAME)
def test_funnel_laws_stop_at_the_funnel_boundary(law):
    """An error on the funnel boundary (‖e‖ = ψ(t)) gives a margin <= 0, never a finite gain
    past it; just inside, a positive margin."""
    t = 0.4
    par = law.Params(**PSI).as_array(2)
    edge = psi_by_hand(t) * np.array([0.6, 0.8])  # ‖edge‖ = ψ(t)
    assert run_kernel(law, par, t, 1.0001 * edge, np.zeros(2))[2] <= 0
    assert run_kernel(law, par, t, 0.5 * edge, np.zeros(2))[2] > 0
