"""The arm's analytic twin: parameters from the MJCF, identities, batch axis, variants."""

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from el_harness.models import base
from el_harness.models import two_link_arm as arm

angles = st.floats(-2 * math.pi, 2 * math.pi)
rates = st.floats(-10, 10)
state = st.tuples(angles, angles, rates, rates)


def test_params_read_from_mjcf_are_the_papers():
    p = arm.params_from_model(base.compile_path(arm.XML_PATH))
    assert p == arm.PARAMS
    assert (p.m1, p.m2, p.l1, p.l2, p.g) == (1.0, 1.0, 1.0, 1.0, 9.81)


def test_paper_formula_when_inertia_is_zero():
    p = arm.PARAMS.replace(I1=0.0, I2=0.0)
    q2 = 0.7
    M = arm.M([0.3, q2], p)
    c2 = math.cos(q2)
    expected = [[1 + 1 * (1 + 1 + 2 * c2), 1 + c2], [1 + c2, 1]]
    np.testing.assert_allclose(M, expected, rtol=1e-15)
    G = arm.G([0.3, q2], p)
    np.testing.assert_allclose(G, [9.81 * (2 * math.cos(0.3) + math.cos(1.0)), 9.81 * math.cos(1.0)], rtol=1e-15)


@settings(max_examples=200, deadline=None)
@given(state)
def test_mass_matrix_is_spd(x):
    M = arm.M(np.array(x[:2]))
    assert np.array_equal(M, M.T)
    assert np.linalg.eigvalsh(M)[0] > 0


@settings(max_examples=200, deadline=None)
@given(state)
def test_christoffel_c_matches_bias_and_mdot_minus_2c_is_skew(x):
    q, v = np.array(x[:2]), np.array(x[2:])
    _, c, _, _ = arm.terms(q, v)
    C = arm.C(q, v)
    np.testing.assert_allclose(C @ v, c, rtol=1e-12, atol=1e-12)
    h = 1e-3
    Mdot = (arm.M(q - 2 * h * v) - 8 * arm.M(q - h * v) + 8 * arm.M(q + h * v)
            - arm.M(q + 2 * h * v)) / (12 * h)
    N = Mdot - 2 * C
    # 5-point difference: truncation h⁴|v|⁵|M⁽⁵⁾|/30 ≤ 1e-12·1e5·2/30 ≈ 7e-9; rounding 1e-16·5/h.
    np.testing.assert_allclose(N + N.T, 0, atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(state)
def test_paper_c_has_same_cqdot_but_is_not_skew(x):
    q, v = np.array(x[:2]), np.array(x[2:])
    Cp = arm.C(q, v, form="paper")
    np.testing.assert_allclose(Cp @ v, arm.C(q, v) @ v, rtol=1e-12, atol=1e-12)


def test_paper_c_breaks_skew_symmetry():
    q, v = np.array([0.2, 1.0]), np.array([1.0, -2.0])
    h = 1e-5
    Mdot = (arm.M(q + h * v) - arm.M(q - h * v)) / (2 * h)
    N = Mdot - 2 * arm.C(q, v, form="paper")
    assert np.abs(N + N.T).max() > 0.1


def test_batch_axis_matches_one_by_one():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(3, 4, 2))
    v = rng.normal(size=(3, 4, 2))
    M, c, g, p = arm.terms(q, v)
    assert M.shape == (3, 4, 2, 2) and c.shape == (3, 4, 2)
    for i in range(3):
        for j in range(4):
            Mi, ci, gi, pi = arm.terms(q[i, j], v[i, j])
            assert np.array_equal(M[i, j], Mi) and np.array_equal(c[i, j], ci)
            assert np.array_equal(g[i, j], gi) and np.array_equal(p[i, j], pi)
    assert arm.C(q, v).shape == (3, 4, 2, 2)


def test_output_kernel_gives_forward_dynamics():
    """f = M⁻¹(passive − C q̇ − G) and binv = M: f + M⁻¹u equals the engine's qacc."""
    model = base.compile_path(arm.XML_PATH)
    data = mujoco.MjData(model)
    q, v, u = np.array([0.4, -1.1]), np.array([0.5, 2.0]), np.array([3.0, -1.0])
    data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, u
    mujoco.mj_forward(model, data)
    y, yd, f, binv = np.empty(2), np.empty(2), np.empty(2), np.empty((2, 2))
    arm.output_kernel(arm.PARAMS.as_array(), q, v, y, yd, f, binv)
    np.testing.assert_allclose(f + np.linalg.solve(binv, u), data.qacc, rtol=1e-12)
    assert np.array_equal(y, q) and np.array_equal(yd, v)


def test_payload_variant_moves_into_link_two():
    p = arm.params_from_model(base.compile_root(arm.build(payload_mass=0.2)))
    assert p.m2 == pytest.approx(1.2) and p.l2 == pytest.approx(1.0)
    assert p.m1 == 1.0


def test_mass_scale_variant():
    p = arm.params_from_model(base.compile_root(arm.build(mass_scale=(1.5, 0.5))))
    assert (p.m1, p.m2) == (1.5, 0.5)


def test_offset_payload_changes_centre_of_mass():
    root = arm.build()
    link2 = root.find("body", "link2")
    extra = link2.add("body", name="extra", pos=[0.5, 0, 0])
    extra.add("inertial", pos=[0, 0, 0], mass=1.0, diaginertia=[1e-9] * 3)
    p = arm.params_from_model(base.compile_root(root))
    assert p.m2 == pytest.approx(2.0)
    assert p.l2 == pytest.approx(0.75)  # (1·1 + 1·0.5) / 2
    assert p.I2 == pytest.approx(2e-9 + 2 * 0.25**2)  # parallel axis about the composite com


def test_length_scale_variant():
    """Every length scales (links, centres of mass, payload position), inertias by the square."""
    p = arm.params_from_model(base.compile_root(arm.build(length_scale=0.05, payload_mass=0.5)))
    assert (p.l1, p.lc1) == pytest.approx((0.05, 0.05), rel=1e-15)
    assert p.l2 == pytest.approx(0.05, rel=1e-12) and p.m2 == pytest.approx(1.5)
    assert p.I1 == pytest.approx(1e-9 * 0.05**2, rel=1e-12)
    assert (p.m1, p.g) == (1.0, 9.81)


@pytest.mark.parametrize("change", [{"payload_mass": -1.0}, {"mass_scale": 0.0},
                                    {"payload_mass": float("nan")}, {"length_scale": 0.0},
                                    {"length_scale": [1.0, 2.0]}, {"length_scale": float("inf")}])
def test_bad_variants_are_rejected(change):
    from el_harness.errors import ModelError

    with pytest.raises(ModelError):
        arm.build(**change)
