"""Scenarios: TOML files resolved against the one set of defaults, validated, compiled.

A scenario names the model (and its variant), the reference, the controller law with its
parameters (the paper's symbols), disturbances and model mismatch, the simulation settings
and logging. Every default lives here or in the dataclass it configures (law parameters in
``controllers/<law>.py``, model defaults in ``models/<name>.py``); ``resolve`` fills them in
and ``harness run --show-config`` prints the result. Unknown keys are errors that name the
key and suggest the nearest valid one (or, for a key the schema removed, say why). Registered scenarios are the files in
``harness/scenarios/`` (``harness list``).
"""

from __future__ import annotations

import codecs
import copy
import dataclasses
import difflib
import hashlib
import math
import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from el_harness import controllers
from el_harness import models
from el_harness.controllers import contract
from el_harness.models import contract as model_contract
from el_harness.sim import disturbances
from el_harness.errors import InputError, InvalidParameter
from el_harness.inputs import number, short, unknown_key

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

SIMULATION_DEFAULTS = {
    "duration": 10.0,        # s; the paper's figures' horizon (equations note, §1)
    "timestep": 1e-3,        # s; engine physics step
    "control_period": None,  # s; None = timestep. A whole multiple of the timestep.
    "integrator": "Euler",   # MuJoCo's default integrator
    "method": "Radau",       # stiff scipy solver for the engine-ode and analytic backends
    "rtol": 1e-6,
    "atol": 1e-8,
    "u_guard": 1e9,          # divergence guard |u|; far above the paper law's ~1e5–1e6 start spike
}
LOGGING_DEFAULTS = {"rate_hz": 1000.0, "enabled": True}
DISTURBANCE_KEYS = {"kind": "none", "amplitude": 0.0, "omega": 1.0, "phase": 0.0, "bias": 0.0,
                    "t_step": 0.0, "bandwidth": 20.0, "tones": 32, "seed": 0}
DISTURBANCE_TABLE_DEFAULTS = {**DISTURBANCE_KEYS, "u_max": math.inf}
SENSOR_NOISE_DEFAULTS = {"q_std": 0.0, "qvel_std": 0.0, "bandwidth": 50.0, "tones": 32, "seed": 0}
REFERENCE_KEYS = ("kind", "amplitude", "omega", "phase", "offset")
TOP_TABLES = ("meta", "model", "initial", "reference", "controller", "disturbance", "simulation", "logging")
MAX_STEPS = 1e12
"""Most physics steps in one run: the compiled loops count steps in int64, and 1e12 steps is
weeks of wall time at ~3 us per step; a larger count is a typo, not an experiment."""
STEP_RTOL = 1e-12
"""A duration / timestep ratio this close (relative) below a whole number counts as that number:
that far below is the division's floating error (0.3 / 0.1 = 2.9999999999999996), not a
duration anyone meant to be shorter."""
REMOVED_KEYS = {
    "simulation.seed": "removed, it never had an effect; each random component has its own seed: "
                       "disturbance.seed, disturbance.extra[i].seed, disturbance.sensor_noise.seed",
}
"""Keys the schema no longer has -> why: the unknown-key error says it; a log's scenario record
may still carry them (``resolve(..., from_log=True)`` drops them with a note)."""


def _step_tolerance(ratio: float) -> float:
    # Capped at a thousandth of a step, so no count near MAX_STEPS gains a step that is not there.
    return min(STEP_RTOL * ratio, 1e-3)


def whole_steps(duration: float, timestep: float) -> int:
    """Physics steps of the engine's horizon: the last whole step not past ``duration``.

    The floor of duration / timestep, except that a ratio within ``STEP_RTOL`` below a whole
    number counts as that number (floating error of the division, not a shorter duration).
    """
    ratio = duration / timestep
    n = math.floor(ratio)
    if (n + 1) - ratio <= _step_tolerance(ratio):
        n += 1
    return int(n)


def is_whole_steps(duration: float, timestep: float) -> bool:
    """Whether ``duration`` is a whole number of timesteps, to floating error (``whole_steps``)."""
    ratio = duration / timestep
    return abs(ratio - whole_steps(duration, timestep)) <= _step_tolerance(ratio)


def _unknown(key: str, valid, where: str):
    removed = REMOVED_KEYS.get(f"{where}{key}")
    if removed:
        return InputError(f"unknown key '{where}{key}': {removed}")
    return unknown_key(key, sorted(map(str, valid)), where)


def _check_keys(table: dict, valid, where: str):
    if not isinstance(table, dict):
        raise InputError(f"[{where.rstrip('.')}] must be a table, got {type(table).__name__}")
    for key in table:
        if key not in valid:
            raise _unknown(key, valid, where)


def _table(parent: dict, key: str, where: str) -> dict:
    """``parent[key]`` (default: empty), which must be a TOML table."""
    value = parent.get(key, {})
    if not isinstance(value, dict):
        raise InputError(f"[{where}] must be a table, got {type(value).__name__} {short(value)}")
    return value


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A resolved, validated scenario and the arrays its backends need."""

    name: str
    config: dict
    """The fully resolved scenario (every key, defaults filled in): logged and printed."""
    model: str
    variant: dict
    mismatch: dict
    law: Any
    law_params: Any
    reference: np.ndarray
    forces: disturbances.CompiledForces
    noise: np.ndarray
    u_max: np.ndarray
    qpos0: np.ndarray
    qvel0: np.ndarray
    duration: float
    timestep: float
    control_period: float
    integrator: str
    method: str
    rtol: float
    atol: float
    u_guard: float
    log_rate_hz: float
    log_enabled: bool
    notes: tuple[str, ...] = ()
    """What ``resolve(..., from_log=True)`` dropped from a log's record, one line each (empty otherwise)."""
    mjcf_path: Path | None = None
    """The plant's own MJCF file (``[model] mjcf``), absolute; None: the registered model's."""

    @property
    def ny(self) -> int:
        return self.reference.shape[0]

    @property
    def law_tag(self) -> tuple:
        """What the compiled loops dispatch the law on (``controllers.tag``)."""
        return controllers.tag(self.law)

    @property
    def plant_tag(self) -> tuple:
        """What the compiled loops dispatch the plant on (``models.tag``)."""
        return models.tag(models.get(self.model))

    @property
    def has_band(self) -> bool:
        """Whether the law reports a performance band ρ(t) (``controllers.contract.has_band``)."""
        return contract.has_band(self.law)

    @property
    def rho_T(self) -> float:
        """The band's steady-state bound ρ_T; inf for a law without a band (nothing settles into it)."""
        return float(self.law_params.rho_T) if self.has_band else math.inf

    @property
    def t_final(self) -> float:
        """Start of the final-error window: the last tenth of the duration [s]."""
        return 0.9 * self.duration

    @property
    def steps_per_control(self) -> int:
        return int(round(self.control_period / self.timestep))

    @property
    def physics_steps(self) -> int:
        """The engine's horizon in steps (``whole_steps``); the last control period may be cut short."""
        return whole_steps(self.duration, self.timestep)


def registered() -> dict[str, Path]:
    """Registered scenario name -> file."""
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.toml"))}


MAX_FILE_BYTES = 1 << 20
"""Largest scenario or sweep file read: they are a few kB; the cap stops a mistaken path (a
log, a disk image, ``/dev/zero``) from being read whole into memory."""
_UTF16_32_BOMS = (codecs.BOM_UTF32_LE, codecs.BOM_UTF32_BE, codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)


def load_file(path: Path, what: str = "scenario") -> dict:
    """Reads a TOML file (a scenario, or a sweep with ``what="sweep"``); InputError if unreadable.

    The file must be a regular file of at most ``MAX_FILE_BYTES``, UTF-8 (a leading UTF-8 byte
    order mark, which some editors write, is skipped), valid TOML and not nested past what
    the parser can follow; each failure is one line naming the file.
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO would otherwise wait for a writer forever
        with os.fdopen(os.open(path, os.O_RDONLY | os.O_NONBLOCK), "rb") as fh:
            st = os.fstat(fh.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise InputError(f"{what} {path} is not a regular file")
            data = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise InputError(f"{what} file not found: {path}") from None
    except IsADirectoryError:
        raise InputError(f"{what} {path} is not a regular file") from None
    except OSError as exc:
        raise InputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise InputError(f"{what} {path} is larger than {MAX_FILE_BYTES >> 20} MiB: not a {what} file")
    if data.startswith(_UTF16_32_BOMS):
        raise InputError(f"{what} {path} is UTF-16 or UTF-32 text; TOML files are UTF-8 (save it as UTF-8)")
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8):]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} {path} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                         f"{exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what} {path} is not valid TOML: {exc}") from None
    except RecursionError:
        raise InputError(f"{what} {path} is nested too deeply to parse") from None


def load(name_or_path: str, overrides: list[str] | None = None, duration: float | None = None) -> Scenario:
    """Loads a registered scenario by name or a TOML file, applies ``--set`` overrides."""
    reg = registered()
    if name_or_path in reg:
        path, name = reg[name_or_path], name_or_path
    elif name_or_path.endswith(".toml") or Path(name_or_path).exists():
        path = Path(name_or_path)
        name = path.stem
    else:
        near = difflib.get_close_matches(name_or_path, list(reg), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise InputError(f"unknown scenario {name_or_path!r}{hint} (see 'harness list')")
    raw = load_file(path)
    _anchor_mjcf(raw, path.parent)
    for item in overrides or []:
        apply_override(raw, item)
    if duration is not None:
        raw.setdefault("simulation", {})["duration"] = duration
    return resolve(raw, name, base=path.parent)


def apply_override(raw: dict, item: str) -> None:
    """Applies ``dotted.key=value`` (value parsed as TOML, else taken as a string)."""
    if "=" not in item:
        raise InputError(f"--set expects dotted.key=value, got {item!r}")
    key, text = item.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise InputError(f"--set key must be dotted names, got {key!r}")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    except RecursionError:
        raise InputError(f"--set {key}: the value is nested too deeply to parse") from None
    table = raw
    for p in parts[:-1]:
        table = table.setdefault(p, {})
        if not isinstance(table, dict):
            raise InputError(f"--set {key}: {p!r} is not a table")
    table[parts[-1]] = value


def resolve(raw: dict, name: str, *, from_log: bool = False, base: Path | None = None) -> Scenario:
    """Fills defaults, validates every key and value, compiles the arrays.

    Args:
      base: the folder a plug-in's relative ``file.py`` reference is relative to (the
        scenario file's; default the working folder).
      from_log: ``raw`` is a log's recorded scenario (``config``): keys the schema has since
        removed (``REMOVED_KEYS``, none of which had an effect) are dropped, each with a line in
        ``Scenario.notes``, instead of being unknown keys.
    """
    raw = copy.deepcopy(raw)
    notes = _drop_removed(raw) if from_log else ()
    _check_keys(raw, TOP_TABLES, "")
    for table in TOP_TABLES:
        _table(raw, table, table)
    meta = raw.get("meta", {})
    _check_keys(meta, ("description", "paper", "choices"), "meta.")

    # [model]
    model_t = raw.get("model", {})
    if "name" not in model_t:
        raise InputError(f"[model] needs name = one of {', '.join(models.known())} or a plug-in")
    mod = models.get(model_t["name"], base)
    variant_keys = tuple(model_contract.option(mod, "VARIANT_KEYS"))
    _check_keys(model_t, ("name", *MJCF_KEYS, *variant_keys), "model.")
    mjcf_path, mjcf_sha256 = _mjcf_file(model_t, from_log)
    variant = {k: v for k, v in model_t.items() if k not in ("name", *MJCF_KEYS)}
    nv = mod.NV
    nu = len(mod.ACTUATED)

    # [initial]
    init = {"qpos": list(mod.QPOS0), "qvel": list(mod.QVEL0), **raw.get("initial", {})}
    _check_keys(init, ("qpos", "qvel"), "initial.")
    qpos0 = _vector(init["qpos"], nv, "initial.qpos")
    qvel0 = _vector(init["qvel"], nv, "initial.qvel")

    # [reference]
    ref_t = {**mod.REFERENCE, **raw.get("reference", {})}
    _check_keys(ref_t, REFERENCE_KEYS, "reference.")
    if ref_t["kind"] != "sinusoid":
        raise InputError(f"reference.kind must be 'sinusoid', got {ref_t['kind']!r}")
    ny = len(np.atleast_1d(mod.REFERENCE["amplitude"]))
    reference = np.stack([_vector(ref_t[k], ny, f"reference.{k}") for k in ("amplitude", "omega", "phase", "offset")], axis=1)

    # [controller]
    ctl = dict(raw.get("controller", {}))
    law_name = ctl.pop("law", None)
    if law_name is None:
        raise InputError(f"[controller] needs law = one of {', '.join(controllers.known())} or a plug-in")
    law = controllers.get(law_name, base)
    law_name = controllers.reference(law)
    fields = {f.name: f for f in dataclasses.fields(law.Params)}
    _check_keys(ctl, fields, "controller.")
    kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in ctl.items()}
    try:
        law_params = law.Params(**kwargs)
    except TypeError as exc:
        raise InvalidParameter(f"controller parameters: {exc}") from None
    law_params.as_array(ny)  # shape checks of per-output gains
    ctl_resolved = {"law": law_name, **{k: _plain(getattr(law_params, k)) for k in fields}}

    # [disturbance]
    dist = dict(raw.get("disturbance", {}))
    mismatch = dict(_table(dist, "mismatch", "disturbance.mismatch"))
    sensor = dict(_table(dist, "sensor_noise", "disturbance.sensor_noise"))
    dist.pop("mismatch", None)
    dist.pop("sensor_noise", None)
    extra = dist.pop("extra", [])
    _check_keys(dist, DISTURBANCE_TABLE_DEFAULTS, "disturbance.")
    dist = {**DISTURBANCE_TABLE_DEFAULTS, **dist}
    u_max_raw = dist.pop("u_max")
    if not isinstance(extra, list):
        raise InputError("disturbance.extra must be an array of tables ([[disturbance.extra]])")
    for i, comp in enumerate(extra):
        _check_keys(comp, DISTURBANCE_KEYS, f"disturbance.extra[{i}].")
    components = [dist] + [{**DISTURBANCE_KEYS, **c} for c in extra]
    forces = disturbances.compile_forces(components, nv)
    _check_keys(mismatch, variant_keys, "disturbance.mismatch.")
    _check_keys(sensor, SENSOR_NOISE_DEFAULTS, "disturbance.sensor_noise.")
    sensor = {**SENSOR_NOISE_DEFAULTS, **sensor}
    noise = disturbances.compile_sensor_noise(sensor["q_std"], sensor["qvel_std"], sensor["bandwidth"],
                                              sensor["tones"], sensor["seed"], nv)
    u_max = disturbances.per_dof(u_max_raw, nu, "disturbance.u_max", allow_inf=True)
    if np.any(u_max <= 0):
        raise InvalidParameter(f"disturbance.u_max must be > 0 (inf: no limit), got {u_max_raw!r}")

    # [simulation]
    sim_t = raw.get("simulation", {})
    _check_keys(sim_t, SIMULATION_DEFAULTS, "simulation.")
    sim = {**SIMULATION_DEFAULTS, **sim_t}
    duration = number(sim["duration"], "simulation.duration", positive=True)
    timestep = number(sim["timestep"], "simulation.timestep", positive=True)
    period = number(sim["control_period"], "simulation.control_period", positive=True, allow_none=True)
    period = timestep if period is None else period
    steps = duration / timestep
    if not (steps <= MAX_STEPS and whole_steps(duration, timestep) >= 1):
        raise InvalidParameter(f"simulation.duration / simulation.timestep must be between 1 and {MAX_STEPS:.0e} "
                               f"steps, got {steps:.3g} ({duration:g} s / {timestep:g} s)")
    ratio = period / timestep
    if period > duration:
        raise InvalidParameter(f"simulation.control_period ({period:g} s) must not exceed simulation.duration "
                               f"({duration:g} s)")
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise InvalidParameter(f"simulation.control_period ({period:g} s) must be a whole multiple of "
                               f"simulation.timestep ({timestep:g} s)")
    from el_harness.sim.plant import INTEGRATORS

    if not isinstance(sim["integrator"], str) or sim["integrator"] not in INTEGRATORS:
        near = difflib.get_close_matches(str(sim["integrator"]), list(INTEGRATORS), n=1, cutoff=0.3)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise InputError(f"simulation.integrator must be one of {', '.join(INTEGRATORS)}, "
                         f"got {sim['integrator']!r}{hint}")
    if sim["method"] not in ("Radau", "BDF", "LSODA", "RK45", "DOP853"):
        raise InvalidParameter(f"simulation.method must be Radau, BDF, LSODA, RK45 or DOP853, got {sim['method']!r}")
    rtol = number(sim["rtol"], "simulation.rtol", positive=True)
    atol = number(sim["atol"], "simulation.atol", positive=True)
    u_guard = number(sim["u_guard"], "simulation.u_guard", positive=True)

    # [logging]
    log_t = raw.get("logging", {})
    _check_keys(log_t, LOGGING_DEFAULTS, "logging.")
    log = {**LOGGING_DEFAULTS, **log_t}
    rate = number(log["rate_hz"], "logging.rate_hz", positive=True)
    if rate * timestep > 1 + 1e-9:
        raise InvalidParameter(f"logging.rate_hz ({rate:g}) must not exceed one row per physics step "
                               f"(1 / simulation.timestep = {1 / timestep:g} Hz)")
    if not isinstance(log["enabled"], bool):
        raise InputError(f"logging.enabled must be true or false, got {log['enabled']!r}")

    config = {
        "meta": meta,
        "model": {"name": models.reference(mod), **({"mjcf": str(mjcf_path), "mjcf_sha256": mjcf_sha256} if mjcf_path else {}),
                  **variant},
        "initial": {"qpos": qpos0.tolist(), "qvel": qvel0.tolist()},
        "reference": {"kind": "sinusoid", **{k: reference[:, j].tolist() for j, k in
                                             enumerate(("amplitude", "omega", "phase", "offset"))}},
        "controller": ctl_resolved,
        "disturbance": {**{k: _plain(v) for k, v in dist.items()}, "u_max": _plain(u_max_raw),
                        "extra": extra, "mismatch": mismatch, "sensor_noise": sensor},
        "simulation": {**sim, "control_period": period},
        "logging": log,
    }
    return Scenario(name=name, config=config, model=models.reference(mod), variant=variant, mismatch=mismatch,
                    law=law, law_params=law_params, reference=reference, forces=forces, noise=noise,
                    u_max=u_max, qpos0=qpos0, qvel0=qvel0, duration=duration, timestep=timestep,
                    control_period=period, integrator=sim["integrator"], method=sim["method"],
                    rtol=rtol, atol=atol, u_guard=u_guard, log_rate_hz=rate, log_enabled=log["enabled"],
                    notes=notes, mjcf_path=mjcf_path)


MJCF_KEYS = ("mjcf", "mjcf_sha256")
"""``[model]`` keys naming the plant's own MJCF file instead of the registered one: ``mjcf``, a
path (relative to the scenario file; on ``--set``, to the working folder), and ``mjcf_sha256``,
its hash, which the resolved scenario records (so a sweep's resume key and a log say which
file ran) and which, written in a scenario, pins the file: another content is an error."""
MAX_MJCF_BYTES = 64 << 20
"""Largest MJCF file read for its hash: models are kB to a few MB; the cap stops a mistaken
path (a device, a disk image) from being read whole."""


def _mjcf_file(model_t: dict, from_log: bool) -> tuple[Path | None, str | None]:
    """(absolute path, SHA-256) of ``[model] mjcf``, or (None, None) without one."""
    if "mjcf" not in model_t:
        if "mjcf_sha256" in model_t:
            raise InputError("model.mjcf_sha256 pins the file named by model.mjcf, which is not given")
        return None, None
    value, pinned = model_t["mjcf"], model_t.get("mjcf_sha256")
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"model.mjcf must be the path of an MJCF file, got {short(value)}")
    if pinned is not None and not (isinstance(pinned, str) and re.fullmatch(r"[0-9a-f]{64}", pinned)):
        raise InputError(f"model.mjcf_sha256 must be 64 lowercase hex digits, got {short(pinned)}")
    path = Path(value).expanduser()
    path = path if path.is_absolute() else Path.cwd() / path
    if from_log:  # a log re-runs its attached MJCF; the file need not exist any more
        return path, pinned
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise InputError(f"model.mjcf: {path} is not a regular file")
        if os.path.getsize(path) > MAX_MJCF_BYTES:
            raise InputError(f"model.mjcf: {path} is larger than {MAX_MJCF_BYTES >> 20} MiB")
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except FileNotFoundError:
        raise InputError(f"model.mjcf: no such file {path}") from None
    except OSError as e:
        raise InputError(f"model.mjcf: cannot read {path}: {e.strerror or e}") from None
    if pinned is not None and pinned != digest:
        raise InputError(f"model.mjcf: {path} has sha256 {digest[:12]}…, not the {pinned[:12]}… "
                         f"model.mjcf_sha256 pins")
    return path, digest


def _anchor_mjcf(raw: dict, folder: Path) -> None:
    """A scenario file's relative ``[model] mjcf`` made absolute against the file's folder."""
    model_t = raw.get("model")
    if isinstance(model_t, dict) and isinstance(model_t.get("mjcf"), str):
        path = Path(model_t["mjcf"]).expanduser()
        if not path.is_absolute() and model_t["mjcf"].strip():
            model_t["mjcf"] = str(folder.resolve() / path)


def _drop_removed(raw: dict) -> tuple[str, ...]:
    """Removes ``REMOVED_KEYS`` from a log's recorded scenario (in place); one note per key."""
    notes = []
    for dotted, why in REMOVED_KEYS.items():
        *path, key = dotted.split(".")
        table = raw
        for part in path:
            table = table.get(part) if isinstance(table, dict) else None
        if isinstance(table, dict) and key in table:
            value = table.pop(key)
            notes.append(f"{dotted} = {short(value)} in the log's scenario record ignored: {why}")
    return tuple(notes)


def _vector(value, n: int, key: str) -> np.ndarray:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * n
    if not isinstance(value, (list, tuple)) or len(value) != n or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        raise InputError(f"{key} must be a list of {n} numbers, got {value!r}")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{key} must be finite, got {value!r}")
    if np.any(np.abs(arr) > disturbances.MAX_MAGNITUDE):
        raise InputError(f"{key} must be at most 1e10 in magnitude, got {value!r}")
    return arr


def _plain(v):
    if isinstance(v, tuple):
        return list(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def toml_plain(v):
    """A resolved scenario's value as tomli-w takes it: tuples and arrays as lists, numpy scalars
    as Python's, None (which TOML lacks) as the string "none"."""
    if isinstance(v, dict):
        return {str(k): toml_plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [toml_plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, np.generic):
        return v.item()
    return "none" if v is None else v


def to_toml(config: dict) -> str:
    """Prints a resolved scenario as TOML (``tomli_w``: docs/architecture.md says why).

    Any string (newlines, control characters, quotes) and any key (dots, spaces) comes out as
    valid TOML that reads back to the same value, floats bit for bit; None, which TOML lacks,
    prints as "none".
    """
    return tomli_w.dumps(toml_plain(config))
