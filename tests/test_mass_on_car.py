"""The car's analytic twin: parameters, the SISO output map against the engine, variants."""

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from el_harness.models import base
from el_harness.models import mass_on_car as car


def test_params_read_from_mjcf():
    p = car.params_from_model(base.compile_path(car.XML_PATH))
    assert p.m1 == 4.0 and p.m2 == 1.0 and p.k == 2.0 and p.d == 1.0 and p.g == 0.0
    assert p.alpha == pytest.approx(math.pi / 4, abs=1e-15)
    assert p.b == pytest.approx(1 / 9, rel=1e-14)


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(-5, 5)] * 5))
def test_output_dynamics_match_engine(x):
    """ÿ = f + b u, with ÿ from the engine's qacc (y = x + s cos α)."""
    xs, s, xd, sd, u = x
    model = base.compile_path(car.XML_PATH)
    data = mujoco.MjData(model)
    data.qpos[:] = [xs, s]
    data.qvel[:] = [xd, sd]
    data.ctrl[:] = [u]
    mujoco.mj_forward(model, data)
    ydd = data.qacc[0] + data.qacc[1] * math.cos(car.PARAMS.alpha)
    y, yd, f, b = car.output(np.array([xs, s]), np.array([xd, sd]))
    assert y == pytest.approx(xs + s * math.cos(math.pi / 4), abs=1e-12)
    assert f + b * u == pytest.approx(ydd, rel=1e-10, abs=1e-10)


def test_alpha_and_spring_variants():
    p = car.params_from_model(base.compile_root(car.build(alpha=0.5, k=3.0, d=0.0, mass_scale=(1.1, 0.9))))
    assert p.alpha == pytest.approx(0.5, abs=1e-14)
    assert (p.k, p.d) == (3.0, 0.0)
    assert p.m1 == pytest.approx(4.4) and p.m2 == pytest.approx(0.9)


def test_gravity_enters_as_ramp_force():
    root = car.build()
    root.option.gravity = [0, 0, -9.81]
    model = base.compile_root(root)
    p = car.params_from_model(model)
    assert p.g == 9.81
    np.testing.assert_allclose(car.G(np.zeros(2), p), [0, 9.81 * math.sin(math.pi / 4)], rtol=1e-15)


def test_batch_shapes():
    q = np.zeros((5, 3, 2))
    M, c, g, p = car.terms(q, q)
    assert M.shape == (5, 3, 2, 2)
    y, yd, f, b = car.output(q, q)
    assert y.shape == (5, 3)


def test_length_scale_variant_scales_the_geometry_not_the_dynamics():
    model = base.compile_root(car.build(length_scale=5.0, mass_scale=100.0))
    p = car.params_from_model(model)
    assert (p.m1, p.m2, p.k, p.d) == (400.0, 100.0, 2.0, 1.0)
    assert p.alpha == pytest.approx(math.pi / 4, abs=1e-15)
    assert model.stat.extent == pytest.approx(5 * base.compile_path(car.XML_PATH).stat.extent, rel=1e-12)


@pytest.mark.parametrize("change", [{"alpha": 0.0}, {"alpha": 2.0}, {"k": -1.0}, {"mass_scale": -1.0},
                                    {"length_scale": -1.0}])
def test_bad_variants_are_rejected(change):
    from el_harness.errors import ModelError

    with pytest.raises(ModelError):
        car.build(**change)
