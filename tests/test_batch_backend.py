"""The batched engine backend gives bit-identical results to the one-by-one engine backend."""

import dataclasses

import numpy as np
import pytest

from el_harness.sim import batch_backend, runner, scenario
from el_harness.log import read_log

TIMING = ("wall_time", "steps_per_second", "compile_time")  # measured, not computed: the only metrics allowed to differ


def load(name, *sets, duration=0.02):
    return scenario.load(name, ["logging.rate_hz=2000", *sets], duration)


def assert_same(one, batched):
    """Records, metrics (all but timing), status, message, final state, events and notes: equal bit for bit."""
    assert (one.status, one.message, one.t_end, one.steps) == (batched.status, batched.message, batched.t_end,
                                                               batched.steps)
    assert one.records.shape == batched.records.shape
    assert np.array_equal(one.records, batched.records, equal_nan=True)
    strip = lambda m: {k: v for k, v in m.items() if k not in TIMING}  # noqa: E731
    assert strip(one.metrics) == strip(batched.metrics)
    for k in one.final_state:
        assert np.array_equal(one.final_state[k], batched.final_state[k], equal_nan=True), k
    assert one.events == batched.events
    assert (one.duration, one.notes) == (batched.duration, batched.notes)


GROUPS = {
    # gains (completed and |u|-guard divergence in one batch), mass mismatch as per-simulation
    # body_mass, sensor noise (true output differs from the measured one)
    "arm-gains-mass-noise": [load("arm-nfctsm", f"controller.epsilon={e}", f"disturbance.mismatch.mass_scale={m}",
                                  f"disturbance.sensor_noise.q_std={q}")
                             for e, m, q in [(0.002, 1.0, 0.0), (0.05, 1.3, 0.0), (0.0005, 0.77, 0.0),
                                             (0.01, [0.9, 1.1], 1e-4)]],
    # the law's boundary, a held input (control period 2 h) and per-link mass factors
    "arm-boundary-held": [load("arm-nfctsm", "simulation.timestep=1e-3", "simulation.control_period=2e-3",
                               "logging.rate_hz=500",
                               f"controller.epsilon={e}", f"disturbance.mismatch.mass_scale={m}", duration=0.5)
                          for e, m in [(0.002, 1.0), (0.05, [1.2, 0.8]), (1.0, 1.0)]],
    # multisine + bias disturbance, payload mismatch (structural: the group's compiled model)
    "arm-disturbed": [load("arm-nfctsm-disturbed", f"disturbance.amplitude={a}") for a in (0.0, 2.0, [1.0, 3.0])],
    # a MuJoCo warning (the engine resets its state): huge steps with the |u| guard off; every
    # step is a block (h > runner.BLOCK_SECONDS), and the first simulation is the first to stop
    "arm-warning": [load("arm-computed-torque", "simulation.timestep=0.2", "simulation.u_guard=1e300",
                         "logging.rate_hz=5",
                         f"controller.kp={k}", duration=20.0) for k in (1e8, 100.0)],
    # references that differ (the batch pass evaluates a reference once per group of equal
    # ones): interleaved, with a simulation of a shared reference that stops first (|u| guard)
    "arm-references": [load("arm-nfctsm", f"reference.amplitude={a}", f"controller.epsilon={e}")
                       for a, e in [(1.0, 0.002), (0.5, 0.002), (1.0, 0.0005), (0.5, 0.01), (1.0, 0.01),
                                    ([1.0, 0.7], 0.002)]],
    # the law's terms of t alone (rho(t), psi(t): evaluated once per group of equal band
    # parameters) differing, interleaved, with a simulation of a shared band that stops first
    "arm-bands": [load("arm-nfctsm", f"controller.Tf={tf}", f"controller.epsilon={e}")
                  for tf, e in [(1.0, 0.002), (0.5, 0.002), (1.0, 0.0005), (0.5, 0.01), (1.0, 0.01)]],
    "arm-funnel-bands": [load("arm-funnel-bir2021", f"controller.decay={a}", f"controller.psi0={p}")
                         for a, p in [(2.0, 3.0), (4.0, 3.0), (2.0, 3.0), (2.0, 2.5)]],
    # a duration that is not a whole number of steps (7.5 ms at 1 ms: 7 steps) and a held
    # control period that it cuts short (ticks at 0, 2, 4, 6 ms)
    "arm-partial-step": [load("arm-computed-torque", "simulation.timestep=1e-3", "simulation.control_period=2e-3",
                              "logging.rate_hz=1000", f"controller.kp={k}", duration=7.5e-3) for k in (100.0, 50.0)],
    # the other model and a funnel law
    "car-funnel": [load("car-funnel-blr2018", "simulation.timestep=1e-4", f"disturbance.mismatch.mass_scale={m}",
                        duration=0.05) for m in (1.0, 1.5)],
}


@pytest.mark.parametrize("name", GROUPS)
def test_batched_runs_equal_one_by_one_runs_bit_for_bit(name):
    scs = GROUPS[name]
    assert len({batch_backend.group_key(sc) for sc in scs}) == 1
    batched = batch_backend.run_batch(scs)
    for sc, b in zip(scs, batched):
        assert_same(runner.run(dataclasses.replace(sc, log_enabled=False)), b)
    if name == "arm-gains-mass-noise":
        assert [b.status for b in batched] == ["completed", "completed", "diverged", "completed"]
    if name == "arm-boundary-held":
        assert {b.status for b in batched} >= {"boundary", "completed"}
    if name == "arm-references":
        assert [b.status for b in batched] == ["completed", "completed", "diverged", "completed", "completed",
                                               "completed"]
        assert len({b.records[-1, 1:].tobytes() for b in batched}) == len(batched)
    if name == "arm-bands":
        assert [b.status for b in batched] == ["completed", "completed", "diverged", "completed", "completed"]
        assert len({b.records[-1, 1:].tobytes() for b in batched}) == len(batched)
    if name == "arm-funnel-bands":
        assert batched[0].records.tobytes() == batched[2].records.tobytes()  # the same run twice
        assert len({b.records[-1, 1:].tobytes() for b in batched}) == 3
    if name == "arm-partial-step":
        assert [(b.status, b.steps, b.t_end) for b in batched] == [("completed", 7, 7 * 1e-3)] * 2
        assert all(len(b.notes) == 1 for b in batched)  # the same note as one by one (assert_same)
    if name == "arm-warning":
        assert all("MuJoCo warning" in b.message for b in batched)
        assert batched[0].t_end < batched[1].t_end  # the other simulation runs on after the first stops


@pytest.mark.parametrize("name", GROUPS)
def test_persistent_batch_and_threads_give_the_same_results(name):
    """The default batch (one MjData per thread) against one MjData per simulation on every group;
    2 threads too on a group with per-simulation masses and a divergence, and on one where MuJoCo
    warns and resets."""
    scs = GROUPS[name]
    ref = batch_backend.run_batch(scs)
    variants = [{"persistent": True}]
    if name in ("arm-gains-mass-noise", "arm-warning"):
        variants += [{"nthread": 2}, {"persistent": True, "nthread": 2}]
    for kwargs in variants:
        for a, b in zip(ref, batch_backend.run_batch(scs, **kwargs)):
            assert_same(a, b)


def test_batches_run_side_by_side_in_threads_give_the_same_results():
    """run_steps reaches its batch through a per-thread context (a Dask worker may use threads)."""
    from concurrent.futures import ThreadPoolExecutor

    names = ["arm-gains-mass-noise", "arm-warning", "car-funnel", "arm-references"]
    alone = [batch_backend.run_batch(GROUPS[n]) for n in names]
    with ThreadPoolExecutor(len(names)) as pool:
        together = list(pool.map(lambda n: batch_backend.run_batch(GROUPS[n]), names))
    for a_group, t_group in zip(alone, together):
        for a, t in zip(a_group, t_group):
            assert_same(a, t)


def test_batched_logs_carry_the_mjcf_the_one_by_one_run_compiles(tmp_path):
    """The log's model.xml is what runner.run compiles, so replay --verify re-runs it exactly."""
    scs = [load("arm-nfctsm", f"disturbance.mismatch.mass_scale={m}") for m in (1.0, [1.1, 0.7])]
    batched = batch_backend.run_batch(scs, log_files=[tmp_path / "b0.mcap", tmp_path / "b1.mcap"])
    for k, (sc, b) in enumerate(zip(scs, batched)):
        one = runner.run(sc, log_file=tmp_path / f"o{k}.mcap")
        lb, lo = read_log(b.log), read_log(one.log)
        assert lb.attachments == lo.attachments
        for topic in lo.channels:
            for field, arr in lo.channels[topic].items():
                assert np.array_equal(arr, lb.channels[topic][field], equal_nan=True), (topic, field)


def test_group_key_separates_what_needs_another_compiled_model():
    a = load("arm-nfctsm", "controller.epsilon=0.01", "disturbance.mismatch.mass_scale=1.2")
    b = load("arm-nfctsm", "controller.epsilon=0.02", "disturbance.sensor_noise.q_std=0.001")
    assert batch_backend.group_key(a) == batch_backend.group_key(b)
    for other in (load("arm-nfctsm", "simulation.timestep=1e-5"), load("arm-nfctsm", "simulation.integrator='RK4'"),
                  load("arm-nfctsm", "disturbance.mismatch.payload_mass=0.1"), load("arm-nfctsm", duration=0.03)):
        assert batch_backend.group_key(other) != batch_backend.group_key(a)
    with pytest.raises(Exception, match="share one compiled model"):
        batch_backend.run_batch([a, load("arm-nfctsm", "simulation.timestep=1e-5")])


def test_per_simulation_mjcf_template_gives_the_serialized_tree():
    """true_xml fills a template instead of serializing the tree per simulation: same text."""
    rng = np.random.default_rng(3)
    masses = [1.0, [1.1, 0.7], *[rng.uniform(0.5, 2.0, 2).tolist() for _ in range(6)], [1e-3, 123.456789]]
    scs = [load("arm-nfctsm", f"disturbance.mismatch.mass_scale={m}") for m in masses]
    plants = batch_backend.Plants(scs)
    assert plants.xml_template() is not None  # the fast path is the one tested
    for s in range(len(scs)):
        fast = plants.true_xml(s)
        if plants.scaled(s):
            assert fast == plants.serialized_xml(s)
        assert fast == runner.plants(scs[s])[1].xml  # what the one-by-one run compiles and logs
