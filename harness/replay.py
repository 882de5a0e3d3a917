"""Replaying a run log: its summary, its figures, and re-verification against a fresh run.

``verify`` re-runs the scenario from the log's own ``scenario`` record and its ``model.xml``
and ``nominal.xml`` attachments (not from the current files), then compares every logged
signal. On the same machine and versions the run is deterministic, so the comparison must
be bit-identical; when the log records other engine or library versions, that is reported
first and differences up to ``CROSS_VERSION_TOLERANCE`` (relative to each field's scale,
floor 1) are accepted. A log written by another harness build (``HARNESS_KEYS``: version,
git commit) is reported as such (``harness_differs``) but still compared bit for bit: a
change of the harness that changes its results is what verification exists to catch, and
the report then says which build wrote the log.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tempfile
from pathlib import Path

import numpy as np

from el_harness.log import runlog
from el_harness.errors import LogError
from el_harness.inputs import short
from el_harness.log.reader import SALVAGE_RECORD
from el_harness.log import read_log, read_summary
from el_harness.numfmt import num
from el_harness.status import SALVAGED

CROSS_VERSION_TOLERANCE = 1e-6
VERSION_KEYS = ("mujoco", "dm_control", "numpy", "scipy", "numba", "python", "platform")
HARNESS_KEYS = ("harness", "git_commit")


def summary(path) -> dict:
    """Scenario, status, metrics and channel counts from the log's summary section."""
    s = read_summary(path)
    meta = s.get("metadata", {})
    run = meta.get("run")
    run = run if isinstance(run, dict) else None
    channels = {k: v["messages"] for k, v in s["channels"].items()}
    salvage = meta.get(SALVAGE_RECORD)
    problems = []
    if isinstance(salvage, dict):
        problems += _salvage_lines(salvage)
    counts = run.get("message_counts") if run else None
    if isinstance(counts, dict) and counts != channels and not isinstance(salvage, dict):
        for topic in sorted(set(counts) | set(channels)):
            if counts.get(topic) != channels.get(topic):
                problems.append(f"{topic}: the run record says {counts.get(topic)} messages, "
                                f"the log holds {channels.get(topic)}")
    return {
        "log": str(path),
        "scenario": meta.get("scenario", {}).get("name"),
        "backend": meta.get("scenario", {}).get("backend"),
        "status": run.get("status", "unknown (the run record has no status)") if run else "unfinished (no run record)",
        "message": str(run.get("message", "")) if run else "",
        "t_end": run.get("t_end") if run else s.get("end_time"),
        "metrics": meta.get("metrics") if isinstance(meta.get("metrics"), dict) else None,
        "versions": meta.get("versions"),
        "channels": channels,
        "run_record_counts": counts,
        "salvaged": isinstance(salvage, dict),
        "problems": problems,
    }


def _salvage_lines(record: dict) -> list[str]:
    """What a salvage record says is missing, one line each (the same lines ``recover`` printed)."""
    from el_harness.log.reader import Salvage

    try:
        gaps = {t: [tuple(g) for g in v] for t, v in record.get("gaps", {}).items()}
        sv = Salvage(kept=dict(record["kept"]), gaps=gaps, dropped_chunks=list(record.get("dropped_chunks", [])),
                     promised=record.get("promised"), stopped=str(record.get("stopped", "")),
                     ended=bool(record.get("ended")), run_record=bool(record.get("run_record")))
        return sv.describe()
    except (KeyError, TypeError, ValueError, AttributeError):
        return ["salvaged; its salvage record is unreadable"]


def version_differences(recorded: dict, keys=VERSION_KEYS) -> dict:
    """{key: (recorded, now)} for the ``keys`` whose recorded value is not this process's."""
    now = runlog.versions()
    return {k: (recorded.get(k), now.get(k)) for k in keys if recorded.get(k) != now.get(k)}


EXTREMES_FIELD = re.compile(r"(min|max)_\w+")
"""A channel field holding extremes (log format 3 on)."""
VOLATILE_RUN_KEYS = ("wall_time", "pid")
"""Run-record entries that differ between two runs of the same scenario (not results)."""
VOLATILE_METRICS = ("wall_time", "steps_per_second", "compile_time")
"""Metrics that measure the machine, not the run."""
LEGACY_RUN_KEYS = {"seed": "simulation.seed was removed from scenarios; it never had an effect (each "
                             "disturbance component has its own seed)"}
"""Run-record entries older harness builds wrote and this one does not: noted, not compared."""
FORMAT_1_RUN_KEYS = {"scenario", "backend", "seed", "status", "message", "t_end", "steps", "wall_time",
                     "message_counts", "scenario_sha256", "mjcf_sha256", "final_state", "pid"}
"""A format-1 run record (``runlog.LOG_FORMAT``) holds exactly these; a later one exactly what
the re-run's holds. A key missing or extra is a failure: it was removed or forged."""


class _Comparison:
    """Accumulates one verification: what was compared, how far apart, what is wrong."""

    def __init__(self, tolerance: float):
        self.tolerance = tolerance
        self.problems: list[str] = []
        self.identical = True
        self.worst = 0.0
        self.values = 0

    def arrays(self, what: str, logged, new) -> dict:
        logged, new = np.asarray(logged, dtype=float), np.asarray(new, dtype=float)
        if logged.shape != new.shape:
            self.identical = False
            self.worst = math.inf
            note = f"shape {logged.shape} in the log, {new.shape} in the re-run"
            if logged.ndim and new.ndim and logged.shape[1:] == new.shape[1:]:
                # rows missing or extra: the rows both have are still compared, so a salvaged
                # prefix shows whether what survived is genuine
                n = min(len(logged), len(new))
                note = f"{len(logged)} rows in the log, {len(new)} in the re-run"
                head = self.arrays(f"{what}[:{n}]", logged[:n], new[:n])
                self.problems.append(f"{what}: {note}")
                return {**head, "max_abs_diff": math.inf, "relative": math.inf, "identical": False,
                        "note": note, "common_rows_identical": head["identical"]}
            self.problems.append(f"{what}: {note}")
            return {"max_abs_diff": math.inf, "relative": math.inf, "identical": False, "note": note}
        self.values += logged.size
        same = bool(np.array_equal(new, logged, equal_nan=True))
        self.identical &= same
        nan_l, nan_n = np.isnan(logged), np.isnan(new)
        if np.any(nan_l != nan_n):
            i = int(np.flatnonzero((nan_l != nan_n).ravel())[0])
            side = "the log" if nan_l.ravel()[i] else "the re-run"
            self.problems.append(f"{what}: NaN in {side} only (first at element {i})")
            self.worst = math.inf
            return {"max_abs_diff": math.inf, "relative": math.inf, "identical": False, "note": f"NaN in {side} only"}
        inf_l, inf_n = np.isinf(logged), np.isinf(new)
        if np.any((inf_l | inf_n) & (logged != new)):
            self.problems.append(f"{what}: an infinity on one side only")
            self.worst = math.inf
            return {"max_abs_diff": math.inf, "relative": math.inf, "identical": False, "note": "infinity differs"}
        finite = ~(nan_l | inf_l)
        d = np.abs(new[finite] - logged[finite])
        mad = float(d.max()) if d.size else 0.0
        scale = max(float(np.abs(logged[finite]).max()) if d.size else 0.0, 1.0)
        rel = mad / scale
        self.worst = max(self.worst, rel)
        if rel > self.tolerance:
            self.problems.append(f"{what}: differs by {num(mad)} ({num(rel)} relative to its scale {num(scale)}; "
                                 f"tolerance {num(self.tolerance)})")
        return {"max_abs_diff": mad, "relative": rel, "identical": same}

    def value(self, what: str, logged, new) -> None:
        """Any JSON value: numbers as arrays, the rest (strings, None, structure) exactly."""
        if isinstance(logged, dict) and isinstance(new, dict):
            for k in sorted(set(logged) | set(new), key=str):
                if k not in logged:
                    self.problems.append(f"{what}.{k}: missing from the log (the re-run has {short(new[k])})")
                elif k not in new:
                    self.problems.append(f"{what}.{k}: in the log ({short(logged[k])}), not in the re-run")
                else:
                    self.value(f"{what}.{k}", logged[k], new[k])
            return
        if _numeric(logged) and _numeric(new):
            self.arrays(what, _floats(logged), _floats(new))
            return
        if isinstance(logged, list) and isinstance(new, list) and len(logged) == len(new) and logged \
                and any(isinstance(x, (dict, list)) for x in logged):
            for i, (a, b) in enumerate(zip(logged, new)):
                self.value(f"{what}[{i}]", a, b)
            return
        self.values += 1
        if logged != new:
            self.identical = False
            self.problems.append(f"{what}: {short(logged)} in the log, {short(new)} in the re-run")


def _numeric(v) -> bool:
    """A number, or a (nested) list of numbers where None stands for a missing one (NaN)."""
    if isinstance(v, bool):
        return False
    if isinstance(v, (int, float)):
        return True
    if isinstance(v, list) and v:
        return all(x is None or _numeric(x) for x in v) and any(x is not None for x in v)
    return False


def _floats(v):
    if isinstance(v, list):
        return [_floats(x) for x in v]
    return math.nan if v is None else v


def verify(path) -> dict:
    """Re-runs the logged scenario and compares everything the log states. See module docstring.

    Returns:
        ``passed``; ``problems`` (one line each: what is missing, forged or different);
        ``channels`` (topic -> field -> largest difference); ``compared`` (values compared);
        ``versions_differ`` / ``harness_differs``; ``notes``.
    """
    from el_harness.sim import runner, scenario

    data = read_log(path)
    try:
        rec = data.metadata["scenario"]
        config, name, backend = rec["config"], rec["name"], rec["backend"]
        mjcf = data.attachments["model.xml"].decode()
        nominal = data.attachments["nominal.xml"].decode()
    except (KeyError, AttributeError, TypeError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: not a harness run log (missing {exc})") from None
    if not isinstance(config, dict) or not isinstance(name, str) or not isinstance(backend, str):
        raise LogError(f"{path}: not a harness run log (its scenario record is malformed)")
    recorded_versions = data.metadata.get("versions")
    recorded_versions = recorded_versions if isinstance(recorded_versions, dict) else {}
    diffs = version_differences(recorded_versions)
    builds = version_differences(recorded_versions, HARNESS_KEYS)
    check_plugins(path, data.metadata.get("plugins"), config)
    sc = scenario.resolve(config, name, from_log=True)
    notes = list(sc.notes)
    with tempfile.TemporaryDirectory() as tmp:
        fresh_path = Path(tmp) / "verify.mcap"
        result = runner.run(sc, backend, log_file=fresh_path, mjcf_xml=mjcf, nominal_xml=nominal)
        fresh = read_log(fresh_path)
    cmp = _Comparison(0.0 if not diffs else CROSS_VERSION_TOLERANCE)
    fmt = rec.get("log_format", 1)
    if fmt not in range(1, runlog.LOG_FORMAT + 1) or isinstance(fmt, bool):
        cmp.problems.append(f"scenario.log_format {short(fmt)}: not a log format this harness reads "
                            f"(1 to {runlog.LOG_FORMAT})")
    scenario_keys = {"name", "backend", "config"} | ({"log_format"} if fmt != 1 else set())
    if set(rec) != scenario_keys:
        cmp.problems.append(f"the scenario record holds {sorted(rec)}, a format-{fmt} one {sorted(scenario_keys)}")
    if _without(config, set(scenario.REMOVED_KEYS)) != json.loads(json.dumps(sc.config, default=_plain)):
        cmp.problems.append("the scenario record's config is not the fully resolved scenario it re-runs "
                            "(a key missing, added or of another type)")
    if "versions" not in data.metadata:
        cmp.problems.append("the log has no versions record: what it was run with is unknown")
    channels = {}
    for topic in sorted(set(fresh.fields) | set(data.fields)):
        if topic not in data.fields:
            cmp.problems.append(f"channel {topic}: missing from the log (the re-run logs "
                                f"{fresh.message_counts.get(topic, 0)} messages)")
            continue
        if topic not in fresh.fields:
            cmp.problems.append(f"channel {topic}: in the log, not in the re-run")
            continue
        out = {}
        logged, new = data.channels[topic], fresh.channels[topic]
        fresh_fields = set(fresh.fields[topic])
        if isinstance(fmt, int) and fmt < 3:  # the extremes fields came with format 3
            fresh_fields = {f for f in fresh_fields if not EXTREMES_FIELD.fullmatch(f) or f in data.fields[topic]}
        for f in ["t", *sorted(fresh_fields | set(data.fields[topic]))]:
            if f not in logged:
                cmp.problems.append(f"{topic}.{f}: missing from the log")
            elif f not in new:
                cmp.problems.append(f"{topic}.{f}: in the log, not in the re-run")
            else:
                out[f] = cmp.arrays(f"{topic}.{f}", logged[f], new[f])
        channels[topic] = out
    cmp.value("events", [_event(e) for e in data.events], [_event(e) for e in fresh.events])
    run_logged, run_new = data.metadata.get("run"), fresh.metadata["run"]
    if not isinstance(run_logged, dict):
        cmp.problems.append("no run record: the run did not finish or its end was lost (salvaged?); "
                            "status, t_end, steps and events are unconfirmed")
    else:
        if run_logged.get("status") == SALVAGED:
            cmp.problems.append(f"the log was salvaged with data missing (recorded status "
                                f"{run_logged.get('recorded_status')!r}); see its salvage record")
        expected = FORMAT_1_RUN_KEYS if fmt == 1 else set(run_new)
        for k in sorted(expected - set(run_logged)):
            cmp.problems.append(f"run.{k}: missing from the run record (log format {fmt})")
        for k in sorted(set(run_logged) - expected - set(VOLATILE_RUN_KEYS) - {"recorded_status"}):
            cmp.problems.append(f"run.{k}: not part of a format-{fmt} run record")
        if run_logged.get("message_counts") != data.message_counts:
            cmp.problems.append(f"run.message_counts: the run record says {short(run_logged.get('message_counts'))}, "
                                f"the log holds {short(data.message_counts)}")
        for k in sorted(set(run_logged) | set(run_new)):
            if k in VOLATILE_RUN_KEYS:
                continue
            if k == "scenario_sha256" and sc.notes:
                continue  # the record held keys since removed: checked against the record itself below
            if k in run_logged and k in run_new:
                cmp.value(f"run.{k}", run_logged[k], run_new[k])
            elif k in run_logged and k in LEGACY_RUN_KEYS and fmt == 1:
                notes.append(f"run.{k} ignored: {LEGACY_RUN_KEYS[k]}")
    metrics_logged, metrics_new = data.metadata.get("metrics"), fresh.metadata["metrics"]
    if not isinstance(metrics_logged, dict):
        cmp.problems.append("no metrics record: the run's metrics are unconfirmed")
    else:
        strip = lambda m: {k: v for k, v in m.items() if k not in VOLATILE_METRICS}  # noqa: E731
        cmp.value("metrics", strip(metrics_logged), strip(metrics_new))
    for name_ in ("model.xml", "nominal.xml"):
        if data.attachments.get(name_) != fresh.attachments.get(name_):
            cmp.problems.append(f"attachment {name_}: differs from the MJCF the re-run compiled")
    if isinstance(run_logged, dict):
        if run_logged.get("mjcf_sha256") not in (None, hashlib.sha256(data.attachments["model.xml"]).hexdigest()):
            cmp.problems.append("run.mjcf_sha256 does not match the model.xml attachment")
        if run_logged.get("scenario_sha256") not in (None, runlog.scenario_sha256(config)):
            cmp.problems.append("run.scenario_sha256 does not match the scenario record")
    horizon = runner.horizon_note(sc) if backend == "engine" else ""
    if horizon and any("shape" in p for p in cmp.problems):
        notes.append(f"{horizon}; older builds rounded to the nearest step, so a log they wrote holds other rows")
    if cmp.values == 0 or not channels:
        cmp.problems.append("nothing was compared: the log holds no data channel")
    passed = not cmp.problems
    return {"log": str(path), "scenario": name, "backend": backend, "versions_differ": diffs, "harness_differs": builds,
            "bit_identical": cmp.identical and not cmp.problems, "tolerance": cmp.tolerance,
            "worst_relative_diff": cmp.worst, "compared": cmp.values, "passed": passed, "problems": cmp.problems,
            "notes": notes, "status_logged": run_logged.get("status") if isinstance(run_logged, dict) else None,
            "status_now": result.status, "channels": channels}


def check_plugins(path, record, config: dict) -> None:
    """LogError (one line) unless every plug-in the log ran is found in this environment with
    the sources the log recorded, checked *before* anything is imported: a log is data, and
    the code a re-run executes is the user's own, never what came inside the log (its
    ``plugin/...`` attachments are for reading only).

    A plant or law the scenario names by reference (not a built-in's name) needs a record;
    one registered from code without a reference must be registered again by the caller.
    """
    from el_harness import plugins

    record = record if isinstance(record, dict) else {}
    named = {"plant": (config.get("model") or {}).get("name"), "law": (config.get("controller") or {}).get("law")}
    for kind, name in named.items():
        rec = record.get(kind)
        if rec is None:
            if isinstance(name, str) and plugins.is_reference(name):
                raise LogError(f"{path}: the {kind} {name!r} is a plug-in the log has no plugins record for; "
                               f"not importing it")
            continue
        if not isinstance(rec, dict) or not isinstance(rec.get("reference"), str) or rec["reference"] != name:
            raise LogError(f"{path}: the plugins record's {kind} does not match the scenario's ({short(name)})")
        if not plugins.is_reference(rec["reference"]):
            continue  # registered from code by name: the caller registers it again
        found = plugins.locate(rec["reference"])
        if found is None:
            raise LogError(f"{path}: the {kind} plug-in {rec['reference']!r} this log ran is not importable here "
                           f"(install it or put it on PYTHONPATH; the log's plugin/{kind}/ attachments show its source)")
        now = plugins.files_sha256(*found)
        if now != rec.get("sources_sha256"):
            raise LogError(f"{path}: the {kind} plug-in {rec['reference']!r} has changed since the log was written "
                           f"(sources sha256 {now[:12]}…, the log's {str(rec.get('sources_sha256'))[:12]}…); "
                           f"not re-running it")


def _without(config: dict, dotted: set) -> dict:
    """``config`` less the dotted keys (those ``resolve(..., from_log=True)`` dropped)."""
    out = json.loads(json.dumps(config))
    for key in dotted:
        *path, last = key.split(".")
        t = out
        for p in path:
            t = t.get(p, {}) if isinstance(t, dict) else {}
        if isinstance(t, dict):
            t.pop(last, None)
    return out


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


def _event(e: dict) -> dict:
    return {k: e.get(k) for k in ("t", "level", "name", "message")}
