"""Shared machinery of the reliability suite (``tests/reliability``) and its campaigns.

The pytest files run a small sample of every row; ``campaigns.py`` runs the full campaigns
with the same functions. Pieces:

- a restartable worker process (``Worker``) that loads MJCF / resolves and runs scenarios
  one request at a time, so a segfault or abort (the worker dies) and a hang (no answer
  within the per-request timeout) are detected, counted and the worker restarted;
- seeded generators of malformed MJCF (byte, attribute and element mutations of the two
  models) and of malformed scenarios (wrong types, unknown keys, missing tables);
- log fuzzing (bit flips, truncation, garbage) against ``read_log``'s contract;
- children that run the real runner and report progress (SIGKILL / SIGINT / SIGTERM);
- memory and open-file probes from ``/proc/self``.

Run as a script (``python reliability_lib.py worker``) it is the worker.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import random
import select
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import traceback
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve()
MODELS = {"two_link_arm": ROOT / "models" / "two_link_arm.xml",
          "mass_on_car": ROOT / "models" / "mass_on_car.xml"}
PYTHON = sys.executable
HARNESS = [PYTHON, "-m", "el_harness"]
# A normal request (PyMJCF parse + compile + 16-state cross-check, or a resolve plus a run of
# at most 2000 physics steps) takes < 0.3 s here; 20 s is a 60x margin for the noisy VM, far
# below what "hung" means for a user.
REQUEST_TIMEOUT = 20.0
# Worker start-up: imports (numba, dm_control) and the first compiled calls from numba's cache
# take 3-8 s on this VM; 120 s only guards against a start-up that never finishes.
START_TIMEOUT = 120.0


# --- /proc probes -----------------------------------------------------------------------------

def proc_status(pid: int | str = "self") -> dict[str, int]:
    """VmRSS / VmHWM / VmSize of a process in kB (Linux)."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM", "VmSize"):
            out[key] = int(rest.split()[0])
    return out


def reset_peak_rss() -> bool:
    """Resets VmHWM to the current RSS (``/proc/self/clear_refs``); False where not allowed."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


# --- the worker -------------------------------------------------------------------------------

class Worker:
    """A restartable child process answering one JSON request at a time.

    Requests go on the child's stdin, answers come on a dedicated pipe (MuJoCo prints its
    warnings on stdout, which would corrupt the protocol). ``submit`` returns
    ``("ok", answer)``, ``("crashed", {"signal"|"returncode": ...})`` when the child died
    (segfault, abort, exit) or ``("hung", {})`` after ``timeout``; in both bad cases the
    child is killed and a fresh one started for the next request.
    """

    def __init__(self, workdir: Path, timeout: float = REQUEST_TIMEOUT):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.timeout = timeout
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self._buf = b""

    def start(self) -> None:
        r, w = os.pipe()
        env = {**os.environ, "RELIABILITY_ANSWER_FD": str(w), "MUJOCO_GL": "disable"}
        self._stderr = open(self.workdir / f"worker-{self.restarts}.stderr", "wb")
        self.proc = subprocess.Popen([PYTHON, str(HERE), "worker"], cwd=self.workdir, stdin=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, stderr=self._stderr, pass_fds=(w,), env=env)
        os.close(w)
        self._fd = r
        self._buf = b""
        status, answer = self._answer(START_TIMEOUT)
        if status != "ok" or answer.get("ready") is not True:
            raise RuntimeError(f"worker did not start ({status}: {answer}); see {self._stderr.name}")

    def submit(self, request: dict) -> tuple[str, dict]:
        if self.proc is None:
            self.start()
        try:
            self.proc.stdin.write((json.dumps(request) + "\n").encode())
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            pass  # died already: _answer sees EOF
        status, answer = self._answer(self.timeout)
        if status != "ok":
            self._replace()
        return status, answer

    def _answer(self, timeout: float) -> tuple[str, dict]:
        deadline = time.monotonic() + timeout
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return "hung", {}
            ready, _, _ = select.select([self._fd], [], [], left)
            if not ready:
                return "hung", {}
            chunk = os.read(self._fd, 1 << 16)
            if not chunk:  # the child closed the pipe: it died
                rc = self.proc.wait(timeout=30)
                return "crashed", ({"signal": signal.Signals(-rc).name} if rc < 0 else {"returncode": rc})
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return "ok", json.loads(line)

    def _replace(self) -> None:
        self.close()
        self.restarts += 1

    def close(self) -> None:
        if self.proc is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait(timeout=30)
            os.close(self._fd)
            self._stderr.close()
            self.proc = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def one_line(message: str) -> bool:
    return bool(message.strip()) and "\n" not in message and "\r" not in message


def _classify_error(exc: BaseException) -> dict:
    from el_harness.errors import HarnessError

    msg = str(exc)
    if isinstance(exc, HarnessError):
        if one_line(msg):
            return {"outcome": "rejected", "type": type(exc).__name__, "message": msg}
        return {"outcome": "bad_error", "type": type(exc).__name__, "message": msg,
                "why": "HarnessError message is not one non-empty line"}
    return {"outcome": "bad_error", "type": type(exc).__name__, "message": msg[:500],
            "why": "not a HarnessError", "traceback": traceback.format_exc()[-3000:]}


def _crosscheck(plant, seed: int = 0) -> str | None:
    """The harness's own dynamics cross-check (``harness validate``) on 16 states.
    Returns None when engine and twin agree, else the first disagreement."""
    from el_harness.validate import crosscheck

    qpos, qvel, qacc = crosscheck.sample_states(plant, 16, seed)
    s = crosscheck.engine_samples(plant, qpos, qvel, qacc)
    for c in crosscheck.compare(plant, s):
        if not c.within_tolerance:
            return f"{c.name}: relative error {c.max_rel_error:.3g} > {c.tolerance:g}"
    return None


def _actuation_check(plant, seed: int = 0) -> str | None:
    """What the runner relies on and the cross-check does not test: qfrc_actuator == ctrl on
    the actuated dofs. Returns None when it holds, else how it fails."""
    import mujoco
    import numpy as np

    model = plant.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    for _ in range(4):
        data.qpos[:] = rng.uniform(-1, 1, model.nq)
        data.qvel[:] = rng.uniform(-1, 1, model.nv)
        ctrl = rng.uniform(-1e3, 1e3, model.nu)
        data.ctrl[:] = ctrl
        mujoco.mj_forward(model, data)
        want = np.zeros(model.nv)
        for a in range(model.nu):
            want[model.jnt_dofadr[model.actuator_trnid[a, 0]]] += ctrl[a]
        # Exact: a gear-1 motor's force is ctrl times 1.0.
        if not np.array_equal(data.qfrc_actuator, want):
            return f"qfrc_actuator {data.qfrc_actuator.tolist()} != ctrl on the dofs {want.tolist()}"
    return None


def handle_mjcf(req: dict) -> dict:
    """Loads a (mutated) MJCF with ``load_plant`` and cross-checks what loaded.

    Outcomes: ``rejected`` (one-line HarnessError at load), ``accepted`` (loads, the
    cross-check agrees, actuation is exact), ``detected`` (loads, and the harness's
    cross-check reports the disagreement, as ``harness validate`` does with exit 1),
    ``silent`` (loads, the harness's cross-check agrees, but the actuation the runner relies
    on is wrong: nothing in the harness would notice), ``bad_error`` (another exception, or a
    message that is not one line).
    """
    from el_harness.errors import HarnessError
    from el_harness.sim.plant import load_plant

    try:
        plant = load_plant(req["model"], mjcf_path=req["path"])
    except BaseException as exc:  # noqa: BLE001 - classified, not swallowed
        return _classify_error(exc)
    try:
        why = _crosscheck(plant)
    except HarnessError as exc:
        if not one_line(str(exc)):
            return _classify_error(exc)
        return {"outcome": "detected", "message": f"the cross-check raised {type(exc).__name__}: {exc}"}
    except BaseException as exc:  # noqa: BLE001
        return {**_classify_error(exc), "stage": "cross-check"}
    if why is not None:
        return {"outcome": "detected", "message": f"the cross-check reports: {why}"}
    why = _actuation_check(plant)
    if why is not None:
        return {"outcome": "silent", "message": f"loaded and cross-checked, but actuation is wrong: {why}"}
    return {"outcome": "accepted"}


MAX_RUN_STEPS = 2000
"""Physics steps an accepted fuzzed scenario is run for (a few ms of wall time)."""


def handle_scenario(req: dict) -> dict:
    """Resolves a raw scenario; with ``run``, runs an accepted one for a few steps."""
    import dataclasses

    from el_harness.sim import runner, scenario

    raw = json.loads(req["raw"], parse_constant=lambda c: {"NaN": math.nan, "Infinity": math.inf,
                                                            "-Infinity": -math.inf}[c])
    try:
        sc = scenario.resolve(raw, "fuzz")
    except BaseException as exc:  # noqa: BLE001
        return {**_classify_error(exc), "stage": "resolve"}
    if not req.get("run"):
        return {"outcome": "accepted", "stage": "resolve"}
    out_dir = Path(req["out_dir"])
    duration = min(sc.duration, MAX_RUN_STEPS * sc.timestep)
    duration = max(duration, sc.timestep)
    sc = dataclasses.replace(sc, duration=duration)
    try:
        res = runner.run(sc, req.get("backend", "engine"), out_dir=out_dir)
    except BaseException as exc:  # noqa: BLE001
        info = {**_classify_error(exc), "stage": "run"}
        info["logs"] = log_claims(out_dir)
        return info
    return {"outcome": "accepted", "stage": "run", "status": res.status, "logs": log_claims(out_dir)}


def log_claims(out_dir: Path) -> list[dict]:
    """Every log file under ``out_dir`` with the status its run record claims (None: no record)."""
    from el_harness.errors import LogError
    from el_harness.log import read_summary

    out = []
    for p in sorted(Path(out_dir).glob("*.mcap*")):
        status = None
        if p.suffix == ".mcap":
            try:
                run = read_summary(p)["metadata"].get("run")
                status = run.get("status") if run else None
            except LogError as e:
                status = f"unreadable: {e}"
        out.append({"file": p.name, "status": status})
    return out


def _warm_runs() -> None:
    import dataclasses

    from el_harness.sim import runner, scenario

    sc = scenario.load("arm-nfctsm", ["logging.enabled=false"])
    runner.run(dataclasses.replace(sc, duration=10 * sc.timestep), "engine")


def worker_main() -> None:
    fd = int(os.environ["RELIABILITY_ANSWER_FD"])
    out = os.fdopen(fd, "w", buffering=1)
    # Warm-up: imports and numba's compiled kernels (from its cache, or compiled here under
    # START_TIMEOUT), so requests are timed on a warm process: the cross-check, and the engine
    # loop scenario requests run (a first engine run on a cold cache took 16.7 s on this VM, and
    # more with another job running, against a 20 s request timeout).
    handle_mjcf({"model": "two_link_arm", "path": str(MODELS["two_link_arm"])})
    _warm_runs()
    out.write(json.dumps({"ready": True}) + "\n")
    for line in sys.stdin:
        req = json.loads(line)
        t0 = time.perf_counter()
        kind = req["kind"]
        if kind == "mjcf":
            ans = handle_mjcf(req)
        elif kind == "scenario":
            ans = handle_scenario(req)
        elif kind == "sweep":
            ans = handle_sweep(req)
        elif kind == "crash":  # self-test of the crash detection
            os.kill(os.getpid(), signal.SIGSEGV)
            ans = {}
        elif kind == "hang":  # self-test of the hang detection
            time.sleep(3600)
            ans = {}
        else:
            ans = {"outcome": "bad_request"}
        ans["seconds"] = time.perf_counter() - t0
        out.write(json.dumps(ans, default=str) + "\n")


# --- malformed MJCF ---------------------------------------------------------------------------

NASTY_VALUES = ["", " ", "nan", "NaN", "inf", "-inf", "-1", "0", "-0", "1e308", "-1e308", "1e-320",
                "1e400", "abc", "1 2", "1 2 3 4 5 6 7 8 9 10 11 12", "0x10", "1,2,3", "true", "none",
                "9" * 400, "-1e-3", "1e10", "1e11", "\u00e9", "&amp;", "q1", "link1", "0 0 0", "0 0 1",
                "1 0 0", "0 -1 0", "slide", "hinge", "ball", "free", "RK4", "Euler", "implicit",
                "disable", "enable", "1 nan 0", "0 0 -inf", "-5", "5", "100", "1e-9 1e-9 1e-9"]
ATTRIBUTE_NAMES = ["mass", "pos", "quat", "euler", "axisangle", "damping", "armature", "stiffness",
                   "frictionloss", "springref", "gear", "ctrlrange", "ctrllimited", "forcerange",
                   "forcelimited", "range", "limited", "type", "axis", "margin", "density", "viscosity",
                   "wind", "magnetic", "timestep", "integrator", "gravity", "name", "class", "childclass",
                   "diaginertia", "fullinertia", "size", "fromto", "contype", "conaffinity", "ref",
                   "actuatorfrclimited", "actuatorfrcrange", "gainprm", "biasprm", "dyntype",
                   "bogus_attribute", "inertiafromgeom", "angle", "file", "joint", "kp", "kv"]
ELEMENT_PALETTE = [
    "<joint/>", '<joint type="free"/>', '<joint name="extra" type="hinge" axis="0 -1 0"/>',
    '<joint type="slide" axis="1 0 0"/>', "<freejoint/>",
    '<body name="extra_body"><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>',
    '<body><joint type="hinge"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>',
    '<geom size="0.1"/>', '<geom type="sphere" size="0.2" mass="3"/>', '<site name="s2"/>',
    '<inertial pos="0 0 0" mass="2" diaginertia="1 1 1"/>', '<motor joint="q1"/>', '<motor joint="x"/>',
    '<position joint="q1" kp="10"/>', '<velocity joint="s" kv="1"/>', '<general joint="q2"/>',
    '<flag gravity="disable"/>', '<flag passive="disable"/>', '<flag actuation="disable"/>',
    '<flag contact="enable"/>', '<flag constraint="disable"/>',
    '<option density="1.2" viscosity="0.1"/>', '<option wind="1 0 0"/>',
    '<include file="missing_file.xml"/>', "<unknown_tag/>",
    '<equality><joint joint1="q1" joint2="q2"/></equality>',
    '<equality><joint joint1="x" joint2="s"/></equality>',
    '<tendon><fixed name="t"><joint joint="q1" coef="1"/></fixed></tendon>',
    '<contact><pair geom1="link1_geom" geom2="link2_geom"/></contact>',
    '<keyframe><key qpos="1 2 3"/></keyframe>', '<size memory="1K"/>', '<size memory="-1"/>',
    '<compiler angle="degree"/>', '<compiler inertiafromgeom="true"/>',
    '<default><joint damping="3"/></default>', '<default class="arm"><joint armature="1"/></default>',
    '<sensor><jointpos joint="q1"/></sensor>', '<light/>', '<camera/>', "<body/>",
    '<replicate count="3"><geom size="0.1"/></replicate>', '<frame pos="1 0 0"/>',
]

# Targeted mutations: elements and attributes where MJCF allows them, so that many mutants
# compile and the harness's own checks (not MuJoCo's parser) have to catch what is wrong.
TARGETED_ELEMENTS = {
    "option": ['<flag gravity="disable"/>', '<flag contact="enable"/>', '<flag constraint="disable"/>',
               '<flag actuation="disable"/>', '<flag spring="disable"/>', '<flag damper="disable"/>',
               '<flag limit="disable"/>', '<flag frictionloss="disable"/>', '<flag eulerdamp="disable"/>',
               '<flag autoreset="disable"/>', '<flag override="enable"/>', '<flag clampctrl="disable"/>'],
    "body": ['<joint name="extra" type="hinge" axis="0 -1 0"/>', '<joint type="slide" axis="1 0 0"/>',
             '<geom size="0.1"/>', '<geom type="sphere" size="0.2" mass="3"/>', '<site name="s2"/>',
             '<body name="extra_body" pos="0.5 0 0"><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>',
             '<body pos="0 0 0.3"><inertial pos="0 0 0" mass="0.5" diaginertia="0.1 0.1 0.1"/></body>',
             '<body pos="0.3 0 0" gravcomp="1"><inertial pos="0 0 0" mass="0.5" diaginertia="0.1 0.1 0.1"/></body>',
             '<freejoint/>', '<camera/>', '<light/>', '<frame pos="0.1 0 0"/>'],
    "worldbody": ['<geom size="0.1"/>', '<geom type="plane" size="5 5 0.1"/>', '<site name="w"/>',
                  '<body name="free_body" pos="0 0 2"><freejoint/><inertial pos="0 0 0" mass="1" '
                  'diaginertia="1 1 1"/></body>', '<body name="static" pos="0 0 -1"><geom size="0.1"/></body>'],
    "mujoco": ['<equality><joint joint1="q1" joint2="q2"/></equality>',
               '<equality><joint joint1="x" joint2="s"/></equality>',
               '<tendon><fixed name="t"><joint joint="q1" coef="1"/></fixed></tendon>',
               '<tendon><fixed name="t" stiffness="3"><joint joint="s" coef="1"/></fixed></tendon>',
               '<tendon><fixed name="t" damping="3"><joint joint="x" coef="1"/></fixed></tendon>',
               '<contact><pair geom1="link1_geom" geom2="link2_geom"/></contact>',
               '<contact><pair geom1="car_geom" geom2="mass_geom"/></contact>',
               '<actuator><motor joint="q1"/></actuator>', '<actuator><motor joint="s"/></actuator>',
               '<actuator><position joint="q2" kp="10"/></actuator>',
               '<sensor><jointpos joint="q1"/></sensor>', '<size memory="1K"/>', '<size memory="10M"/>',
               '<compiler angle="degree"/>', '<compiler inertiafromgeom="true"/>',
               '<option density="1.2"/>', '<option viscosity="0.1"/>', '<option wind="1 0 0"/>',
               '<keyframe><key qpos="1 2"/></keyframe>', '<visual><global offwidth="2"/></visual>',
               '<statistic meansize="0.1"/>', '<custom><numeric name="n" data="1"/></custom>'],
    "actuator": ['<motor joint="q1"/>', '<motor joint="x"/>', '<position joint="q1" kp="10"/>',
                 '<velocity joint="s" kv="1"/>', '<general joint="q2"/>', '<damper joint="q1" kv="1" ctrlrange="0 1"/>'],
    "default": ['<joint damping="3"/>', '<joint armature="1"/>', '<joint frictionloss="1"/>',
                '<joint range="-1 1"/>', '<joint stiffness="5"/>', '<geom contype="1" conaffinity="1"/>',
                '<motor gear="2"/>', '<motor ctrlrange="-1 1"/>', '<motor forcerange="-1 1"/>'],
}
TAG_ATTRIBUTES = {
    "joint": {"damping": ["0.5", "-1", "nan", "1e10"], "armature": ["0.1", "-0.1", "nan", "inf"],
              "stiffness": ["1e-6", "3", "-2"], "frictionloss": ["0.5", "-1"], "range": ["-1 1", "-100 100", "1 -1"],
              "limited": ["true", "false", "auto"], "springref": ["0.3", "nan"], "ref": ["0.2"],
              "margin": ["0.1"], "actuatorfrcrange": ["-1 1"], "actuatorfrclimited": ["true"],
              "actuatorgravcomp": ["true"], "axis": ["0 1 0", "0 0 1", "1 0 0", "0 -1 1e-13", "nan 0 0"],
              "pos": ["0.1 0 0", "0 0 0.1", "nan 0 0"], "type": ["slide", "hinge", "ball", "free"],
              "dampingpoly": ["1 2"], "stiffnesspoly": ["1 2"], "springdamper": ["0.1 1"]},
    "body": {"pos": ["1e-13 0 0", "0 0 0.2", "0.5 0 0", "nan 0 0", "1e300 0 0", "1 0 1e-13"],
             "quat": ["0 1 0 0", "1 0 0 1", "nan 1 0 0", "0 0 0 0"], "euler": ["0 0.1 0", "0.1 0 0"],
             "gravcomp": ["1", "0.5", "-1"], "mocap": ["true"]},
    "inertial": {"mass": ["0", "-1", "1e-300", "1e300", "nan", "2"],
                 "pos": ["1 0 1e-6", "0 0 0", "nan 0 0", "0.5 0.1 0"],
                 "diaginertia": ["0 0 0", "1 1 1", "-1 1 1", "1e-9 1e-9 nan", "1 2 4"],
                 "fullinertia": ["1 1 1 0 0 0", "1 1 1 2 0 0"], "quat": ["0 1 0 0", "1 1 0 0"]},
    "option": {"timestep": ["0", "-1e-3", "nan", "inf", "1e-300", "1e3"], "gravity": ["0 0 -inf", "nan 0 0",
               "0 0 9.81", "1 0 -9.81", "0 0 -1e300", "0 0 0"], "integrator": ["RK4", "Euler", "implicit",
               "implicitfast"], "density": ["1.2", "-1"], "viscosity": ["0.1", "-1"], "wind": ["1 0 0"],
               "magnetic": ["0 0 1"], "o_margin": ["0.1"], "cone": ["elliptic"], "jacobian": ["sparse"],
               "noslip_iterations": ["5"], "iterations": ["0"], "tolerance": ["0"]},
    "flag": {k: ["enable", "disable"] for k in ("gravity", "contact", "constraint", "actuation", "spring",
                                                "damper", "limit", "frictionloss", "equality", "eulerdamp",
                                                "autoreset", "override", "energy", "clampctrl", "refsafe",
                                                "filterparent", "sensor", "fwdinv", "invdiscrete")},
    "motor": {"gear": ["2", "-1", "1 0 0 0 0 1", "nan", "0"], "ctrlrange": ["-1 1", "1 -1"],
              "ctrllimited": ["true", "false", "auto"], "forcerange": ["-1 1"], "forcelimited": ["true"],
              "joint": ["q1", "q2", "x", "s", "nope"], "class": ["bogus"]},
    "geom": {"contype": ["1"], "conaffinity": ["1"], "mass": ["1", "-1"], "density": ["1000", "-1"],
             "size": ["0", "-1", "nan"], "type": ["box", "sphere", "mesh"], "group": ["3"], "margin": ["1"]},
    "compiler": {"angle": ["degree", "radian"], "inertiafromgeom": ["true", "auto", "false"],
                 "autolimits": ["false", "true"], "balanceinertia": ["true"], "boundmass": ["1"],
                 "boundinertia": ["1"], "settotalmass": ["3"], "discardvisual": ["true"]},
    "key": {"qpos": ["1 2 3", "nan nan"], "qvel": ["1"], "time": ["nan"]},
    "site": {"pos": ["nan 0 0", "5 5 5"], "size": ["-1"]},
}


def _mutate_targeted(root: ET.Element, rng: random.Random) -> str:
    els = _elements(root)
    if rng.random() < 0.5:
        cands = [e for _, e in els if e.tag in TARGETED_ELEMENTS]
        if cands:
            el = rng.choice(cands)
            new = ET.fromstring(rng.choice(TARGETED_ELEMENTS[el.tag]))
            el.insert(rng.randrange(len(el) + 1), new)
            return f"element {ET.tostring(new, encoding='unicode').strip()} inserted under <{el.tag}>"
    cands = [e for _, e in els if e.tag in TAG_ATTRIBUTES]
    if not cands:
        return "no target"
    el = rng.choice(cands)
    key = rng.choice(sorted(TAG_ATTRIBUTES[el.tag]))
    old = el.attrib.get(key)
    el.attrib[key] = rng.choice(TAG_ATTRIBUTES[el.tag][key])
    return f"attribute {el.tag}.{key}: {old!r} -> {el.attrib[key]!r}"


def _elements(root: ET.Element) -> list[tuple[ET.Element | None, ET.Element]]:
    out = []
    stack = [(None, root)]
    while stack:
        parent, el = stack.pop()
        out.append((parent, el))
        stack.extend((el, c) for c in el)
    return out


def _perturb_number_list(value: str, rng: random.Random) -> str:
    parts = value.split()
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        return rng.choice(NASTY_VALUES)
    if not nums:
        return rng.choice(NASTY_VALUES)
    i = rng.randrange(len(nums))
    op = rng.randrange(8)
    if op == 0:
        nums[i] = -nums[i] if nums[i] else -1.0
    elif op == 1:
        nums[i] *= rng.choice([1e-12, 1e-3, 0.5, 2.0, 1e3, 1e12, 1e300])
    elif op == 2:
        nums[i] = rng.choice([math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324])
    elif op == 3:
        nums[i] += rng.uniform(-1, 1)
    elif op == 4:
        nums.append(rng.uniform(-2, 2))
    elif op == 5 and len(nums) > 1:
        nums.pop(i)
    else:
        nums[i] += rng.choice([1e-12, -1e-12, 1e-6])
    return " ".join(repr(x) if math.isfinite(x) else str(x) for x in nums)


def _mutate_attribute(root: ET.Element, rng: random.Random) -> str:
    els = [(p, e) for p, e in _elements(root)]
    parent, el = rng.choice(els)
    op = rng.randrange(4)
    if el.attrib and op < 3:
        key = rng.choice(sorted(el.attrib))
        if op == 0:
            old = el.attrib[key]
            el.attrib[key] = _perturb_number_list(old, rng)
            return f"attribute {el.tag}.{key}: {old!r} -> {el.attrib[key]!r}"
        if op == 1:
            old = el.attrib[key]
            el.attrib[key] = rng.choice(NASTY_VALUES)
            return f"attribute {el.tag}.{key}: {old!r} -> {el.attrib[key]!r}"
        del el.attrib[key]
        return f"attribute {el.tag}.{key} deleted"
    key = rng.choice(ATTRIBUTE_NAMES)
    value = rng.choice(NASTY_VALUES) if rng.random() < 0.6 else repr(rng.uniform(-3, 3))
    el.attrib[key] = value
    return f"attribute {el.tag}.{key} = {value!r} added"


def _mutate_element(root: ET.Element, rng: random.Random) -> str:
    els = _elements(root)
    parent, el = rng.choice(els)
    op = rng.randrange(5)
    if op == 0 and parent is not None:
        parent.remove(el)
        return f"element <{el.tag} {el.attrib.get('name', '')}> deleted"
    if op == 1 and parent is not None:
        parent.insert(list(parent).index(el), copy.deepcopy(el))
        return f"element <{el.tag} {el.attrib.get('name', '')}> duplicated"
    if op == 2 and parent is not None:
        _, target = rng.choice(els)
        if target is not el and el not in [e for _, e in _elements(el)][1:] and target not in \
                [e for _, e in _elements(el)]:
            parent.remove(el)
            target.append(el)
            return f"element <{el.tag}> moved under <{target.tag}>"
    if op == 3:
        new = ET.fromstring(rng.choice(ELEMENT_PALETTE))
        el.insert(rng.randrange(len(el) + 1), new)
        return f"element {ET.tostring(new, encoding='unicode')} inserted under <{el.tag}>"
    old = el.tag
    el.tag = rng.choice(["body", "joint", "geom", "site", "inertial", "motor", "option", "flag",
                         "worldbody", "actuator", "default", "bogus"])
    return f"element <{old}> renamed <{el.tag}>"


def _mutate_bytes(text: bytes, rng: random.Random) -> tuple[bytes, str]:
    b = bytearray(text)
    op = rng.randrange(6)
    pos = rng.randrange(len(b))
    if op == 0:
        bit = rng.randrange(8)
        b[pos] ^= 1 << bit
        return bytes(b), f"bit {bit} of byte {pos} flipped"
    if op == 1:
        c = rng.choice(b'<>"\'&=/ \x00\xff\n-.0123456789e')
        b[pos] = c
        return bytes(b), f"byte {pos} set to {bytes([c])!r}"
    if op == 2:
        n = rng.randint(1, 40)
        del b[pos:pos + n]
        return bytes(b), f"{n} bytes deleted at {pos}"
    if op == 3:
        n = rng.randint(1, 80)
        b[pos:pos] = b[pos:pos + n]
        return bytes(b), f"{n} bytes duplicated at {pos}"
    if op == 4:
        return bytes(b[:pos]), f"truncated at {pos}"
    junk = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
    b[pos:pos] = junk
    return bytes(b), f"{len(junk)} random bytes inserted at {pos}"


def mjcf_mutants(model: str, n: int, seed: int):
    """``n`` seeded mutants of a model's MJCF: yields (index, kind, description, bytes).

    One quarter each (1-3 mutations, mostly 1): byte mutations of the file; attribute
    mutations (perturbed numbers, nasty values, deleted / added attributes); element mutations
    (deleted, duplicated, moved, inserted from a palette of MJCF elements, renamed); targeted
    mutations (elements and attributes placed where MJCF allows them, so the mutant often
    compiles and the harness's own checks have to catch it).
    """
    original = MODELS[model].read_bytes()
    for i in range(n):
        rng = random.Random(f"{model}-{seed}-{i}")
        kind = ("bytes", "attribute", "element", "targeted")[i % 4]
        steps = []
        count = rng.choices((1, 2, 3), weights=(6, 3, 1))[0]
        if kind == "bytes":
            data = original
            for _ in range(count):
                data, what = _mutate_bytes(data, rng)
                steps.append(what)
        else:
            root = ET.fromstring(original)
            for _ in range(count):
                mutate = {"attribute": _mutate_attribute, "element": _mutate_element,
                          "targeted": _mutate_targeted}[kind]
                steps.append(mutate(root, rng))
            data = ET.tostring(root)
        yield i, kind, "; ".join(steps), data


def mjcf_campaign(n_per_model: int, seed: int, workdir: Path, progress=None) -> dict:
    """Loads ``n_per_model`` mutants of each model in a restartable worker; counts outcomes
    (see ``handle_mjcf``; ``crashed``: the worker died, ``hung``: no answer in time).

    Returns {"counts": {outcome: n}, "by_kind": ..., "failures": [every mutant that was not
    accepted, rejected or detected, kept on disk], "examples": some messages, "seconds"}.
    """
    workdir = Path(workdir)
    mdir = workdir / "mutants"
    mdir.mkdir(parents=True, exist_ok=True)
    counts = {k: 0 for k in ("accepted", "rejected", "detected", "silent", "bad_error", "crashed", "hung")}
    by_kind: dict[str, dict[str, int]] = {}
    failures, examples = [], {}
    t0 = time.perf_counter()
    with Worker(workdir / "worker") as w:
        w.start()
        total = 0
        for model in MODELS:
            for i, kind, what, data in mjcf_mutants(model, n_per_model, seed):
                path = mdir / f"{model}-{seed}-{i}.xml"
                path.write_bytes(data)
                status, ans = w.submit({"kind": "mjcf", "model": model, "path": str(path)})
                outcome = ans.get("outcome", "bad_error") if status == "ok" else status
                counts[outcome] = counts.get(outcome, 0) + 1
                by_kind.setdefault(kind, {}).setdefault(outcome, 0)
                by_kind[kind][outcome] += 1
                if outcome in ("accepted", "rejected", "detected"):
                    if outcome in ("rejected", "detected") and len(examples) < 16:
                        examples.setdefault(ans["message"][:60], f"{what}: {ans['message'][:200]}")
                    path.unlink()
                else:
                    failures.append({"mutant": str(path), "model": model, "kind": kind, "mutation": what,
                                     "outcome": outcome, **{k: v for k, v in ans.items() if k != "seconds"}})
                total += 1
                if progress:
                    progress(total)
        restarts = w.restarts
    return {"counts": counts, "by_kind": by_kind, "failures": failures, "examples": list(examples.values()),
            "restarts": restarts, "seconds": time.perf_counter() - t0}


# --- malformed scenarios ----------------------------------------------------------------------

def _random_value(rng: random.Random, depth: int = 0):
    kind = rng.randrange(11 if depth < 2 else 8)
    if kind == 0:
        return rng.choice([0, 1, -1, 2, 3, 7, 10**6, 2**31, 2**63 - 1, -(2**63), 10**30])
    if kind in (1, 2):
        return rng.choice([0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, 5e-324, 1e300, -1e300, 1e10, 1.0000001e10,
                           math.nan, math.inf, -math.inf, 0.999999, 1e-9, 2.0, 1e5, rng.uniform(-10, 10)])
    if kind == 3:
        return rng.choice(["", "abc", "1.0", "nan", "inf", "Euler", "sinusoid", "noise", "step",
                           "corrected", "nfctsm", "two_link_arm", "x" * 300, "\u00e9", "none"])
    if kind == 4:
        return rng.choice([True, False])
    if kind in (5, 6, 7):
        # a value that has the right type for most keys, off range
        return rng.choice([-1.0, 0.0, 1e12, -1e12, math.nan, math.inf, 1e-12, 3.0, 0.1, 10.0])
    if kind in (8, 9):
        return [_random_value(rng, depth + 1) for _ in range(rng.choice([0, 1, 2, 2, 3, 5]))]
    return {rng.choice(["name", "kind", "q", "x", "law", "amplitude"]): _random_value(rng, depth + 1)
            for _ in range(rng.randint(0, 2))}


def _paths(table: dict, prefix=()):
    for k, v in table.items():
        yield prefix + (k,), v
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))
        elif isinstance(v, list):
            for i, item in enumerate(v):
                if isinstance(item, dict):
                    yield from _paths(item, prefix + (k, i))


def _get(table, path):
    for p in path:
        table = table[p]
    return table


# Keys the scenario format has, by table, so mutations also hit keys a file may omit.
SCENARIO_KEYS = {
    "simulation": ["duration", "timestep", "control_period", "integrator", "method", "rtol", "atol",
                   "u_guard"],
    "logging": ["rate_hz", "enabled"],
    "disturbance": ["kind", "amplitude", "omega", "phase", "bias", "t_step", "bandwidth", "tones", "seed",
                    "u_max", "mismatch", "sensor_noise", "extra"],
    "disturbance.sensor_noise": ["q_std", "qvel_std", "bandwidth", "tones", "seed"],
    "disturbance.mismatch": ["mass_scale", "payload_mass", "alpha", "k", "d"],
    "model": ["name", "mass_scale", "payload_mass", "alpha", "k", "d"],
    "initial": ["qpos", "qvel"],
    "reference": ["kind", "amplitude", "omega", "phase", "offset"],
    "controller": ["law", "k1", "k2", "k3", "k4", "gamma1", "gamma2", "p1", "p2", "epsilon", "variant",
                   "rho0", "rho_T", "kappa", "Tf", "psi0", "psi_inf", "decay", "psi1_scale", "kp", "kd"],
}


def base_scenarios() -> dict[str, dict]:
    from el_harness.sim import scenario

    return {name: scenario.load_file(path) for name, path in scenario.registered().items()}


def scenario_mutant(base: dict, rng: random.Random) -> tuple[dict, str]:
    """One to three seeded mutations of a raw scenario: a value replaced by a random TOML value
    (any type, off range, non-finite), a key added (known or unknown), a key or table removed,
    a table replaced by a scalar, an extra disturbance component added."""
    raw = copy.deepcopy(base)
    steps = []
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(10)
        paths = list(_paths(raw))
        if op <= 3 and paths:
            path, _ = rng.choice(paths)
            parent = _get(raw, path[:-1])
            parent[path[-1]] = _random_value(rng)
            steps.append(f"{'.'.join(map(str, path))} = {parent[path[-1]]!r}"[:120])
        elif op <= 5:
            table_name = rng.choice(list(SCENARIO_KEYS))
            table = raw
            for part in table_name.split("."):
                nxt = table.setdefault(part, {})
                if not isinstance(nxt, dict):
                    break
                table = nxt
            else:
                key = rng.choice(SCENARIO_KEYS[table_name])
                table[key] = _random_value(rng)
                steps.append(f"{table_name}.{key} = {table[key]!r}"[:120])
        elif op == 6 and paths:
            path, _ = rng.choice(paths)
            del _get(raw, path[:-1])[path[-1]]
            steps.append(f"{'.'.join(map(str, path))} removed")
        elif op == 7:
            table = rng.choice(["meta", "model", "initial", "reference", "controller", "disturbance",
                                "simulation", "logging", "bogus"])
            raw[table] = _random_value(rng) if rng.random() < 0.7 else {"unknwn_key": 1}
            steps.append(f"[{table}] = {raw[table]!r}"[:120])
        elif op == 8:
            dist = raw.setdefault("disturbance", {})
            if isinstance(dist, dict):
                comp = {k: _random_value(rng) for k in rng.sample(
                    ["kind", "amplitude", "omega", "phase", "bias", "t_step", "bandwidth", "tones", "seed"], 3)}
                dist.setdefault("extra", []).append(comp) if isinstance(dist.get("extra", []), list) else None
                steps.append(f"[[disturbance.extra]] {comp!r}"[:120])
        else:
            table = rng.choice(list(SCENARIO_KEYS))
            top = raw.setdefault(table.split(".")[0], {})
            if isinstance(top, dict):
                key = rng.choice(["bogus", "durration", "timestpe", "gama1", "Kind", "qpos0", ""])
                top[key] = _random_value(rng)
                steps.append(f"{table.split('.')[0]}.{key!r} (unknown key) added")
    return raw, "; ".join(steps)


def _dumps(raw) -> str:
    return json.dumps(raw, allow_nan=True)


def scenario_campaign(n: int, seed: int, workdir: Path, run_fraction: float = 0.25, progress=None) -> dict:
    """``n`` mutated scenarios through ``scenario.resolve`` in the worker; a fraction of the
    accepted ones also run (engine, <= 2000 steps, logging to a fresh folder each).

    Every one must resolve or be rejected with a one-line HarnessError; a run must not raise
    anything but a one-line HarnessError, and a rejected run must leave no log whose run
    record claims ``completed``.
    """
    workdir = Path(workdir)
    bases = base_scenarios()
    names = sorted(bases)
    counts = {k: 0 for k in ("accepted", "rejected", "bad_error", "crashed", "hung", "ran",
                             "run_rejected", "run_rejected_with_log", "bad_log")}
    failures, examples, run_rejections = [], {}, {}
    t0 = time.perf_counter()
    with Worker(workdir / "worker") as w:
        w.start()
        for i in range(n):
            rng = random.Random(f"scenario-{seed}-{i}")
            name = rng.choice(names)
            raw, what = scenario_mutant(bases[name], rng)
            run = rng.random() < run_fraction
            out_dir = workdir / "runs" / str(i)
            status, ans = w.submit({"kind": "scenario", "raw": _dumps(raw), "run": run, "out_dir": str(out_dir)})
            outcome = ans.get("outcome", "bad_error") if status == "ok" else status
            record = {"base": name, "mutation": what, "outcome": outcome,
                      **{k: v for k, v in ans.items() if k != "seconds"}}
            if outcome == "accepted" and ans.get("stage") == "run":
                counts["ran"] += 1
            elif outcome == "rejected" and ans.get("stage") == "run":
                counts["run_rejected"] += 1
                counts["run_rejected_with_log"] += bool(ans.get("logs"))
                run_rejections.setdefault(ans["message"][:40], ans["message"][:200])
                if any(lg["status"] == "completed" for lg in ans.get("logs", [])):
                    counts["bad_log"] += 1
                    failures.append({**record, "why": "a rejected run left a log claiming completed"})
            counts[outcome] = counts.get(outcome, 0) + 1
            if outcome == "rejected" and len(examples) < 12:
                examples.setdefault(ans["message"][:40], f"{what}: {ans['message'][:200]}")
            if outcome not in ("accepted", "rejected"):
                failures.append(record)
            if progress:
                progress(i + 1)
        restarts = w.restarts
    return {"counts": counts, "failures": failures, "examples": list(examples.values()),
            "run_rejections": list(run_rejections.values()), "restarts": restarts,
            "seconds": time.perf_counter() - t0}


# --- malformed sweep files --------------------------------------------------------------------

BASE_SWEEP = {
    "base": "arm-computed-torque", "backend": "engine", "duration": 0.01, "log_rate_hz": 100.0,
    "collect": ["max_abs_error", "peak_abs_u"],
    "set": {"disturbance.kind": "sinusoid", "disturbance.amplitude": 1.0},
    "params": {"controller.kp": [50.0, 100.0], "controller.kd": {"start": 10.0, "stop": 30.0, "num": 3},
               "disturbance.omega": {"random": {"low": 0.5, "high": 5.0, "num": 2, "seed": 1}}},
}
SWEEP_KEYS = {"": ["base", "backend", "duration", "log_rate_hz", "scheduler", "workers", "batch_size",
                   "batch_threads", "collect", "plots", "set", "params"],
              "params": ["controller.kp", "controller.epsilon", "simulation.timestep", "logging.rate_hz",
                         "simulation.duration", "disturbance.seed", "model.mass_scale", "bogus.key", ""],
              "params.controller.kd": ["values", "start", "stop", "num", "log", "random", "stp"],
              "set": ["controller.kp", "logging.enabled", "simulation.timestep", "initial.qpos"]}
MAX_VALIDATED_RUNS = 64
"""A sweep spec with more runs is parsed but not validated (validate resolves every run)."""


def sweep_mutant(base: dict, rng: random.Random) -> tuple[dict, str]:
    raw = copy.deepcopy(base)
    steps = []
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(6)
        paths = list(_paths(raw))
        if op <= 2 and paths:
            path, _ = rng.choice(paths)
            parent = _get(raw, path[:-1])
            parent[path[-1]] = _random_value(rng)
            steps.append(f"{'.'.join(map(str, path))} = {parent[path[-1]]!r}"[:120])
        elif op == 3:
            where = rng.choice(list(SWEEP_KEYS))
            table = raw
            for part in ([where] if where.count(".") <= 0 and where else [] if not where else
                         ["params", where.split(".", 1)[1]]):
                nxt = table.setdefault(part, {})
                if not isinstance(nxt, dict):
                    break
                table = nxt
            else:
                key = rng.choice(SWEEP_KEYS[where])
                table[key] = _random_value(rng)
                steps.append(f"{where}.{key} = {table[key]!r}"[:120])
        elif op == 4 and paths:
            path, _ = rng.choice(paths)
            del _get(raw, path[:-1])[path[-1]]
            steps.append(f"{'.'.join(map(str, path))} removed")
        else:
            key = rng.choice(["num", "start", "stop", "values", "low", "high", "seed"])
            value = rng.choice([0, -1, 1, 2, 10**6, 10**12, 1.5, math.nan, math.inf, "x", [], [1, 1], True])
            params = raw.setdefault("params", {})
            if isinstance(params, dict):
                entry = params.setdefault("controller.kd", {"start": 1.0, "stop": 2.0, "num": 2})
                if isinstance(entry, dict):
                    target = entry["random"] if isinstance(entry.get("random"), dict) and rng.random() < 0.5 else entry
                    target[key] = value
                    steps.append(f"params.controller.kd.{key} = {value!r}")
    return raw, "; ".join(steps)


def handle_sweep(req: dict) -> dict:
    from el_harness.sweep import spec as sweepspec

    raw = json.loads(req["raw"], parse_constant=lambda c: {"NaN": math.nan, "Infinity": math.inf,
                                                            "-Infinity": -math.inf}[c])
    try:
        spec = sweepspec.parse(raw, None)
        runs = spec.runs() if math.prod(len(p.values) for p in spec.params) <= MAX_VALIDATED_RUNS else None
        if runs is not None:
            sweepspec.validate(spec, runs)
    except BaseException as exc:  # noqa: BLE001
        return _classify_error(exc)
    return {"outcome": "accepted", "validated": runs is not None}


def sweep_campaign(n: int, seed: int, workdir: Path, progress=None) -> dict:
    """``n`` mutants of a small valid sweep file through ``sweepspec.parse`` and ``validate``
    (specs of at most ``MAX_VALIDATED_RUNS`` runs) in the restartable worker."""
    workdir = Path(workdir)
    counts = {k: 0 for k in ("accepted", "rejected", "bad_error", "crashed", "hung", "validated")}
    failures, examples = [], {}
    t0 = time.perf_counter()
    with Worker(workdir / "worker") as w:
        w.start()
        status, ans = w.submit({"kind": "sweep", "raw": _dumps(BASE_SWEEP)})
        if status != "ok" or ans.get("outcome") != "accepted":
            raise RuntimeError(f"the base sweep file does not validate: {status} {ans}")
        for i in range(n):
            rng = random.Random(f"sweep-{seed}-{i}")
            raw, what = sweep_mutant(BASE_SWEEP, rng)
            status, ans = w.submit({"kind": "sweep", "raw": _dumps(raw)})
            outcome = ans.get("outcome", "bad_error") if status == "ok" else status
            counts[outcome] = counts.get(outcome, 0) + 1
            counts["validated"] += bool(ans.get("validated"))
            if outcome == "rejected" and len(examples) < 12:
                examples.setdefault(ans["message"][:40], f"{what}: {ans['message'][:200]}")
            if outcome not in ("accepted", "rejected"):
                failures.append({"mutation": what, "outcome": outcome, "raw": _dumps(raw)[:2000],
                                 **{k: v for k, v in ans.items() if k != "seconds"}})
            if progress:
                progress(i + 1)
        restarts = w.restarts
    return {"counts": counts, "failures": failures, "examples": list(examples.values()), "restarts": restarts,
            "seconds": time.perf_counter() - t0}


# --- log fuzzing ------------------------------------------------------------------------------

def same_log(a, b) -> bool:
    """Two LogData hold exactly the same data (bit for bit, NaN where NaN)."""
    import numpy as np

    if a.channels.keys() != b.channels.keys() or a.message_counts != b.message_counts:
        return False
    for topic, fields in a.channels.items():
        if fields.keys() != b.channels[topic].keys():
            return False
        for k, v in fields.items():
            w = b.channels[topic][k]
            if v.shape != w.shape or v.tobytes() != w.tobytes():
                return False
    return a.events == b.events and a.metadata == b.metadata and a.attachments == b.attachments


def _fuzz_one(raw: bytes, rng: random.Random) -> tuple[bytes, str]:
    buf = bytearray(raw)
    op = rng.randrange(10)
    n = len(buf)
    if op <= 3:
        pos = rng.randrange(n)
        bit = rng.randrange(8)
        buf[pos] ^= 1 << bit
        return bytes(buf), f"bit flip at {pos}"
    if op == 4:
        pos = rng.randrange(n)
        k = rng.randint(1, 64)
        buf[pos:pos + k] = bytes(rng.randrange(256) for _ in range(min(k, n - pos)))
        return bytes(buf), f"{k} random bytes at {pos}"
    if op == 5:
        cut = rng.randrange(n)
        return bytes(buf[:cut]), f"truncated at {cut}"
    if op == 6:
        cut = rng.randrange(n)
        return bytes(buf[:cut]) + raw[-rng.randint(1, 200):], f"truncated at {cut}, tail re-appended"
    if op == 7:
        pos = rng.randrange(n)
        k = rng.randint(1, 256)
        del buf[pos:pos + k]
        return bytes(buf), f"{k} bytes deleted at {pos}"
    if op == 8:
        pos = rng.randrange(n)
        k = rng.randint(1, 256)
        buf[pos:pos] = raw[rng.randrange(n):][:k]
        return bytes(buf), f"{k} bytes of the file inserted at {pos}"
    pos = rng.randrange(n)
    buf[pos] = rng.choice([0, 255, buf[pos] + 1 & 255, buf[pos] - 1 & 255])
    return bytes(buf), f"byte {pos} changed"


def fuzz_log(path: Path, n: int, seed: int, workdir: Path) -> dict:
    """``n`` damaged copies of a log through ``read_log`` and ``read_summary``.

    Counts: ``raised`` (LogError, one line, naming the file), ``identical`` (read, equal to
    the original exactly), ``silent`` (read, different: a silent short or wrong read),
    ``bad_error`` (another exception type, or a LogError message not one line).
    """
    from el_harness.errors import LogError
    from el_harness.log import read_log, read_summary

    raw = Path(path).read_bytes()
    original = read_log(path)
    bad = Path(workdir) / "fuzzed.mcap"
    counts = {"raised": 0, "identical": 0, "silent": 0, "bad_error": 0, "summary_raised": 0,
              "summary_read": 0, "summary_bad_error": 0}
    failures = []
    t0 = time.perf_counter()
    for i in range(n):
        rng = random.Random(f"log-{seed}-{i}")
        data, what = _fuzz_one(raw, rng)
        if data == raw:
            data, what = data + b"\0", what + " (no-op), one byte appended"
        bad.write_bytes(data)
        try:
            got = read_log(bad)
        except LogError as e:
            ok = one_line(str(e)) and str(bad) in str(e)
            counts["raised" if ok else "bad_error"] += 1
            if not ok:
                failures.append({"case": i, "mutation": what, "error": str(e)[:300]})
        except Exception as e:  # noqa: BLE001 - counted as a failure
            counts["bad_error"] += 1
            failures.append({"case": i, "mutation": what, "error": f"{type(e).__name__}: {str(e)[:300]}"})
        else:
            if same_log(got, original):
                counts["identical"] += 1
            else:
                counts["silent"] += 1
                failures.append({"case": i, "mutation": what, "error": "read back silently as different data"})
        try:
            read_summary(bad)
            counts["summary_read"] += 1
        except LogError as e:
            counts["summary_raised" if one_line(str(e)) else "summary_bad_error"] += 1
        except Exception as e:  # noqa: BLE001
            counts["summary_bad_error"] += 1
            failures.append({"case": i, "mutation": what, "error": f"read_summary {type(e).__name__}: {e}"})
    return {"counts": counts, "failures": failures, "seconds": time.perf_counter() - t0, "file_bytes": len(raw)}


# --- children that run the real runner --------------------------------------------------------

PROGRESS_CHILD = textwrap.dedent("""
    import sys
    from el_harness.sim import runner, scenario
    name, out_dir, duration = sys.argv[1], sys.argv[2], float(sys.argv[3])
    sc = scenario.load(name, sys.argv[4:], duration)
    print("start", flush=True)
    res = runner.run(sc, "engine", out_dir=out_dir,
                     progress=lambda f: print(repr(f * sc.duration), flush=True))
    print("done", res.status, flush=True)
""")


def progress_child(name: str, out_dir: Path, duration: float, overrides: list[str]) -> subprocess.Popen:
    """The real runner in a child that prints the sim time reached after every block
    (the runner's progress callback), flushed, on stdout. ``overrides``: KEY=VALUE."""
    return subprocess.Popen([PYTHON, "-c", PROGRESS_CHILD, name, str(out_dir), repr(duration), *overrides],
                            cwd=out_dir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": "disable"})


def read_progress(child: subprocess.Popen, until: float, deadline: float) -> float:
    """Reads the child's progress lines until sim time >= ``until``; returns the last one."""
    reported = -1.0
    while time.monotonic() < deadline:
        ready, _, _ = select.select([child.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = child.stdout.readline()
        if not line:
            break
        if line.startswith(("start", "done")):
            if line.startswith("done"):
                break
            continue
        reported = float(line)
        if reported >= until:
            break
    return reported


def wait_for_partial(out_dir: Path, timeout: float) -> Path | None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = list(Path(out_dir).glob("*.mcap.partial"))
        if found:
            return found[0]
        time.sleep(0.02)
    return None


# --- an independent engine loop (the oracle for divergence detection) -------------------------

def oracle_engine(sc, max_steps: int | None = None, after_guard: int = 100) -> dict:
    """The engine backend's loop re-done step by step in Python with the MuJoCo bindings and
    the same compiled controller (``closedloop.controller_eval``), not stopping at the guard.

    Returns the first physics step (index of the step whose state or input is bad) at which:
    ``guard`` |u| > u_guard at a control tick (before that step), ``nonfinite_u`` u or ż
    non-finite at a tick, ``boundary`` the law's margin <= 0, ``nonfinite_state`` q or q̇
    non-finite after the step (reported as step + 1, like ``warning`` and ``time``: the step
    has been taken), ``warning`` a MuJoCo warning, ``time`` the engine's time did not
    advance. None where it never happened within the horizon. Stops at the first of these
    except ``guard``, after which it goes on for ``after_guard`` control periods (to see where
    the state would have become non-finite had the guard not stopped the run).
    """
    import mujoco
    import numpy as np

    from el_harness.sim import closedloop as cl
    from el_harness.sim import runner

    nominal, true = runner.plants(sc)
    model = true.model
    data = mujoco.MjData(model)
    data.qpos[:] = sc.qpos0
    data.qvel[:] = sc.qvel0
    ny, nu, nv = sc.ny, model.nu, model.nv
    h, K = sc.timestep, sc.steps_per_control
    n_total = sc.physics_steps if max_steps is None else max_steps
    z = sc.law.initial_state(ny).astype(float)
    w = cl.work_scratch(runner.actuation(nominal), ny, z.shape[0], runner.layout_for(sc, true).nsig)
    u, zdot = w.out.u, w.out.zdot
    ctl = runner.controller_of(sc, nominal)
    dist = np.empty(nv)
    first = {k: None for k in ("guard", "nonfinite_u", "boundary", "nonfinite_state", "warning", "time")}
    umax_seen = 0.0
    for step in range(n_total):
        t = step * h
        cl.forces_eval(sc.forces.bias, sc.forces.steps, sc.forces.tones, t, dist)
        data.qfrc_applied[:] = dist
        if step % K == 0:
            margin = cl.controller_eval(ctl, t, data.qpos, data.qvel, z, w)
            if margin <= 0 and first["boundary"] is None:
                first["boundary"] = step
            if not (np.all(np.isfinite(u)) and np.all(np.isfinite(zdot))) and first["nonfinite_u"] is None:
                first["nonfinite_u"] = step
            if np.all(np.isfinite(u)):
                umax_seen = max(umax_seen, float(np.abs(u).max()))
                if np.abs(u).max() > sc.u_guard and first["guard"] is None:
                    first["guard"] = step
            data.ctrl[:] = u
            z = z + K * h * zdot
        warn0 = int(np.sum(data.warning.number))
        t_before = data.time
        mujoco.mj_step(model, data)
        if int(np.sum(data.warning.number)) != warn0 and first["warning"] is None:
            first["warning"] = step + 1
        if not data.time > t_before and first["time"] is None:
            first["time"] = step + 1
        if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))) and first["nonfinite_state"] is None:
            first["nonfinite_state"] = step + 1
        if (first["warning"] is not None or first["nonfinite_state"] is not None or first["time"] is not None
                or first["boundary"] is not None or first["nonfinite_u"] is not None):
            break  # the engine reset, the state is gone or the law is singular: nothing after is meaningful
        if first["guard"] is not None and step - first["guard"] >= after_guard * K:
            break
    return {**first, "steps_run": step + 1, "max_abs_u": umax_seen}


# --- helpers for tests ------------------------------------------------------------------------

def cli(*args, cwd=None, env=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([*HARNESS, *args], cwd=cwd or ROOT, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "MUJOCO_GL": "disable", **(env or {})})


def write_toml(path: Path, raw: dict) -> Path:
    """A raw scenario dict as TOML (enough of TOML for scenario tables)."""
    from el_harness.sim.scenario import to_toml

    path.write_text(to_toml(raw))
    return path


if __name__ == "__main__":
    if sys.argv[1:] == ["worker"]:
        worker_main()
    else:
        sys.exit(f"usage: {sys.argv[0]} worker")
