"""Sweep files: which scenario, which parameters to vary over which values, what to collect.

A sweep file is TOML::

    base = "arm-nfctsm"            # registered scenario or a scenario file (relative to this file)
    backend = "engine"             # engine | engine-ode | analytic (default engine)
    duration = 0.1                 # s; overrides simulation.duration of every run
    log_rate_hz = 100.0            # every run logs to MCAP, a sweep maybe at a lower rate (at most 1/timestep)
    collect = ["max_abs_error", "peak_abs_u"]      # RunResult.metrics names (default: DEFAULT_COLLECT)
    # optional: scheduler = "tcp://host:8786" (Dask), workers = 4 (at most 4 per CPU), batch_size = 256,
    #           batch_threads = 1, plots = true

    [set]                          # fixed overrides of every run, as `harness run --set`
    "disturbance.kind" = "sinusoid"

    [params]                       # the varied scenario keys (as `harness run --set`)
    "simulation.timestep" = [5e-6, 1e-5, 2e-5]                           # a grid
    "controller.epsilon" = {start = 1e-3, stop = 1e-1, num = 5, log = true}   # a range
    "disturbance.amplitude" = {random = {low = 0.0, high = 2.0, num = 8, seed = 1}}  # samples

(equivalently ``[params."controller.epsilon"]`` tables). The run set is the full product of
the varied parameters in file order, the last varying fastest. A range with integer ``start``
and ``stop`` and a whole spacing gives integers; random samples with integer ``low`` and
``high`` are integers in [low, high] (for seeds); ``log = true`` spaces or samples the
logarithm (and plots use log axes).

Every run is keyed (``Run.key``, ``run_key``) by a hash of what its result depends on: its
fully resolved scenario (``Scenario.config``: the base file as it reads now, ``[set]``, the
varied values, duration and log rate, every default filled in), the backend, and the hash of
the harness's sources (``el_harness._numba_cache.sources_sha256``: the same files, Python and
the models' MJCF, that key numba's cache). A resumed sweep reuses a finished row only under the same key, so an edit of
the base scenario file, of a default, or of the code reruns the run instead of reporting the
old result as done. Not the git commit: uncommitted edits change results too, and a commit
that touches no source does not. Batch size and threads are not in it: batched and one-by-one
runs are bit-identical.

Errors (unknown keys with the nearest valid one suggested, empty grids, bad values) are
``InputError`` naming the key; ``validate`` resolves every run's scenario before any runs.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from el_harness import _numba_cache
from el_harness.sim import runner, scenario
from el_harness.errors import HarnessError, InputError
from el_harness.inputs import number, unknown_key

TOP_KEYS = ("base", "backend", "duration", "log_rate_hz", "scheduler", "workers", "batch_size", "batch_threads",
            "collect", "plots", "set", "params")
PARAM_KEYS = ("values", "start", "stop", "num", "log", "random")
RANDOM_KEYS = ("low", "high", "num", "seed", "log")
METRICS = ("max_abs_error", "final_abs_error", "overshoot", "settling_time", "peak_abs_u", "control_energy",
           "total_variation_u", "initial_error", "samples", "wall_time", "steps_per_second", "compile_time",
           "constraint.violations", "constraint.violation_time", "constraint.first_violation",
           "constraint.min_margin")
"""Metric names a sweep can collect (``RunResult.metrics``; nested ones dotted)."""
DEFAULT_COLLECT = ("max_abs_error", "final_abs_error", "peak_abs_u", "control_energy", "settling_time",
                   "constraint.violations", "constraint.min_margin")
DEFAULT_BATCH = 256
"""Simulations per ``mujoco.batch`` (engine backend): enough that Python's fixed cost per batch
step is small against the batch's step (docs/performance.md)."""
KEY_FORMAT = 2
"""What ``run_key`` hashes (1: the spec's own text, before the key covered the resolved scenario)."""
MANAGED = {"simulation.duration": "duration", "logging.rate_hz": "log_rate_hz", "logging.enabled": None}
"""Scenario keys the sweep itself sets (every run logs; duration and log rate have their own keys)."""


@dataclasses.dataclass(frozen=True)
class Param:
    """One varied scenario key and its values."""

    key: str
    """Dotted scenario key, as ``harness run --set`` (e.g. ``controller.epsilon``)."""
    values: tuple
    """The values, in sweep order."""
    log: bool
    """Log-spaced or log-sampled (summary plots use a log axis)."""
    kind: str
    """``values``, ``range`` or ``random``."""


@dataclasses.dataclass(frozen=True)
class Run:
    """One point of the sweep."""

    index: int
    """Position in the product (file order, last parameter fastest)."""
    values: dict
    """Varied key -> value."""
    key: str | None = None
    """Hash of the run's resolved scenario, backend and the harness's sources (``SweepSpec.run_key``):
    a resumed sweep reuses a row only under the same key. None from ``SweepSpec.runs`` (the key
    needs the resolved scenario); ``SweepSpec.keyed`` sets it."""


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A parsed, key-checked sweep file (values are checked by ``validate``)."""

    name: str
    """The file's stem (default output folder name)."""
    base: str
    """Registered scenario name or absolute path of a scenario file."""
    backend: str
    duration: float | None
    """Overrides ``simulation.duration`` [s] of every run (None: the scenario's)."""
    log_rate_hz: float | None
    """Overrides ``logging.rate_hz`` [Hz] (None: the scenario's)."""
    scheduler: str | None
    """Dask scheduler address (None: a local process pool)."""
    workers: int | None
    batch_size: int
    """Most simulations per ``mujoco.batch`` on the engine backend (1: one by one)."""
    batch_threads: int
    """Threads of each batch (a worker per core and 1 thread each is the default)."""
    collect: tuple[str, ...]
    fixed: dict
    """``[set]``: dotted key -> value applied to every run."""
    params: tuple[Param, ...]
    plots: bool

    def runs(self) -> list[Run]:
        """Every point of the product, in order (not keyed yet: see ``keyed``)."""
        keys = [p.key for p in self.params]
        return [Run(i, dict(zip(keys, combo)))
                for i, combo in enumerate(itertools.product(*(p.values for p in self.params)))]

    def run_key(self, sc: scenario.Scenario) -> str:
        """Hash of what a run's result depends on: its resolved scenario, the backend and the
        harness's sources (see the module docstring for why these and not the spec's text)."""
        ident = {"key_format": KEY_FORMAT, "scenario": sc.config, "backend": self.backend,
                 "sources": _numba_cache.sources_sha256()}
        return hashlib.sha256(json.dumps(ident, sort_keys=True, default=repr).encode()).hexdigest()[:16]

    def keyed(self, runs: list[Run], scenarios: list) -> list[Run]:
        """The runs with their keys, from their resolved scenarios (``validate``'s result).

        Raises:
          InputError: two runs that resolve to the same scenario (one row per key: one would be lost).
        """
        out, seen = [], {}
        for run, sc in zip(runs, scenarios, strict=True):
            run = dataclasses.replace(run, key=self.run_key(sc))
            if run.key in seen:
                first = seen[run.key]
                shown = "; ".join(", ".join(f"{k}={v!r}" for k, v in r.values.items()) for r in (first, run))
                raise InputError(f"sweep runs {first.index} and {run.index} resolve to the same scenario ({shown}): "
                                 "each run must be distinct")
            seen[run.key] = run
            out.append(run)
        return out

    def overrides(self, run: Run) -> list[str]:
        """The run's ``--set`` list: logging on, the log rate, ``[set]``, then the varied values."""
        sets = ["logging.enabled=true"]
        if self.log_rate_hz is not None:
            sets.append(f"logging.rate_hz={toml_value(self.log_rate_hz)}")
        sets += [f"{k}={toml_value(v)}" for k, v in self.fixed.items()]
        sets += [f"{k}={toml_value(v)}" for k, v in run.values.items()]
        return sets

    def command(self, run: Run) -> str:
        """The equivalent ``harness run`` command line of one run (printed in error rows)."""
        sets = " ".join(f"--set '{s}'" for s in self.overrides(run)[1:])
        dur = f" --duration {self.duration!r}" if self.duration is not None else ""
        return f"harness run {self.base} --backend {self.backend}{dur} {sets}".rstrip()


def toml_value(v: Any) -> str:
    """A value as TOML text (what ``scenario.apply_override`` parses back to the same value, floats
    bit for bit): the right-hand side of the one-key document ``tomli_w`` writes for it.

    Raises:
      InputError: a value TOML cannot hold (None) or a table (tomli-w writes it as a ``[v]``
        section, not as a value).
    """
    try:
        text = tomli_w.dumps({"v": v})
    except (TypeError, ValueError):
        raise InputError(f"cannot use {v!r} as a scenario value") from None
    if not text.startswith("v = "):
        raise InputError(f"cannot use {v!r} as a scenario value")
    return text[len("v = "):].rstrip("\n")


def _positive_int(value, key: str, *, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise InputError(f"{key} must be an integer >= {minimum}, got {value!r}")
    return value


def _number(value, key: str) -> int | float:
    """A finite number as given: an integer stays one (a range of integers stays integers)."""
    number(value, key)
    return value


MAX_VALUES = 1_000_000  # values per parameter: beyond this a grid is a typo, not a sweep


def _check_count(num: int, where: str) -> None:
    if num > MAX_VALUES:
        raise InputError(f"{where} must be at most {MAX_VALUES:,} values, got {num!r}")


def _grid_count(num, where: str, key: str) -> int:
    """A range's or random sample's ``num``: an integer >= 1 (else an empty-grid error) of a sane size."""
    if isinstance(num, bool) or not isinstance(num, int) or num < 1:
        raise InputError(f"{where}: empty grid ({key} must be an integer >= 1, got {num!r})")
    _check_count(num, f"{where}.{key}")
    return num


def _check_int64(value, where: str) -> None:
    """Integer bounds must fit numpy's int64 (beyond it numpy raises its own errors)."""
    if isinstance(value, int) and not isinstance(value, bool) and not -2**63 <= value < 2**63:
        raise InputError(f"{where} must fit a 64-bit integer, got {value!r}")


def _bool(value, key: str) -> bool:
    if not isinstance(value, bool):
        raise InputError(f"{key} must be true or false, got {value!r}")
    return value


def log_spaced(values: list) -> bool:
    """Whether a grid reads as log-spaced: positive numbers whose logarithms are spaced more
    evenly than the numbers themselves (two values: a ratio of 100 or more)."""
    if len(values) < 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                                  for v in values):
        return False
    v = np.sort(np.asarray(values, dtype=float))
    if len(v) == 2:
        return bool(v[1] / v[0] >= 100)

    def spread(d):
        return float(np.std(d) / np.mean(d)) if np.mean(d) > 0 else math.inf

    return spread(np.diff(np.log(v))) < spread(np.diff(v))


def parse_param(key: str, table: Any) -> Param:
    """One ``[params]`` entry: a list (grid), or a table with values, a range or random samples."""
    where = f"params.{key}"
    if not isinstance(key, str) or not key or not all(key.split(".")):
        raise InputError(f"sweep parameter {key!r} must be a dotted scenario key, e.g. 'controller.epsilon'")
    if key in MANAGED:
        own = MANAGED[key]
        raise InputError(f"sweep parameter {key!r} is set by the sweep itself" +
                         (f"; vary it with the sweep's own key {own!r}" if own else ""))
    if isinstance(table, list):
        table = {"values": table}
    if not isinstance(table, dict):
        raise InputError(f"{where} must be a list of values or a table (values | start/stop/num | random)")
    for k in table:
        if k not in PARAM_KEYS:
            raise unknown_key(k, PARAM_KEYS, f"{where}.")
    kinds = [k for k in ("values", "random") if k in table] + (["range"] if "start" in table or "stop" in table else [])
    if len(kinds) != 1:
        raise InputError(f"{where} needs exactly one of values = [...], start/stop/num or random = {{...}}, "
                         f"got {', '.join(kinds) or 'none'}")
    kind = kinds[0]
    log = _bool(table.get("log", False), f"{where}.log")
    if kind == "values":
        values = table["values"]
        if not isinstance(values, list):
            raise InputError(f"{where}.values must be a list, got {values!r}")
        if not values:
            raise InputError(f"{where}: empty grid (values = [])")
        if "num" in table:
            raise InputError(f"{where}: num goes with start/stop or random, not with values")
        log = log or log_spaced(values)
    elif kind == "range":
        for k in ("start", "stop", "num"):
            if k not in table:
                raise InputError(f"{where}: a range needs start, stop and num (missing {k})")
        start, stop = _number(table["start"], f"{where}.start"), _number(table["stop"], f"{where}.stop")
        num = _grid_count(table["num"], where, "num")
        for k in ("start", "stop"):
            _check_int64(table[k], f"{where}.{k}")
        if log:
            if not (start > 0 and stop > 0):
                raise InputError(f"{where}: a log range needs start > 0 and stop > 0, got {start!r}, {stop!r}")
            values = np.geomspace(start, stop, num).tolist()
        else:
            values = np.linspace(start, stop, num).tolist()
            ints = isinstance(table["start"], int) and isinstance(table["stop"], int)
            if ints and (num == 1 or (stop - start) % (num - 1) == 0):
                values = [int(round(v)) for v in values]
        if num == 1:
            values = [table["start"]]
    else:
        rnd = table["random"]
        if not isinstance(rnd, dict):
            raise InputError(f"{where}.random must be a table {{low, high, num, seed, log}}")
        for k in rnd:
            if k not in RANDOM_KEYS:
                raise unknown_key(k, RANDOM_KEYS, f"{where}.random.")
        for k in ("low", "high", "num"):
            if k not in rnd:
                raise InputError(f"{where}.random needs low, high and num (missing {k})")
        low, high = _number(rnd["low"], f"{where}.random.low"), _number(rnd["high"], f"{where}.random.high")
        num = _grid_count(rnd["num"], where, "random.num")
        for k in ("low", "high"):
            _check_int64(rnd[k], f"{where}.random.{k}")
        if not low < high:
            raise InputError(f"{where}.random needs low < high, got {low!r}, {high!r}")
        seed = rnd.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError(f"{where}.random.seed must be an integer >= 0, got {seed!r}")
        log = log or _bool(rnd.get("log", False), f"{where}.random.log")
        rng = np.random.default_rng(seed)
        if log:
            if not low > 0:
                raise InputError(f"{where}.random: log sampling needs low > 0, got {low!r}")
            values = np.exp(rng.uniform(math.log(low), math.log(high), num)).tolist()
        elif isinstance(rnd["low"], int) and isinstance(rnd["high"], int):
            values = rng.integers(low, high, num, endpoint=True).tolist()
        else:
            values = rng.uniform(low, high, num).tolist()
    seen = set()
    for v in values:
        tag = json.dumps(v, sort_keys=True, default=repr)
        if tag in seen:
            raise InputError(f"{where}: value {v!r} appears twice (each run must be distinct)")
        seen.add(tag)
    return Param(key, tuple(values), log, kind)


def load(path: str | Path) -> SweepSpec:
    """Reads and key-checks a sweep file (values are checked by ``validate``).

    Raises:
      InputError: unreadable file, unknown key (nearest suggested), empty grid, bad setting.
    """
    path = Path(path)
    return parse(scenario.load_file(path, "sweep"), path)


def parse(raw: dict, path: Path | None = None) -> SweepSpec:
    """Builds a SweepSpec from the file's table (``path`` resolves a relative ``base``)."""
    for k in raw:
        if k not in TOP_KEYS:
            raise unknown_key(k, TOP_KEYS, "")
    if "base" not in raw or not isinstance(raw["base"], str):
        raise InputError("a sweep needs base = a registered scenario name or a scenario file")
    base = raw["base"]
    if base not in scenario.registered():
        candidate = (path.parent / base) if path is not None and not Path(base).is_absolute() else Path(base)
        if candidate.exists():
            base = str(candidate.resolve())
        elif not Path(base).exists():
            near = difflib.get_close_matches(base, list(scenario.registered()), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise InputError(f"base: unknown scenario {base!r}{hint} (see 'harness list')")
        else:
            base = str(Path(base).resolve())
    backend = raw.get("backend", "engine")
    if backend not in runner.BACKENDS:
        near = difflib.get_close_matches(str(backend), runner.BACKENDS, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise InputError(f"backend must be one of {', '.join(runner.BACKENDS)}, got {backend!r}{hint}")
    duration = raw.get("duration")
    if duration is not None and not (_number(duration, "duration") > 0):
        raise InputError(f"duration must be > 0 [s], got {duration!r}")
    rate = raw.get("log_rate_hz")
    if rate is not None and not (_number(rate, "log_rate_hz") > 0):
        raise InputError(f"log_rate_hz must be > 0, got {rate!r}")
    sched = raw.get("scheduler")
    if sched is not None and (not isinstance(sched, str) or not sched):
        raise InputError(f"scheduler must be an address such as 'tcp://host:8786', got {sched!r}")
    workers = raw.get("workers")
    if workers is not None:
        _positive_int(workers, "workers")
    batch_size = _positive_int(raw.get("batch_size", DEFAULT_BATCH), "batch_size")
    batch_threads = _positive_int(raw.get("batch_threads", 1), "batch_threads")
    collect = raw.get("collect", list(DEFAULT_COLLECT))
    if not isinstance(collect, list) or not collect or not all(isinstance(c, str) for c in collect):
        raise InputError(f"collect must be a non-empty list of metric names, got {collect!r}")
    for c in collect:
        if c not in METRICS:
            raise unknown_key(c, METRICS, "collect: ")
    plots = _bool(raw.get("plots", True), "plots")
    fixed = raw.get("set", {})
    if not isinstance(fixed, dict):
        raise InputError("[set] must be a table of dotted scenario keys")
    fixed = _flatten(fixed)
    for k in fixed:
        if k in MANAGED:
            own = MANAGED[k]
            raise InputError(f"set.{k} is set by the sweep itself" + (f"; use the sweep's key {own!r}" if own else ""))
    params_t = raw.get("params", {})
    if not isinstance(params_t, dict) or not params_t:
        raise InputError("a sweep needs at least one varied parameter under [params]")
    params = tuple(parse_param(k, v) for k, v in _param_items(params_t))
    for p in params:
        if p.key in fixed:
            raise InputError(f"params.{p.key} is also fixed under [set]; keep one")
    name = path.stem if path is not None else "sweep"
    return SweepSpec(name=name, base=base, backend=backend, duration=float(duration) if duration is not None else None,
                     log_rate_hz=float(rate) if rate is not None else None, scheduler=sched, workers=workers,
                     batch_size=batch_size, batch_threads=batch_threads, collect=tuple(collect), fixed=fixed,
                     params=params, plots=plots)


def _flatten(t: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` (TOML's dotted keys) -> ``{"a.b": 1}``; quoted dotted keys stay as they are."""
    out = {}
    for k, v in t.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _is_param_table(t: dict) -> bool:
    """A parameter's table (values / start, stop, num / random, possibly misspelt), not a
    TOML dotted-key nesting such as ``[params.controller] epsilon = [...]``."""
    return any(k in PARAM_KEYS or difflib.get_close_matches(k, PARAM_KEYS, n=1, cutoff=0.75) for k in t)


def _param_items(t: dict, prefix: str = ""):
    """``[params]`` entries as (dotted key, list or table), walking TOML dotted-key nesting."""
    for k, v in t.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v and not _is_param_table(v):
            yield from _param_items(v, key + ".")
        else:
            yield key, v


def validate(spec: SweepSpec, runs: list[Run] | None = None) -> list:
    """Resolves every run's scenario and checks its start, before any run starts.

    Returns:
      The resolved scenarios, one per run (in order).

    Raises:
      InputError: naming the run, its values and the key at fault.
    """
    from el_harness.sim import batch_backend
    from el_harness.sim.plant import load_plant

    runs = spec.runs() if runs is None else runs
    nominal: dict = {}
    out = []
    for run in runs:
        try:
            sc = scenario.load(spec.base, spec.overrides(run), spec.duration)
            vkey = (sc.model, json.dumps(sc.variant, sort_keys=True, default=repr))
            if vkey not in nominal:
                nominal[vkey] = load_plant(sc.model, variant=sc.variant)
            runner.check_start(sc, nominal[vkey])
            structural, _ = batch_backend.split_variant(sc)
            batch_backend.mass_scale_of(sc)  # ModelError for a bad mass factor, before any run
            skey = (sc.model, json.dumps(structural, sort_keys=True, default=repr))
            if skey not in nominal:
                nominal[skey] = load_plant(sc.model, variant=structural)
        except HarnessError as exc:
            shown = ", ".join(f"{k}={v!r}" for k, v in run.values.items())
            raise InputError(f"sweep run {run.index} ({shown}): {exc}") from None
        out.append(sc)
    return out


def default_workers() -> int:
    return os.cpu_count() or 1


WORKERS_PER_CPU = 4
"""Cap on local worker processes per CPU (``max_workers``). Runs are CPU-bound and each worker is
a process with its own MuJoCo and numba runtime: past one per core, more only add memory and
start-up time (a few per core still let a core's share be taken up while another worker
compiles or writes its log); a number far beyond is a typo, and a pool would start one process
per task up to it."""


def max_workers() -> int:
    """The most local worker processes a sweep starts: ``WORKERS_PER_CPU`` per CPU."""
    return WORKERS_PER_CPU * default_workers()


def check_workers(n: int, where: str) -> int:
    """``n`` when it is a usable local pool size, else InputError naming ``where`` it came from."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"{where} must be an integer >= 1, got {n!r}")
    if n > max_workers():
        raise InputError(f"{where} must be at most {max_workers()} ({WORKERS_PER_CPU} per CPU: runs are CPU-bound, "
                         f"more worker processes only add memory and start-up time), got {n}")
    return n
