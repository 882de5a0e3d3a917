import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("MUJOCO_GL", "disable")


def pytest_configure(config):
    """The tests send SIGINT as a terminal's Ctrl-C would. A suite started as a background job
    (``pytest ... &`` in a script, ``nohup``) has SIGINT ignored, and so would every command it
    starts (an ignored signal stays ignored across exec, and Python then leaves it so, as a
    background job should): the Ctrl-C tests would fail for want of a Ctrl-C. Python's default
    here, which a child process gets back as the system default."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True, scope="session")
def _log_dir(tmp_path_factory):
    """Runs made by tests log under a temporary folder, not the checkout's logs/."""
    path = tmp_path_factory.mktemp("logs")
    old = os.environ.get("HARNESS_LOG_DIR")
    os.environ["HARNESS_LOG_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("HARNESS_LOG_DIR", None)
    else:
        os.environ["HARNESS_LOG_DIR"] = old


@pytest.fixture(scope="session")
def arm_plant():
    from el_harness.sim.plant import load_plant

    return load_plant("two_link_arm")


@pytest.fixture(scope="session")
def car_plant():
    from el_harness.sim.plant import load_plant

    return load_plant("mass_on_car")


def run_cli(*args, timeout=300):
    """Runs ``python -m el_harness ARGS`` in a subprocess; returns CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "el_harness", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def same_bits(a, b) -> bool:
    """Equal structure (keys in any order), types and values, floats bit for bit (-0.0 is not 0.0)."""
    import struct

    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_bits(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same_bits(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return a != a and b != b or struct.pack("<d", a) == struct.pack("<d", b)
    return a == b


SAMPLE_RUNS = {"arm-nfctsm": "arm-nfctsm", "car-funnel-blr2018": "car-funnel-blr2018",
               "pendulum-pd-gravity": str(ROOT / "examples" / "pendulum-pd-gravity.toml")}
"""Logs of three kinds: a band and two outputs (hinges); a funnel ψ and one output (a slide); a
plug-in law without a band (a plug-in plant, one hinge)."""


@pytest.fixture(scope="session")
def sample_logs(tmp_path_factory):
    """name -> path of a 50 ms engine log of each of ``SAMPLE_RUNS``."""
    from el_harness.sim import runner, scenario

    folder = tmp_path_factory.mktemp("sample_logs")
    out = {}
    for name, source in SAMPLE_RUNS.items():
        sc = scenario.load(source, ["logging.enabled=true"], duration=0.05)
        out[name] = runner.run(sc, "engine", log_file=folder / f"{name}.mcap").log
    return out
