"""``harness compile``: each (plant, law, backend) loop asked for and the log encoder, one line each."""

import re

from conftest import run_cli


def test_compile_lists_each_loop_and_the_log_encoder():
    proc = run_cli("compile", "arm-nfctsm", "arm-nfctsm-disturbed", "car-nfctsm")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    ready = re.compile(r"^(.+): ready in [0-9.]+ s \([0-9.]+ s of it compiling\)$")
    named = [ready.match(line).group(1) for line in lines[:-1]]
    # the disturbed scenario is the same (plant, law) pair as arm-nfctsm: compiled once
    assert sorted(named) == ["arm-nfctsm on engine", "car-nfctsm on engine", "the log encoder"]
    assert lines[-1].startswith("2 (plant, law, backend) loops and the log encoder ready in ")


def test_compile_refuses_an_unknown_backend_in_one_line():
    proc = run_cli("compile", "arm-nfctsm", "--backend", "nope")
    assert proc.returncode != 0
    assert len(proc.stderr.strip().splitlines()) == 1 and "unknown backend 'nope'" in proc.stderr
