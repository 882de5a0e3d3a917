"""el_harness.pools: one pool factory, whose helper processes end with the process."""

import os
import subprocess
import sys

import pytest

from conftest import ROOT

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
