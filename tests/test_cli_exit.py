"""How a command's process ends: its exit skips the interpreter's final garbage collections
(``cli._no_collection_at_exit``) and loses nothing the command wrote."""

import json
import subprocess
import sys

import pytest

from conftest import ROOT

PROBE = """
import gc, os, sys
gc.disable()  # no collection before the exit's own


class Noted:
    def __del__(self, write=os.write):
        write(2, b"finalized\\n")


cycle = Noted()
cycle.self = cycle
del cycle  # garbage that only a collection finds
if sys.argv[1:]:
    from el_harness.cli import main
    sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("command", [[], ["list", "--json"]], ids=["plain-interpreter", "harness-list"])
def test_a_commands_exit_skips_the_final_collections_and_its_output_is_whole(command):
    """The final collections were most of a command's exit (~0.35 s after planning a
    reproduction: numba's and MuJoCo's objects walked to be freed). The probe's cycle shows
    whether they ran: a plain interpreter finalizes it at its exit, a command does not, and
    the command's output is all there."""
    proc = subprocess.run([sys.executable, "-c", PROBE, *command], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    if not command:
        assert proc.stderr == "finalized\n"
        return
    assert "finalized" not in proc.stderr, proc.stderr
    listing = json.loads(proc.stdout)  # the whole listing, flushed after the exit hooks
    assert listing
