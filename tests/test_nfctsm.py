"""The NFCTSM law: the sliding-surface identities (corrected and as printed) along a trajectory."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from el_harness import controllers
from el_harness.controllers import kernels, nfctsm
from el_harness.controllers.contract import LawOut, Measured, Nominal, Reference
from el_harness.sim import closedloop as cl
from el_harness.errors import InvalidParameter
from el_harness.models import two_link_arm as arm

NY = 2


def _eval(par, t, x, u_ext, dist):
    """Law signals at state x = [q, q̇, ξ, θ̂] and the plant's ẋ under an *external* input."""
    q, v, z = x[:2], x[2:4], x[4:]
    y, yd_, f, binv = np.empty(2), np.empty(2), np.empty(2), np.empty((2, 2))
    arm.output_kernel(arm.PARAMS.as_array(), q, v, y, yd_, f, binv)
    yd, yd1, yd2 = np.empty(2), np.empty(2), np.empty(2)
    ref = np.array([[1.0, 1.0, 0.0, 0.0], [1.0, 2.0, 0.0, 0.0]])
    cl.reference_eval(ref, t, yd, yd1, yd2)
    u, zdot, sg = np.empty(2), np.empty(3), np.empty(3 * NY + 1)
    tag = controllers.tag(nfctsm)
    tt = kernels.law_time(tag, par, NY, t)
    nom = Nominal(np.full((2, 2), np.nan), *(np.full(2, np.nan) for _ in range(3)), np.eye(2), f, binv)
    margin = kernels.law_given_time(tag, par, tt, Measured(q, v, y, yd_), Reference(yd, yd1, yd2), nom, z,
                                    LawOut(u, zdot, sg))
    assert margin > 0
    M = binv  # fully actuated: B⁻¹ = M
    tau = np.linalg.solve(M, u_ext)
    tau_d = np.linalg.solve(M, dist)
    qacc = f + tau + tau_d
    return sg, zdot, tau, tau_d, np.concatenate([v, qacc, zdot]), y - yd


def _trajectory(par, u_ext, dist, T=0.4):
    x0 = np.array([0.05, -0.04, 0.9, 2.1, 0.5, 0.3, 0.0])  # ξ(0) ≠ 0 so the ξ terms matter
    sol = solve_ivp(lambda t, x: _eval(par, t, x, u_ext(t), dist(t))[4], (0, T), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12, dense_output=True)
    assert sol.success
    return sol


def _residuals(variant):
    par = nfctsm.Params(variant=variant, k2=1.0).as_array(NY)
    u_ext = lambda t: np.array([3 * np.sin(5 * t), -2 * np.cos(3 * t)])  # any τ: not the law's
    dist = lambda t: np.array([0.5, -0.3 * t])
    sol = _trajectory(par, u_ext, dist)
    k1 = 2.0
    h = 1e-5
    out = []
    for t in np.linspace(0.05, 0.35, 13):
        sg_p = _eval(par, t + h, sol.sol(t + h), u_ext(t + h), dist(t + h))[0]
        sg_m = _eval(par, t - h, sol.sol(t - h), u_ext(t - h), dist(t - h))[0]
        x = sol.sol(t)
        sg, _, tau, tau_d, _, x1 = _eval(par, t, x, u_ext(t), dist(t))
        S, Lam, Y = sg[:NY], sg[NY:2 * NY], sg[2 * NY:3 * NY]
        Sdot = (sg_p[:NY] - sg_m[:NY]) / (2 * h)
        xi = x[4:6]
        corrected_rhs = Lam * (Y + tau + tau_d) - (k1 + xi) * S
        printed_rhs = Lam * (Y + tau + tau_d) - k1 * S - xi * x1
        out.append((Sdot, corrected_rhs, printed_rhs, xi * x1))
    return out


def test_corrected_identity_holds_along_a_trajectory():
    for Sdot, corrected, printed, xi_x1 in _residuals("corrected"):
        # Central difference of a DOP853 dense output (rtol 1e-12): error ≈ h²|S'''| + 1e-12/h ≈ 1e-7.
        np.testing.assert_allclose(Sdot, corrected, rtol=1e-5, atol=1e-6)
        # Negative control: the printed identity (11) misses −ξ S + ... and fails clearly here.
        assert np.abs(Sdot - printed).max() > 1e3 * 1e-6


def test_as_printed_identity_fails_by_minus_xi_x1():
    for Sdot, corrected, printed, xi_x1 in _residuals("as_printed"):
        np.testing.assert_allclose(Sdot, printed, rtol=1e-5, atol=1e-6)
        # The printed identity (11) Ṡ = Λ(Y + τ + τ_d) − K1 S misses exactly −ξ x1:
        printed_11 = printed + xi_x1
        np.testing.assert_allclose(Sdot - printed_11, -xi_x1, rtol=1e-5, atol=1e-6)
        assert np.abs(xi_x1).max() > 1e-3


@pytest.mark.parametrize("field,bad", [
    ("gamma1", 0.5), ("gamma1", 1.0), ("gamma1", 0.3), ("gamma1", float("nan")),
    ("gamma2", 0.0), ("gamma2", 1.0), ("epsilon", 0.0), ("epsilon", -1e-3),
    ("k1", 0.0), ("k2", -1.0), ("k3", float("inf")), ("k4", (1.0, -1.0)),
    ("p1", 0.0), ("p2", -0.1), ("kappa", 1.0), ("kappa", 0.0), ("Tf", 0.0),
    ("rho_T", 0.0), ("rho0", -1.0), ("variant", "typo"),
])
def test_invalid_parameters_are_rejected_naming_the_field(field, bad):
    with pytest.raises(InvalidParameter, match=field):
        nfctsm.Params(**{field: bad})


def test_boundary_margin():
    par = nfctsm.Params().as_array(NY)
    y = np.array([1.02, 0.0])  # |x1| > ρ(0) = 1.01
    z = np.zeros(3)
    u, zdot, sg = np.empty(2), np.empty(3), np.empty(7)
    tag = controllers.tag(nfctsm)
    nom = Nominal(np.full((2, 2), np.nan), *(np.full(2, np.nan) for _ in range(3)), np.eye(2), np.zeros(2), np.eye(2))
    m = kernels.law_given_time(tag, par, kernels.law_time(tag, par, NY, 0.0), Measured(y, np.zeros(2), y, np.zeros(2)),
                               Reference(np.zeros(2), np.zeros(2), np.zeros(2)), nom, z, LawOut(u, zdot, sg))
    assert m <= 0
