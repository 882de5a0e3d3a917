"""The runner's log: one MCAP per run, written as the run goes (``el_harness.log`` format).

``logs/<scenario>-<backend>-<UTC time>-<run id>.mcap`` (or under ``--out DIR``) holds:

- channels ``/state`` (q, q̇), ``/reference``, ``/tracking`` (y, e, ė, ρ, margin ρ − |e|),
  ``/control`` (u, applied disturbance), ``/internals`` (controller states ξ, θ̂ and the law's
  signals: S, Λ, Y, gains), ``/residual`` (engine runs: true analytic model against the
  engine's qacc at each logged state) and ``/events`` (start, constraint violation, boundary,
  divergence, end) in Foxglove's Log shape;
- metadata ``scenario`` (the fully resolved scenario), ``versions`` (written at the start, so
  a killed run's log still says what it was) and, at the end, ``run`` (duration, notes, status,
  t_end, steps, wall time, message counts, sha256 of the scenario record and of the MJCF) and
  ``metrics``;
- attachments ``model.xml`` (the exact MJCF the engine compiled, variants and mismatch
  applied) and ``nominal.xml`` (the controller's nominal model).
"""

from __future__ import annotations

import datetime
import functools
import queue
import threading
import hashlib
import json
import os
import platform
import subprocess
import uuid
from pathlib import Path

import numpy as np

from el_harness.log.layout import Layout
from el_harness.status import Status
from el_harness.log import RunLogWriter

def default_dir() -> Path:
    """``$HARNESS_LOG_DIR`` or ``logs/`` under the current directory."""
    return Path(os.environ.get("HARNESS_LOG_DIR", "logs"))


LOG_FORMAT = 3
"""What a log's records hold (``replay.verify`` reads each format by its own rules). 1 (no
``log_format`` entry): run records with ``seed``; 2: run records with ``duration`` and
``notes`` instead, a run record also for a run that raised, ``log_format`` in the scenario
record; 3: beside every field of a data channel, ``min_<field>`` and ``max_<field>``, its
extremes over the samples since the previous message (``el_harness.log.layout``)."""
FLUSH_INTERVAL = 0.5  # s of sim time: a SIGKILL loses at most this much


@functools.lru_cache(maxsize=1)
def versions() -> dict:
    import dm_control
    import mcap
    import mujoco
    import numba
    import scipy

    from el_harness import __version__

    return {"harness": __version__, "git_commit": _git_commit(), "mujoco": mujoco.__version__,
            "dm_control": getattr(dm_control, "__version__", _dist_version("dm-control")),
            "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
            "mcap": getattr(mcap, "__version__", _dist_version("mcap")),
            "python": platform.python_version(), "platform": platform.platform()}


def _dist_version(name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def _git_commit() -> str:
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if out.returncode != 0:
        return "unknown"
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def scenario_sha256(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()


def log_path(out_dir: Path, scenario: str, backend: str) -> Path:
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return Path(out_dir) / f"{scenario}-{backend}-{stamp}-{uuid.uuid4().hex[:8]}.mcap"


class ThreadedSink:
    """Hands row blocks to a writer thread so encoding overlaps the (GIL-free) engine loop.

    ``rows`` queues a block (at most ``depth`` pending, so memory stays bounded and a crash
    loses no more than the writer's flush window plus the block being encoded and the one
    queued: ``FLUSH_INTERVAL + 2 BLOCK_SECONDS`` of sim time); an error in the thread is raised
    by the next ``rows`` or by ``join``.
    """

    def __init__(self, sink, depth: int = 1):
        self.sink = sink
        self.q: queue.Queue = queue.Queue(maxsize=depth)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._work, name="harness-log", daemon=True)
        self.thread.start()

    def _work(self):
        while True:
            block = self.q.get()
            if block is None:
                return
            if self.error is None:
                try:
                    self.sink.rows(block)
                except BaseException as exc:  # noqa: BLE001 - re-raised in the runner's thread
                    self.error = exc

    def rows(self, block: np.ndarray) -> None:
        if self.error is not None:
            raise self.error
        self.q.put(block)

    def join(self) -> None:
        self.q.put(None)
        self.thread.join()
        if self.error is not None:
            raise self.error


def channel_mapping(layout: Layout, backend: str) -> dict:
    """topic -> {field: (layout column, sub-slice)}; ``/residual`` only for engine runs."""
    mapping = layout.channels()
    if backend == "engine":
        mapping["/residual"] = {"residual": ("residual", None)}
    return mapping


def channel_columns(layout: Layout, backend: str) -> dict[str, np.ndarray]:
    """topic -> the runner-row columns of its messages, in message order (t, then each field):
    ``records[:, columns]`` is the block ``RunLogWriter.write_block`` takes, the one ``write``
    would assemble from ``channel_arrays``' fields (one gather instead of a split and a copy
    per field)."""
    cols = layout.columns()
    every = range(layout.width)
    out = {}
    for topic, fields in channel_mapping(layout, backend).items():
        picked = [0]
        for c, sub in fields.values():
            picked += every[cols[c]][sub] if sub is not None else every[cols[c]]
        out[topic] = np.array(picked, dtype=np.intp)
    return out


def channel_arrays(layout: Layout, records: np.ndarray, backend: str) -> dict:
    """The logged channels of a block of runner rows: topic -> {"t", field: (n, width)}."""
    cols = layout.columns()
    out = {}
    for topic, fields in channel_mapping(layout, backend).items():
        arrays = {"t": records[:, 0]}
        for f, (c, sub) in fields.items():
            a = records[:, cols[c]]
            arrays[f] = a[:, sub] if sub is not None else a
        out[topic] = arrays
    return out


class RunLog:
    """Sink for the runner: rows in, MCAP channels out."""

    def __init__(self, path: Path, scenario, backend: str, layout: Layout, true_plant, nominal_plant):
        from el_harness.safeout import output_dir

        output_dir(path.parent)
        self.layout = layout
        self.backend = backend
        self.cols = layout.columns()
        self.mapping = channel_mapping(layout, backend)
        self.counts = {topic: 0 for topic in self.mapping}
        self.gather = channel_columns(layout, backend)
        self.writer = RunLogWriter(path, flush_interval=FLUSH_INTERVAL)
        for topic, fields in self.mapping.items():
            self.writer.add_channel(topic, {f: self._width(c, sub) for f, (c, sub) in fields.items()})
        self.config = scenario.config
        self.scenario_name = scenario.name
        self.mjcf = true_plant.xml
        self.writer.metadata("scenario", {"name": scenario.name, "backend": backend, "config": scenario.config,
                                          "log_format": LOG_FORMAT})
        self.writer.metadata("versions", versions())
        self.writer.attachment("model.xml", "application/xml", true_plant.xml.encode())
        self.writer.attachment("nominal.xml", "application/xml", nominal_plant.xml.encode())
        self._plugins(scenario, nominal_plant)
        self.path = path

    def _plugins(self, scenario, plant) -> None:
        """A ``plugins`` record (kind -> name, reference, sources' SHA-256) and each plug-in's
        source files as attachments ``plugin/<kind>/<path>``: what ``replay --verify`` checks
        the user's environment against, and what a reader can see. Logs of built-ins have none."""
        from el_harness import controllers, models, plugins

        module = getattr(plant, "module", None)
        records = {}
        if module is not None and (rec := models.plugin_record(module)):
            records["plant"] = rec
        if (rec := controllers.plugin_record(scenario.law)):
            records["law"] = rec
        if not records:
            return
        self.writer.metadata("plugins", records)
        for kind, rec in records.items():
            found = plugins.locate(rec["reference"])
            if found is None:
                continue  # registered from code without a reference: nothing to attach
            folder, paths = found
            for p in paths:
                self.writer.attachment(f"plugin/{kind}/{p.relative_to(folder).as_posix()}", "text/x-python",
                                       p.read_bytes())

    def _width(self, col: str, sub) -> int:
        s = self.cols[col]
        n = s.stop - s.start
        return len(range(n)[sub]) if sub is not None else n

    def rows(self, block: np.ndarray) -> None:
        for topic, columns in self.gather.items():
            self.writer.write_block(topic, block[:, columns])
            self.counts[topic] += block.shape[0]

    def finish(self, result) -> Path:
        for ev in result.events:
            self.writer.event(ev["t"], ev["level"], ev["name"], ev["message"])
        counts = dict(self.counts)
        counts["/events"] = len(result.events)
        self.writer.metadata("run", {
            "scenario": result.scenario, "backend": result.backend, "duration": result.duration, "notes": result.notes,
            "status": result.status, "message": result.message, "t_end": result.t_end, "steps": result.steps,
            "wall_time": result.wall_time, "message_counts": counts,
            "scenario_sha256": scenario_sha256(self.config),
            "mjcf_sha256": hashlib.sha256(self.mjcf.encode()).hexdigest(),
            "final_state": result.final_state, "pid": os.getpid()})
        self.writer.metadata("metrics", result.metrics)
        return self.writer.close()

    def abort(self, exc: BaseException | None = None) -> None:
        """Closes the file after an error inside the run: what was written stays readable, and
        a run record with status ``error`` (``interrupted`` for a KeyboardInterrupt) and the
        error's one line says the run did not finish, so the log never looks like a result."""
        status = Status.INTERRUPTED if isinstance(exc, KeyboardInterrupt) else Status.ERROR
        message = " ".join(str(exc).split()) if exc is not None else ""
        if exc is not None and type(exc).__name__ not in message:
            message = f"{type(exc).__name__}: {message}" if message else type(exc).__name__
        try:
            counts = dict(self.counts)
            counts["/events"] = 1
            self.writer.event(0.0, "ERROR", "runner", f"the run stopped on an error: {message}")
            self.writer.metadata("run", {"scenario": self.scenario_name, "backend": self.backend,
                                         "status": status, "message": message, "message_counts": counts,
                                         "scenario_sha256": scenario_sha256(self.config),
                                         "mjcf_sha256": hashlib.sha256(self.mjcf.encode()).hexdigest()})
        except Exception:  # noqa: BLE001 - the original error is the one to report
            pass
        try:
            self.writer.close()
        except Exception:  # noqa: BLE001
            pass
