"""The README's first section holds exactly the two set-up commands, and CI runs the test one."""

import re
import subprocess

from conftest import ROOT


def first_section_commands():
    text = (ROOT / "README.md").read_text()
    body = text.split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", body, re.S)
    assert len(blocks) == 1, "the first section must hold one command block"
    return [line.split("#")[0].strip() for line in blocks[0].strip().splitlines()]


def test_two_commands():
    cmds = first_section_commands()
    assert cmds == ["make main", "make test"]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = first_section_commands()[1]
    lines = [l.strip() for l in ci.splitlines() if l.strip() and not l.strip().startswith("#")]
    assert test_cmd in lines
    assert "set -euo pipefail" in ci  # a failing test fails CI


def test_make_targets_exist():
    for target in ("main", "test"):
        out = subprocess.run(["make", "-n", target], cwd=ROOT, capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
    # The test target runs pytest (whose exit 5, no tests, fails make and so CI).
    assert "pytest" in subprocess.run(["make", "-n", "test"], cwd=ROOT, capture_output=True, text=True).stdout
