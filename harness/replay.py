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

import tempfile
from pathlib import Path

import numpy as np

from harness import runlog
from harness.errors import LogError
from harness.mcaplog import read_log, read_summary

CROSS_VERSION_TOLERANCE = 1e-6
VERSION_KEYS = ("mujoco", "dm_control", "numpy", "scipy", "numba", "python", "platform")
HARNESS_KEYS = ("harness", "git_commit")


def summary(path) -> dict:
    """Scenario, status, metrics and channel counts from the log's summary section."""
    s = read_summary(path)
    meta = s.get("metadata", {})
    run = meta.get("run")
    return {
        "log": str(path),
        "scenario": meta.get("scenario", {}).get("name"),
        "backend": meta.get("scenario", {}).get("backend"),
        "status": run["status"] if run else "unfinished (no run record)",
        "message": run.get("message", "") if run else "",
        "t_end": run.get("t_end") if run else s.get("end_time"),
        "metrics": meta.get("metrics"),
        "versions": meta.get("versions"),
        "channels": {k: v["messages"] for k, v in s["channels"].items()},
        "run_record_counts": run.get("message_counts") if run else None,
    }


def version_differences(recorded: dict, keys=VERSION_KEYS) -> dict:
    """{key: (recorded, now)} for the ``keys`` whose recorded value is not this process's."""
    now = runlog.versions()
    return {k: (recorded.get(k), now.get(k)) for k in keys if recorded.get(k) != now.get(k)}


def verify(path) -> dict:
    """Re-runs the logged scenario and compares every logged signal. See module docstring."""
    from harness import runner, scenario

    data = read_log(path)
    try:
        rec = data.metadata["scenario"]
        config, name, backend = rec["config"], rec["name"], rec["backend"]
        mjcf = data.attachments["model.xml"].decode()
        nominal = data.attachments["nominal.xml"].decode()
    except (KeyError, AttributeError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: not a harness run log (missing {exc})") from None
    diffs = version_differences(data.metadata.get("versions", {}))
    builds = version_differences(data.metadata.get("versions", {}), HARNESS_KEYS)
    sc = scenario.resolve(config, name)
    with tempfile.TemporaryDirectory() as tmp:
        result = runner.run(sc, backend, log_file=Path(tmp) / "verify.mcap", mjcf_xml=mjcf, nominal_xml=nominal)
    fresh = runlog.channel_arrays(result.layout, result.records, backend)
    channels = {}
    identical = True
    worst = 0.0
    for topic, fields in data.channels.items():
        if topic not in fresh:
            raise LogError(f"{path}: channel {topic} has no counterpart in the re-run")
        out = {}
        for f, logged in fields.items():
            new = fresh[topic][f]
            if new.shape != logged.shape:
                out[f] = {"max_abs_diff": float("inf"), "note": f"shape {logged.shape} logged, {new.shape} now"}
                identical = False
                worst = float("inf")
                continue
            same = bool(np.array_equal(new, logged, equal_nan=True))
            identical &= same
            with np.errstate(invalid="ignore"):
                d = np.abs(new - logged)
            d = np.where(np.isnan(new) & np.isnan(logged), 0.0, d)
            scale = max(float(np.nanmax(np.abs(logged))) if logged.size else 0.0, 1.0)
            mad = float(np.nanmax(d)) if d.size else 0.0
            if np.any(np.isnan(d)):
                mad = float("inf")
            out[f] = {"max_abs_diff": mad, "relative": mad / scale, "identical": same}
            worst = max(worst, mad / scale)
        channels[topic] = out
    same_versions = not diffs
    tolerance = 0.0 if same_versions else CROSS_VERSION_TOLERANCE
    passed = identical if same_versions else worst <= tolerance
    return {"log": str(path), "scenario": name, "backend": backend, "versions_differ": diffs, "harness_differs": builds,
            "bit_identical": identical, "tolerance": tolerance, "worst_relative_diff": worst,
            "passed": passed, "status_logged": data.metadata.get("run", {}).get("status"),
            "status_now": result.status, "channels": channels}
