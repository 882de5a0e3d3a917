"""Progress on stderr: a bar on a terminal, whole lines every interval off one (el_harness.progress)."""

from __future__ import annotations

import io
import re
import subprocess
import sys
import time

from el_harness import progress


def test_off_a_terminal_whole_lines_at_the_interval_with_an_estimate(monkeypatch):
    out = io.StringIO()
    p = progress.Progress("job", out, tty=False, interval=0.2)
    p(0.25, "1 of 4")
    time.sleep(0.5)  # the ticker writes at the interval even without updates
    p.close()
    lines = out.getvalue().splitlines()
    assert lines and "\r" not in out.getvalue()
    assert all(re.fullmatch(r"harness: job: 25\.0 % \(1 of 4\), \d+ s so far, ~\d+ s left", ln) for ln in lines), lines


def test_on_a_terminal_one_redrawn_line_cleared_at_the_end(monkeypatch):
    monkeypatch.setattr(progress, "DELAY_S", 0.0)
    out = io.StringIO()
    with progress.Progress("job", out, tty=True) as p:
        p(0.5, "half")
        time.sleep(0.25)
    text = out.getvalue()
    assert "\n" not in text and text.startswith("\r") and "50.0 %" in text and "(half)" in text
    assert text.endswith("\r")  # cleared


def test_nothing_for_a_short_command_on_a_terminal():
    out = io.StringIO()
    with progress.Progress("job", out, tty=True) as p:
        p(1.0)
    assert out.getvalue() == ""


def test_a_piped_run_prints_progress_lines(tmp_path, monkeypatch):
    """A run longer than the interval, piped: lines on stderr while it runs (interval shortened to
    0.01 s, so that any run of this machine spans several)."""
    code = ("import sys; from el_harness import progress; progress.INTERVAL_S = 0.01; "
            "from el_harness.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "run", "arm-computed-torque", "--duration", "2",
                           "--backend", "analytic", "--set", "logging.enabled=false"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("harness: arm-computed-torque on analytic: ")]
    assert lines, proc.stderr
    # Lines from before the run's first update (loading, compiling) carry no detail yet.
    assert any("of 2 s simulated" in ln for ln in lines), lines
