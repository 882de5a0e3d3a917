"""The compiled dispatch reaches each registered law's and plant's own kernel, and anything but
a registered tag is an error: once, with integer ids, the last branch ran computed torque for
any unknown law id (and the car for any model id but the arm's), so a registration mistake was
silent physics. Dispatch is now on the tag's type (el_harness._tags): no ids at all."""

import numba
import numpy as np
import pytest

from el_harness import _tags, controllers, models
from el_harness.controllers import kernels
from el_harness.controllers.contract import LawOut, Measured, Reference
from el_harness.sim import closedloop as cl
from el_harness.sim import scenario
from el_harness.sim.plant import load_plant

NOT_COMPILED = (TypeError, numba.core.errors.TypingError)  # raised while numba types the call
SCENARIO_OF_LAW = {}
for name in scenario.registered():
    raw = scenario.load_file(scenario.registered()[name])
    SCENARIO_OF_LAW.setdefault(raw["controller"]["law"], name)


def test_every_registered_law_and_plant_has_its_own_tag():
    assert set(SCENARIO_OF_LAW) == set(controllers.LAWS)  # each law reachable from a scenario here
    law_tags = {type(controllers.tag(controllers.get(n))) for n in controllers.LAWS}
    plant_tags = {type(models.tag(models.get(n))) for n in models.NAMES}
    assert len(law_tags) == len(controllers.LAWS) and len(plant_tags) == len(models.NAMES)
    for name in controllers.LAWS:
        law = controllers.get(name)
        assert controllers.by_tag(type(controllers.tag(law))) is law


def _law_inputs(sc, rng):
    law, ny = sc.law, sc.ny
    par = sc.law_params.as_array(ny)
    y, ydot, yd, yd1, yd2, f = (rng.normal(scale=0.1, size=ny) for _ in range(6))
    binv = np.eye(ny) + 0.1 * rng.normal(size=(ny, ny))
    z = np.asarray(law.initial_state(ny), dtype=float) if law.state_size(ny) else np.zeros(0)
    nom = cl.nominal_scratch(ny, ny, ny, np.eye(ny))._replace(f=f, binv=binv)
    x = Measured(y.copy(), ydot.copy(), y, ydot)
    return par, x, Reference(yd, yd1, yd2), nom, z


@pytest.mark.parametrize("law_name", sorted(controllers.LAWS))
def test_the_dispatch_reaches_the_laws_own_kernel(law_name):
    sc = scenario.load(SCENARIO_OF_LAW[law_name], ["logging.enabled=false"], 0.1)
    law, ny = sc.law, sc.ny
    par, x, ref, nom, z = _law_inputs(sc, np.random.default_rng(1))
    nsig = sum(sc.law.signals(ny).values())
    t = 0.3
    tt = kernels.law_time(sc.law_tag, par, ny, t)
    assert tt == law.time_terms(par, ny, t)
    out = []
    for call in (lambda *a: kernels.law_given_time(sc.law_tag, *a), law.kernel):
        o = LawOut(np.zeros(ny), np.zeros(z.shape[0]), np.zeros(nsig))
        margin = call(par, tt, x, ref, nom, z, o)
        out.append((margin, *o))
    (m1, u1, zd1, s1), (m2, u2, zd2, s2) = out
    assert np.any(u1 != 0.0)
    assert (m1 == m2 or (np.isnan(m1) and np.isnan(m2))) and np.array_equal(u1, u2)
    assert np.array_equal(zd1, zd2) and np.array_equal(s1, s2, equal_nan=True)


def test_a_tag_nobody_registered_does_not_compile():
    sc = scenario.load(SCENARIO_OF_LAW["computed-torque"], ["logging.enabled=false"], 0.1)
    par, x, ref, nom, z = _law_inputs(sc, np.random.default_rng(2))
    stranger = _tags.tag_class("law", "nobody", "0" * 64)(0)
    with pytest.raises(NOT_COMPILED, match="not the tag of a registered law"):
        kernels.law_time(stranger, par, sc.ny, 0.3)
    tt = kernels.law_time(sc.law_tag, par, sc.ny, 0.3)
    o = LawOut(np.zeros(sc.ny), np.zeros(0), np.zeros(sum(sc.law.signals(sc.ny).values())))
    with pytest.raises(NOT_COMPILED, match="not the tag of a registered law"):
        kernels.law_given_time(stranger, par, tt, x, ref, nom, z, o)
    # a plant's tag is not a law's
    with pytest.raises(NOT_COMPILED, match="not the tag of a registered law"):
        kernels.law_time(sc.plant_tag, par, sc.ny, 0.3)


@pytest.mark.parametrize("model_name", models.NAMES)
def test_the_dispatch_reaches_the_plants_own_kernels(model_name):
    plant = load_plant(model_name)
    module = models.get(model_name)
    tag = models.tag(module)
    par, nv = plant.params.as_array(), plant.nv
    ny = len(np.atleast_1d(module.REFERENCE["amplitude"]))
    rng = np.random.default_rng(3)
    q, qvel = rng.normal(size=nv), rng.normal(size=nv)
    a = [np.zeros(ny), np.zeros(ny), np.zeros(ny), np.zeros((ny, ny))]
    b = [np.zeros(ny), np.zeros(ny), np.zeros(ny), np.zeros((ny, ny))]
    cl.plant_output(tag, par, q, qvel, *a)
    module.output_kernel(par, q, qvel, *b)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and np.any(a[2] != 0)
    a = [np.zeros((nv, nv)), np.zeros(nv), np.zeros(nv), np.zeros(nv)]
    b = [np.zeros((nv, nv)), np.zeros(nv), np.zeros(nv), np.zeros(nv)]
    cl.plant_dynamics(tag, par, q, qvel, *a)
    module.dynamics_kernel(par, q, qvel, *b)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and np.any(a[0] != 0)
    stranger = _tags.tag_class("plant", "nobody", "0" * 64)(0)
    with pytest.raises(NOT_COMPILED, match="not the tag of a registered plant"):
        cl.plant_output(stranger, par, q, qvel, np.zeros(ny), np.zeros(ny), np.zeros(ny), np.zeros((ny, ny)))
    with pytest.raises(NOT_COMPILED, match="not the tag of a registered plant"):
        cl.plant_dynamics(stranger, par, q, qvel, *a)


def test_a_tag_class_from_an_old_cache_entry_reads_back_as_a_placeholder():
    """numba's cache index pickles tag classes by name; one whose sources changed since must
    unpickle (to a class nothing matches), or every later cache load of that loop would fail."""
    import pickle

    live = _tags.tag_class("law", "x", "1" * 64)
    data = pickle.dumps(live)
    _tags.forget(live)
    back = pickle.loads(data)
    assert back is not live and back.__name__ == live.__name__ and controllers.by_tag(back) is None
