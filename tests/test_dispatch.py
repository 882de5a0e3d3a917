"""The compiled dispatch reaches each registered law's and plant's own kernel, and an id
without a branch is an error: once, the last branch ran computed torque for any unknown law id
(and the car for any model id but the arm's), so a registration mistake was silent physics."""

import numpy as np
import pytest

from el_harness import controllers
from el_harness import models
from el_harness.controllers import kernels
from el_harness.sim import closedloop as cl
from el_harness.sim import scenario
from el_harness.sim.plant import load_plant

SCENARIO_OF_LAW = {}
for name in scenario.registered():
    raw = scenario.load_file(scenario.registered()[name])
    SCENARIO_OF_LAW.setdefault(raw["controller"]["law"], name)


def test_every_registered_law_and_plant_has_a_branch():
    assert set(SCENARIO_OF_LAW) == set(controllers.LAWS)  # each law reachable from a scenario here
    ids = [controllers.get(law).LAW_ID for law in controllers.LAWS]
    assert len(set(ids)) == len(ids)
    assert set(cl.MODEL_IDS) == set(models.NAMES) and len(set(cl.MODEL_IDS.values())) == len(models.NAMES)


def _law_inputs(sc, rng):
    law, ny = sc.law, sc.ny
    par = sc.law_params.as_array(ny)
    y, ydot, yd, yd1, yd2, f = (rng.normal(scale=0.1, size=ny) for _ in range(6))
    binv = np.eye(ny) + 0.1 * rng.normal(size=(ny, ny))
    z = np.asarray(law.initial_state(ny), dtype=float) if law.state_size(ny) else np.zeros(0)
    return par, y, ydot, yd, yd1, yd2, f, binv, z


@pytest.mark.parametrize("law_name", sorted(controllers.LAWS))
def test_the_dispatch_reaches_the_laws_own_kernel(law_name):
    sc = scenario.load(SCENARIO_OF_LAW[law_name], ["logging.enabled=false"], 0.1)
    law, ny = sc.law, sc.ny
    par, y, ydot, yd, yd1, yd2, f, binv, z = _law_inputs(sc, np.random.default_rng(1))
    nsig = sum(sc.law.signals(ny).values())
    t = 0.3
    tt = kernels.law_time(law.LAW_ID, par, ny, t)
    assert tt == law.time_terms(par, ny, t)
    out = []
    for call in (lambda *a: kernels.law_given_time(law.LAW_ID, *a), law.kernel):
        u, zdot, sg = np.zeros(ny), np.zeros(z.shape[0]), np.zeros(nsig)
        margin = call(par, tt, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
        out.append((margin, u, zdot, sg))
    (m1, u1, zd1, s1), (m2, u2, zd2, s2) = out
    assert np.any(u1 != 0.0)
    assert (m1 == m2 or (np.isnan(m1) and np.isnan(m2))) and np.array_equal(u1, u2)
    assert np.array_equal(zd1, zd2) and np.array_equal(s1, s2, equal_nan=True)


def test_an_unknown_law_id_is_an_error_not_another_law():
    sc = scenario.load(SCENARIO_OF_LAW["computed-torque"], ["logging.enabled=false"], 0.1)
    par, y, ydot, yd, yd1, yd2, f, binv, z = _law_inputs(sc, np.random.default_rng(2))
    unknown = max(controllers.get(law).LAW_ID for law in controllers.LAWS) + 1
    with pytest.raises(ValueError, match="no compiled law"):
        kernels.law_time(unknown, par, sc.ny, 0.3)
    tt = kernels.law_time(sc.law.LAW_ID, par, sc.ny, 0.3)
    with pytest.raises(ValueError, match="no compiled law"):
        kernels.law_given_time(unknown, par, tt, y, ydot, yd, yd1, yd2, f, binv, z, np.zeros(sc.ny), np.zeros(0),
                               np.zeros(sum(sc.law.signals(sc.ny).values())))


@pytest.mark.parametrize("model_name", models.NAMES)
def test_the_dispatch_reaches_the_plants_own_kernels(model_name):
    plant = load_plant(model_name)
    module = models.get(model_name)
    par, nv = plant.params.as_array(), plant.nv
    ny = 2 if model_name == "two_link_arm" else 1
    rng = np.random.default_rng(3)
    q, qvel = rng.normal(size=nv), rng.normal(size=nv)
    a = [np.zeros(ny), np.zeros(ny), np.zeros(ny), np.zeros((ny, ny))]
    b = [np.zeros(ny), np.zeros(ny), np.zeros(ny), np.zeros((ny, ny))]
    cl.plant_output(cl.MODEL_IDS[model_name], par, q, qvel, *a)
    module.output_kernel(par, q, qvel, *b)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and np.any(a[2] != 0)
    a = [np.zeros((nv, nv)), np.zeros(nv), np.zeros(nv), np.zeros(nv)]
    b = [np.zeros((nv, nv)), np.zeros(nv), np.zeros(nv), np.zeros(nv)]
    cl.plant_dynamics(cl.MODEL_IDS[model_name], par, q, qvel, *a)
    module.dynamics_kernel(par, q, qvel, *b)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and np.any(a[0] != 0)
    unknown = max(cl.MODEL_IDS.values()) + 1
    with pytest.raises(ValueError, match="no compiled plant"):
        cl.plant_output(unknown, par, q, qvel, np.zeros(ny), np.zeros(ny), np.zeros(ny), np.zeros((ny, ny)))
    with pytest.raises(ValueError, match="no compiled plant"):
        cl.plant_dynamics(unknown, par, q, qvel, *a)
