"""el_harness.signals: which stop signal came, its exit code, and a worker that starts nothing after one."""

import signal
import subprocess
import sys

from conftest import ROOT
from el_harness import signals

WORKER = """
import os, signal
from el_harness.sim import runner, scenario
from el_harness import signals
signals.stop_workers_on_signal()
sc = scenario.load("arm-computed-torque", duration=0.5)
assert runner.run(sc, "engine").status == "completed"       # no signal yet: runs as usual
os.kill(os.getpid(), signal.SIGTERM)                           # noted, not fatal
r = runner.run(sc, "engine")
print(r.status, r.message.split()[0], r.t_end < 0.5)
"""


def test_exit_codes_follow_the_latest_signal():
    mark = signals.mark()
    assert signals.EXIT_CODES == {"SIGINT": 130, "SIGTERM": 143}
    signals.note(signal.SIGTERM)
    assert signals.exit_code() == 143 and signals.received_since(mark) == ["SIGTERM"]
    signals.note(signal.SIGINT)
    assert signals.exit_code() == 130 and signals.last() == signal.SIGINT
    assert signals.latched() is None  # not a worker: runs in this process do not start stopped


def test_a_worker_told_to_stop_starts_its_next_run_stopped():
    proc = subprocess.run([sys.executable, "-c", WORKER], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["interrupted", "SIGTERM", "True"]


SWALLOWED = """
import os, signal, sys, time
from el_harness import cli
from el_harness.sim import runner
plants = runner.plants
def swallowing(*args, **kwargs):
    # Third-party code that swallows the KeyboardInterrupt: an optional import wrapped in
    # `except ImportError`, which is what an interrupted pybind11 module initialization raises.
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1)
    except KeyboardInterrupt:
        pass
    return plants(*args, **kwargs)
runner.plants = swallowing
sys.exit(cli.main(["run", "arm-computed-torque", "--duration", "30", "--out", sys.argv[1]]))
"""


def test_a_swallowed_interrupt_still_stops_the_command(tmp_path):
    from el_harness.log import read_log

    proc = subprocess.run([sys.executable, "-c", SWALLOWED, str(tmp_path)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 130, (proc.returncode, proc.stderr[-500:])
    (log,) = tmp_path.glob("*.mcap")
    run = read_log(log).metadata["run"]
    assert run["status"] == "interrupted" and "SIGINT" in run["message"] and run["t_end"] < 1.0
