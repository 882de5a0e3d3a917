"""Tampered run logs for the verification tests and the reliability campaign.

Each tampering reads a real run log, changes one kind of thing and writes a *valid* MCAP
(fresh CRCs, consistent summary) with :class:`~el_harness.log.RunLogWriter`, so that only
``replay --verify``'s comparison can catch it, never the reader's integrity checks.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np

from el_harness.log import LogData, RunLogWriter, read_log

LEVELS = {1: "DEBUG", 2: "INFO", 3: "WARNING", 4: "ERROR", 5: "FATAL"}
DT = 1e-3


def synthetic_log(path: Path, topics: dict, n: int, block: int, run_record: bool = True) -> Path:
    """A finished log of ``topics`` ({topic: {field: width}}): n rows each at 1 kHz, a flush (a
    chunk) every ``block`` rows, two events, and a run record with its counts."""
    t_all = np.arange(n) * DT
    with RunLogWriter(path, flush_interval=block * DT) as w:
        for topic, f in topics.items():
            w.add_channel(topic, f)
        w.metadata("scenario", {"name": "synthetic"})
        w.event(0.0, "INFO", "runner", "start")
        for a in range(0, n, block):
            t = t_all[a:a + block]
            for topic, f in topics.items():
                w.write(topic, t, **{k: np.stack([np.sin(t * (j + 1))] * wd, axis=1)
                                     for j, (k, wd) in enumerate(f.items())})
        w.event(t_all[-1], "INFO", "runner", "end")
        if run_record:
            w.metadata("run", {"status": "completed", "t_end": float(t_all[-1]),
                               "message_counts": {"/events": 2, **{t: n for t in topics}}})
    return path


def write(data: LogData, dst: Path) -> Path:
    """Writes ``data`` (channels, fields, events, metadata, attachments) as a new run log."""
    with RunLogWriter(dst) as w:
        for topic in data.fields:
            if topic in data.channels:
                w.add_channel(topic, {f: data.fields[topic][f] for f in data.fields[topic]
                                      if f in data.channels[topic]})
        for name, rec in data.metadata.items():
            w.metadata(name, rec)
        for name, blob in data.attachments.items():
            w.attachment(name, "application/xml", blob)
        for topic, fields in data.channels.items():
            if topic not in data.fields:
                continue
            arrays = {k: v for k, v in fields.items() if k != "t"}
            if len(fields["t"]):
                w.write(topic, fields["t"], **arrays)
        for ev in data.events:
            w.event(ev["t"], LEVELS[ev["level"]], ev["name"], ev["message"])
    return dst


def copy_of(data: LogData) -> LogData:
    return dataclasses.replace(data, channels={t: {k: v.copy() for k, v in f.items()} for t, f in data.channels.items()},
                               events=copy.deepcopy(data.events), metadata=copy.deepcopy(data.metadata),
                               attachments=dict(data.attachments), fields=copy.deepcopy(data.fields))


# --- the tamperings: each takes a LogData copy and a numpy Generator, returns a description ----

def drop_channel(d: LogData, rng) -> str:
    topic = str(rng.choice(sorted(d.channels)))
    del d.channels[topic]
    del d.fields[topic]
    return f"channel {topic} removed"


def keep_only_state_q(d: LogData, rng) -> str:
    d.channels = {"/state": {"t": d.channels["/state"]["t"], "q": d.channels["/state"]["q"]}}
    d.fields = {"/state": {"q": d.fields["/state"]["q"]}}
    return "only /state.q kept"


def drop_field(d: LogData, rng) -> str:
    topic = str(rng.choice([t for t in sorted(d.channels) if len(d.fields[t]) > 1]))
    field = str(rng.choice(sorted(d.fields[topic])))
    del d.channels[topic][field]
    return f"field {topic}.{field} removed"


def drop_rows(d: LogData, rng) -> str:
    topic = str(rng.choice(sorted(d.channels)))
    n = len(d.channels[topic]["t"])
    a = int(rng.integers(0, n))
    b = int(rng.integers(a + 1, n + 1))
    d.channels[topic] = {k: np.delete(v, np.s_[a:b], axis=0) for k, v in d.channels[topic].items()}
    return f"rows {a}:{b} of {topic} removed"


def _pick_value(d: LogData, rng):
    topic = str(rng.choice(sorted(d.channels)))
    field = str(rng.choice(sorted(d.fields[topic])))
    a = d.channels[topic][field]
    return topic, field, a, int(rng.integers(0, a.shape[0])), int(rng.integers(0, a.shape[1]))


def nudge_value(d: LogData, rng) -> str:
    """One ulp: caught only where bit identity is required (same versions)."""
    topic, field, a, i, j = _pick_value(d, rng)
    a[i, j] = np.nextafter(a[i, j], np.inf) if np.isfinite(a[i, j]) else 0.0
    return f"{topic}.{field}[{i}, {j}] moved by one ulp"


def change_value(d: LogData, rng) -> str:
    """1e-3 of the value plus 1e-3: past the cross-version tolerance too."""
    topic, field, a, i, j = _pick_value(d, rng)
    a[i, j] = a[i, j] * (1 + 1e-3) + 1e-3 if np.isfinite(a[i, j]) else 0.0
    return f"{topic}.{field}[{i}, {j}] changed by 1e-3"


def nan_channel(d: LogData, rng) -> str:
    topic = str(rng.choice(sorted(d.channels)))
    for f in d.fields[topic]:
        d.channels[topic][f][:] = np.nan
    return f"every value of {topic} set to NaN"


def forge_metric(d: LogData, rng) -> str:
    m = d.metadata["metrics"]
    key = str(rng.choice(["peak_abs_u", "control_energy", "total_variation_u", "max_abs_error", "final_abs_error",
                          "samples"]))
    v = m[key]
    m[key] = [x * 0.5 + 1e-3 for x in v] if isinstance(v, list) else v * 0.5 + 1
    return f"metrics.{key} forged"


def drop_metric(d: LogData, rng) -> str:
    from el_harness.replay import VOLATILE_METRICS

    key = str(rng.choice(sorted(k for k in d.metadata["metrics"] if k not in VOLATILE_METRICS)))
    del d.metadata["metrics"][key]
    return f"metrics.{key} removed"


def forge_run_record(d: LogData, rng) -> str:
    run = d.metadata["run"]
    key = str(rng.choice(["status", "t_end", "steps", "message", "final_state"]))
    forged = {"status": "diverged" if run["status"] == "completed" else "completed", "t_end": run["t_end"] * 0.5,
              "steps": run["steps"] + 1, "message": "forged", "final_state": {"q": [0.0, 0.0]}}
    run[key] = forged[key]
    return f"run.{key} forged"


def drop_run_key(d: LogData, rng) -> str:
    key = str(rng.choice(sorted(k for k in d.metadata["run"] if k not in ("wall_time", "pid"))))
    del d.metadata["run"][key]
    return f"run.{key} removed"


def drop_record(d: LogData, rng) -> str:
    name = str(rng.choice(["run", "metrics"]))
    del d.metadata[name]
    return f"metadata {name} removed"


def drop_events(d: LogData, rng) -> str:
    k = int(rng.integers(0, len(d.events)))
    del d.events[k]
    return f"event {k} removed"


def forge_consistent_counts(d: LogData, rng) -> str:
    """Rows removed and the run record's counts edited to match: only the re-run can tell."""
    what = drop_rows(d, rng)
    d.metadata["run"]["message_counts"] = {t: len(c["t"]) for t, c in d.channels.items()} | {
        "/events": len(d.events)}
    return what + ", run record's counts edited to match"


TAMPERINGS = (drop_channel, keep_only_state_q, drop_field, drop_rows, nudge_value, change_value, nan_channel,
              forge_metric, drop_metric, forge_run_record, drop_run_key, drop_record, drop_events,
              forge_consistent_counts)
SAME_VERSIONS_ONLY = (nudge_value,)
"""Tamperings below the cross-version tolerance: a FAIL is required only with the same versions."""


def tampered(src: Path, dst: Path, tampering, rng, *, versions: dict | None = None) -> str:
    """Writes ``src`` with ``tampering`` applied (and ``versions`` merged into the versions record)."""
    d = copy_of(read_log(src))
    what = tampering(d, rng)
    if versions:
        d.metadata["versions"] = {**d.metadata["versions"], **versions}
    write(d, dst)
    return what
