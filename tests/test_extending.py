"""docs/extending.md: every command and code block in the guide runs as written, from a copy
of the repository's examples/ (the examples are used only the way the guide describes)."""

import os
import re
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

GUIDE = (ROOT / "docs" / "extending.md").read_text()
SH = [line for block in re.findall(r"```sh\n(.*?)```", GUIDE, re.S) for line in block.splitlines() if line.strip()]
PYTHON = re.findall(r"```python\n(.*?)```", GUIDE, re.S)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    work = tmp_path_factory.mktemp("extending")
    shutil.copytree(ROOT / "examples", work / "examples", ignore=shutil.ignore_patterns("__pycache__"))
    bin_dir = work / "bin"
    bin_dir.mkdir()
    (bin_dir / "harness").write_text(f"#!/bin/sh\nexec {sys.executable} -m el_harness \"$@\"\n")
    (bin_dir / "harness").chmod(0o755)
    return work


def test_the_guide_has_commands_and_code():
    assert len(SH) >= 5 and PYTHON


def test_every_command_of_the_guide_runs(workdir):
    env = {**os.environ, "PATH": f"{workdir / 'bin'}{os.pathsep}{os.environ['PATH']}"}
    for line in SH:  # in order: the last verifies a log the first wrote
        proc = subprocess.run(["bash", "-c", line], cwd=workdir, capture_output=True, text=True, env=env, timeout=600)
        assert proc.returncode == 0, f"{line}\n--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n{proc.stderr[-6000:]}"


def test_every_code_block_of_the_guide_runs(workdir):
    for code in PYTHON:
        proc = subprocess.run([sys.executable, "-c", code], cwd=workdir, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, (code, proc.stderr[-2000:])
        assert "completed" in proc.stdout
