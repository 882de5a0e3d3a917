"""ρ(t) of paper eq. (5) in both printed forms, and the exponential funnel ψ(t)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from el_harness.controllers.performance import psi, rho


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 5.0), st.floats(0.1, 3.0), st.floats(0.05, 0.95), st.floats(0.1, 3.0))
def test_rho_matches_the_papers_first_form_and_its_derivative(t, rho0, kappa, Tf):
    rho_T = 0.01
    lam = rho0**kappa / (kappa * Tf)
    expected = (rho0**kappa - kappa * lam * t) ** (1 / kappa) + rho_T if t < Tf else rho_T
    r, rdot = rho(rho0, rho_T, kappa, Tf, t)
    assert r == pytest.approx(expected, rel=1e-12, abs=1e-14)
    if t < 0.9 * Tf and t > 1e-3:
        h = 1e-6
        fd = (rho(rho0, rho_T, kappa, Tf, t + h)[0] - rho(rho0, rho_T, kappa, Tf, t - h)[0]) / (2 * h)
        assert rdot == pytest.approx(fd, rel=1e-5, abs=1e-7)


def test_rho_properties_of_definition_1():
    ts = np.linspace(0, 3, 301)
    vals = np.array([rho(1.0, 0.01, 0.5, 1.0, t)[0] for t in ts])
    assert vals[0] == pytest.approx(1.01) and np.all(vals > 0)
    assert np.all(np.diff(vals) <= 0)  # non-increasing
    assert np.all(vals[ts >= 1.0] == 0.01)  # ρ = ρ_T from T_f on


def test_psi():
    assert psi(3.0, 0.05, 2.0, 0.0)[0] == 3.0
    assert psi(3.0, 0.05, 2.0, 50.0)[0] == pytest.approx(0.05)
    h = 1e-6
    assert psi(3.0, 0.05, 2.0, 0.4)[1] == pytest.approx((psi(3.0, 0.05, 2.0, 0.4 + h)[0]
                                                         - psi(3.0, 0.05, 2.0, 0.4 - h)[0]) / (2 * h), rel=1e-6)
