"""el_harness.pools: one pool factory whose workers handle stop signals as asked whichever pool
started the process's forkserver, and whose helper processes end with the process."""

import os
import signal
import subprocess
import sys

import pytest

from conftest import ROOT

TESTS = os.path.dirname(os.path.abspath(__file__))


def handling() -> dict:
    """In a worker: how it handles each stop signal."""
    def what(handler):
        if handler in (signal.default_int_handler, signal.SIG_DFL):
            return "default"
        return "ignored" if handler == signal.SIG_IGN else "noted"
    return {sig.name: what(signal.getsignal(sig)) for sig in (signal.SIGINT, signal.SIGTERM)}


ORDERS = """
import json, os, signal, sys
sys.path.insert(0, sys.argv[1])
from el_harness import pools
from test_pools import handling
out = []
for stop in json.loads(sys.argv[2]):
    with pools.process_pool(1, stop_on_signal=stop) as pool:
        out.append(pool.submit(handling).result())
        for pid in open(f"/proc/self/task/{os.getpid()}/children").read().split():
            if "forkserver" in open(f"/proc/{pid}/cmdline").read():
                ignored = int(open(f"/proc/{pid}/status").read().split("SigIgn:")[1].split()[0], 16)
                out[-1]["forkserver ignores"] = [s.name for s in (signal.SIGINT, signal.SIGTERM) if ignored >> (s - 1) & 1]
print(json.dumps(out))
"""


@pytest.mark.parametrize("first", [True, False], ids=["stopping-first", "default-first"])
def test_workers_handle_signals_as_their_pool_asks_whichever_pool_came_first(first):
    """One forkserver per process, started by the first pool with that pool's wishes: before,
    a ``harness compile`` pool after a sweep's got workers that ignored Ctrl-C (the sweep's
    shielded forkserver), and a sweep after a compile a forkserver that a group SIGTERM killed."""
    import json

    order = [first, not first]
    proc = subprocess.run([sys.executable, "-c", ORDERS, TESTS, json.dumps(order)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    shield = {"forkserver ignores": ["SIGINT", "SIGTERM"]}
    want = {True: {"SIGINT": "noted", "SIGTERM": "noted", **shield},
            False: {"SIGINT": "default", "SIGTERM": "default", **shield}}
    assert json.loads(proc.stdout) == [want[stop] for stop in order]


EXITS = """
import sys, time
from el_harness import pools
with pools.process_pool(2) as pool:
    assert sum(pool.map(abs, [-1, -2, -3])) == 6
    busy = pool.submit(time.sleep, 1.0)
    assert pools.end_helpers() is False  # a worker still runs: nothing ended
    busy.result()
print("done")
"""


def test_nothing_the_process_started_outlives_it():
    """The forkserver and the resource tracker used to end a moment after the process, as
    orphans: a command that had exited still had processes in its group (zombies included)."""
    proc = subprocess.Popen([sys.executable, "-c", EXITS], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0 and out.split() == ["done"], err
    with pytest.raises(ProcessLookupError):  # at once: every helper was reaped before the exit
        os.killpg(proc.pid, 0)


LEAVES = """
import os
from el_harness import pools
import pool_exit_probe  # this process's own: its exit runs the hook and the tear-down
with pools.process_pool(1, preload=("pool_exit_probe",)) as pool:
    print(pool.submit(os.getpid).result())
print(pools.end_helpers())
"""


def test_the_forkserver_runs_its_preloads_exit_hooks_and_skips_their_tear_down(tmp_path):
    """The forkserver's exit used to last the interpreter's tear-down of numba, MuJoCo, scipy and
    matplotlib, which ``end_helpers`` and so every command waited for: it leaves once the exit
    hooks have run (``pools._leave_forkserver``). The command's own process shows that the
    probe's tear-down note is written where nothing skips it."""
    notes = tmp_path / "notes"
    # the forkserver imports its preloads on PYTHONPATH (it does not take the parent's sys.path)
    env = {**os.environ, "POOL_EXIT_PROBE": str(notes),
           "PYTHONPATH": os.pathsep.join(filter(None, [TESTS, os.environ.get("PYTHONPATH")]))}
    proc = subprocess.Popen([sys.executable, "-c", LEAVES], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    worker, ended = out.split()
    assert ended == "True"
    by_pid: dict = {}
    for line in notes.read_text().splitlines():
        pid, what = line.split()
        by_pid.setdefault(int(pid), []).append(what)
    assert by_pid.pop(proc.pid) == ["imported", "hook", "teardown"]
    # the forkserver (its worker, forked after the import, leaves by os._exit: no note of its own)
    assert int(worker) not in by_pid and list(by_pid.values()) == [["imported", "hook"]], by_pid


def test_a_worker_leaves_what_it_inherited_out_of_its_collections():
    """Each full collection in a worker walked every object the forkserver had imported: ~0.2 s
    each in a reproduction's worker (``bench/worker_gc_bench.py``)."""
    import gc

    from el_harness import pools

    with pools.process_pool(1) as pool:
        frozen = pool.submit(gc.get_freeze_count).result()
    assert frozen > 1000 and gc.get_freeze_count() == 0  # this process (no worker) freezes nothing


def says_whole_lines() -> bool:
    from el_harness import _compiling

    return _compiling.says_whole_lines()


def test_workers_say_their_compiles_in_whole_lines():
    """Every pool's workers share the command's stderr: each says a compile in one line when it
    ends (``_compiling.whole_lines``), so two workers' lines cannot interleave mid-line; a
    process that is no pool's worker (this one) keeps the two-part line."""
    script = ("import json, sys\nsys.path.insert(0, sys.argv[1])\nfrom el_harness import pools\n"
              "from test_pools import says_whole_lines\nout = [says_whole_lines()]\n"
              "for stop in (True, False):\n"
              "    with pools.process_pool(1, stop_on_signal=stop) as pool:\n"
              "        out.append(pool.submit(says_whole_lines).result())\n"
              "print(json.dumps(out))\n")
    proc = subprocess.run([sys.executable, "-c", script, TESTS], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[false, true, true]"
