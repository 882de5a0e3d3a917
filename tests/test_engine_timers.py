"""el_harness.sim.capi.engine_timers_off: MuJoCo reads no clock inside, the caller's callback is back after.

The harness switches MuJoCo's profiling timer off for its own runs (a third of a step on the
two-link arm). That must change no result, must not leak out of the harness's calls, and
must survive nesting and threads.
"""

from __future__ import annotations

import dataclasses
import threading

import mujoco
import numpy as np

from el_harness.sim import capi, runner, scenario
from el_harness.sim.plant import load_plant


def _timer_after_step() -> float:
    plant = load_plant("two_link_arm")
    data = mujoco.MjData(plant.model)
    mujoco.mj_step(plant.model, data)
    return data.timer[mujoco.mjtTimer.mjTIMER_STEP].duration


def test_no_clock_inside_and_the_callback_restored_after():
    before = capi.timer_callback()
    assert before is not None  # the bindings install one: what this switch exists for
    assert _timer_after_step() > 0.0  # negative control: outside, MuJoCo times the step
    with capi.engine_timers_off():
        assert capi.timer_callback() is None
        assert _timer_after_step() == 0.0
    assert capi.timer_callback() == before
    assert _timer_after_step() > 0.0


def test_nesting_restores_only_at_the_outermost_exit():
    before = capi.timer_callback()
    with capi.engine_timers_off():
        with capi.engine_timers_off():
            pass
        assert capi.timer_callback() is None  # the inner exit must not switch timers back on
    assert capi.timer_callback() == before


def test_overlapping_threads_leave_the_callback_as_found():
    before = capi.timer_callback()
    inside = threading.Barrier(2)
    leave_first = threading.Event()
    seen = []

    def first():
        with capi.engine_timers_off():
            inside.wait()
        leave_first.set()

    def second():
        with capi.engine_timers_off():
            inside.wait()
            leave_first.wait(5)
            seen.append(capi.timer_callback())  # the first thread left; this one still runs timer-free

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert seen == [None]
    assert capi.timer_callback() == before


def test_kept_mode_leaves_timers_on():
    before = capi.timer_callback()
    with capi.engine_timers_kept(), capi.engine_timers_off():
        assert capi.timer_callback() == before
        assert _timer_after_step() > 0.0


def test_a_run_is_bit_identical_with_and_without_timers():
    sc = scenario.load("arm-nfctsm-disturbed", ["logging.enabled=false"])
    sc = dataclasses.replace(sc, duration=0.02)
    off = runner.run(sc, "engine")
    with capi.engine_timers_kept():
        on = runner.run(sc, "engine")
    assert off.status == on.status == "completed"
    assert np.array_equal(off.records, on.records, equal_nan=True)
    assert off.final_state == on.final_state
