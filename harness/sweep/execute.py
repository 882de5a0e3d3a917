"""Sweeps at scale: ``harness sweep SPEC.toml`` runs every point of a sweep file in parallel.

The parent validates every run (``sweepspec.validate``) before any starts and keys it
(``sweepspec.SweepSpec.run_key``: its resolved scenario, the backend and the hash of the
harness's sources), skips the runs a previous invocation with the same ``--out`` already
finished under the same key with their log still there (``sweeptable``: resume), plans tasks
and hands them to an executor: a local process pool (``concurrent.futures``, one worker per
core by default) or, with ``--scheduler tcp://...`` (or the spec's ``scheduler``), a Dask
cluster through ``dask.distributed.Client.get_executor``, the same code path. Rows are
written as soon as their task returns.

Resume never reports a result that is not the current configuration's, and never drops one:
the key changes when the base scenario file, a default or the code does, so such a run is run
again; the old row is moved to ``OUT/superseded.jsonl`` (counted in the summary), not deleted.
A sweep with other columns (varied parameters, collected metrics) than the table in OUT is
refused in one line before OUT is touched (``sweeptable.check_identity``). A reused row takes
the run's current index, and its log is renamed to match.

Tasks: on the engine backend, runs that share a compiled model (``batch_backend.group_key``)
go in chunks of up to ``batch_size`` simulations stepped together by one
``mujoco.batch.Batch`` (bit-identical to running them one by one); chunks are sized so that
there are about four per worker and handed out largest first. Other backends (and
``batch_size = 1``) run one run per task.

Failures never lose a row: a run that diverges is a row with its status, an exception in a
worker is an ``error`` row with a one-line message, a worker process that dies has its
runs retried (split one per task) and, after ``MAX_ATTEMPTS``, reported as ``error``.

Stop signals (``el_harness.signals``): SIGINT and SIGTERM alike. The first stops handing out
work, forwards the same signal to the local workers and waits for the runs in flight (they
stop at their next block with status ``interrupted``, which a rerun runs again; a task a
worker takes after the signal starts nothing; on Dask, tasks not yet started are cancelled and
running ones finish); the rows of finished runs are kept and the table and summary written as
usual. The second abandons the runs in flight (their workers are killed: a worker's own stop
handler would otherwise keep it running). Every worker has ended when the sweep returns, so the
forkserver and multiprocessing's resource tracker end and are reaped as the command exits
(``pools.end_helpers``). Exit status 130 (SIGINT) or 143 (SIGTERM) when a run is left without its
final row; a signal that comes once every run has its row changes nothing (exit 0).

OUT is locked for the sweep's life (``sweeptable.OutLock``): a second sweep into it refuses.
A scheduler is reached, and heard to answer, within ``SCHEDULER_TIMEOUT`` or the sweep stops
in one line (exit 2) having left nothing in OUT.

Every run leaves an MCAP log ``OUT/logs/<index>-<key>.mcap``; the sweep writes
``OUT/results.csv``, ``OUT/results.jsonl`` and summary figures ``OUT/plots/*.png``
(``el_harness.sweep.plots``). With Dask, workers write logs to the same path on their own
machine (use a shared file system for a remote cluster).
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import dataclasses
import math
import os
import threading
import time
from pathlib import Path

from el_harness import _numba_cache, pools, safeout, signals
from el_harness.log import runlog
from el_harness.numfmt import num
from el_harness.sweep import spec as sweepspec, table as sweeptable  # noqa: E402
from el_harness.errors import HarnessError, InputError  # noqa: E402
from el_harness.status import Status  # noqa: E402
from el_harness.inputs import one_line  # noqa: E402
from el_harness.progress import Progress  # noqa: E402

MAX_ATTEMPTS = 3
"""Tries of a run whose worker process died (a crash that repeats is the run's, not bad luck)."""
TASKS_PER_WORKER = 4
"""Chunks per worker: enough that unequal chunks (timesteps differ) balance at the end."""
MIN_CHUNK = 16
"""Fewest simulations per batch when a group has that many (below, Python's per-batch-step
cost is no longer small against the batch's step)."""
SCHEDULER_TIMEOUT = 10.0
"""Seconds to reach a Dask scheduler and hear its answer: room for a scheduler across a network
or one busy starting, short enough that a wrong address reads as an error, not a hang."""
SCHEMES = ("tcp", "tls")
"""Scheduler address schemes a sweep can use (no scheme: tcp)."""


@dataclasses.dataclass(frozen=True)
class RunItem:
    """What a worker needs to run one point (plain data: it crosses process boundaries)."""

    index: int
    key: str
    values: dict
    overrides: tuple


@dataclasses.dataclass(frozen=True)
class Task:
    """Runs a worker executes together (one batch, or one run)."""

    base: str
    backend: str
    duration: float | None
    runs: tuple
    batched: bool
    threads: int
    log_dir: str
    collect: tuple
    cost: float
    """Estimated work (simulation steps) for largest-first ordering."""
    attempt: int = 1


def log_file(log_dir: str, item: RunItem) -> Path:
    return Path(log_dir) / f"{item.index:05d}-{item.key}.mcap"


def _row(item: RunItem, status: str, message: str, *, t_end=None, steps=None, wall=None, batch=None, log=None,
         metrics: dict | None = None, collect=(), final: bool = True) -> dict:
    row = {"index": item.index, "key": item.key, **item.values, "status": status, "message": message,
           "t_end": t_end, "steps": steps, "wall_time_share": wall, "batch_size": batch, "log": log}
    if metrics is not None:
        row.update(sweeptable.flatten_metrics(metrics, collect))
    row["final"] = final
    return row


def _result_row(item: RunItem, result, collect, batch: int) -> dict:
    """A finished run's row. ``batch``: the simulations stepped together with it (1: alone). A
    batched run has no wall time of its own (its batch steps every simulation at once):
    ``batch_backend.run_batch`` gives each run the batch's time divided by ``batch``, the same
    share for every run of the batch, named as such."""
    return _row(item, result.status, result.message, t_end=result.t_end, steps=result.steps,
                wall=result.metrics.get("wall_time"), batch=batch, log=result.log, metrics=result.metrics,
                collect=collect, final=result.status != Status.INTERRUPTED)


def error_row(item: RunItem, exc: BaseException, *, final: bool = True) -> dict:
    return _row(item, Status.ERROR, one_line(exc, typed=True), final=final)


def _interrupted(item: RunItem) -> dict:
    return _row(item, Status.INTERRUPTED, f"{signals.latched()} before the run started", final=False)


def execute(task: Task) -> list[dict]:
    """Runs a task in a worker; every run gives a row, whatever happens to it."""
    from el_harness.sim import batch_backend, runner, scenario

    rows, ready = [], []
    for item in task.runs:
        try:
            ready.append((item, scenario.load(task.base, list(item.overrides), task.duration)))
        except Exception as exc:  # noqa: BLE001 - becomes the run's error row
            rows.append(error_row(item, exc))
    if signals.latched():  # a worker told to stop (stop_workers_on_signal) starts nothing new
        return rows + [_interrupted(item) for item, _ in ready]
    if task.batched and len(ready) > 1:
        try:
            results = batch_backend.run_batch([sc for _, sc in ready], nthread=task.threads, keep_records=False,
                                              log_files=[log_file(task.log_dir, item) for item, _ in ready])
        except Exception:  # noqa: BLE001 - one by one below, so each run reports its own error
            pass
        else:
            return rows + [_result_row(item, r, task.collect, len(ready)) for (item, _), r in zip(ready, results)]
    for item, sc in ready:
        if signals.latched():
            rows.append(_interrupted(item))
            continue
        try:
            result = runner.run(sc, task.backend, log_file=log_file(task.log_dir, item))
        except Exception as exc:  # noqa: BLE001
            rows.append(error_row(item, exc))
        else:
            rows.append(_result_row(item, result, task.collect, 1))
    return rows


def plan(spec: sweepspec.SweepSpec, todo: list, workers: int, log_dir: Path) -> list[Task]:
    """Tasks for the runs to do, largest first.

    Args:
      todo: (Run, Scenario) pairs.
    """
    from el_harness.sim import batch_backend

    def item(run, sc) -> RunItem:
        return RunItem(run.index, run.key, dict(run.values), tuple(spec.overrides(run)))

    def steps(sc) -> float:
        return sc.duration / sc.timestep

    common = dict(base=spec.base, backend=spec.backend, duration=spec.duration, threads=spec.batch_threads,
                  log_dir=str(log_dir), collect=spec.collect)
    tasks = []
    if spec.backend == "engine" and spec.batch_size > 1:
        groups = collections.defaultdict(list)
        for run, sc in todo:
            groups[batch_backend.group_key(sc)].append((run, sc))
        chunk = min(spec.batch_size, max(MIN_CHUNK, math.ceil(len(todo) / (TASKS_PER_WORKER * workers))))
        for members in groups.values():
            n = math.ceil(len(members) / chunk)
            for k in range(n):
                part = members[k * len(members) // n:(k + 1) * len(members) // n]
                tasks.append(Task(runs=tuple(item(r, s) for r, s in part), batched=True,
                                  cost=len(part) * steps(part[0][1]), **common))
    else:
        for run, sc in todo:
            tasks.append(Task(runs=(item(run, sc),), batched=False, cost=steps(sc), **common))
    tasks.sort(key=lambda t: -t.cost)
    return tasks


PRELOAD = ("el_harness.sweep.execute", "el_harness.sim.batch_backend")
"""What a sweep's workers run, imported once by the forkserver (``pools.process_pool``)."""


class LocalPool:
    """A sweep's local process pool (``pools.process_pool``)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool = self._new()

    def _new(self):
        # A run in flight sees a stop signal through runner.Interrupt and stops at its next block;
        # outside a run the signal latches the worker, which then starts no further run (execute
        # returns ``interrupted`` rows for them), so a task it takes later costs nothing.
        return pools.process_pool(self.workers, preload=PRELOAD)

    def submit(self, task):
        return self.pool.submit(execute, task)

    def restart(self):
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.pool = self._new()

    def interrupt(self, signum: int):
        """Forwards the stop signal to the workers (first interrupt): runs in flight stop at their
        next block. Needed when only this process got it (``timeout``, ``kill PID``)."""
        signals.forward([p.pid for p in pools.processes(self.pool)], signum)

    def abandon(self):
        """Ends the worker processes now (second interrupt). SIGKILL: their stop handler only notes
        SIGTERM. Waited for, so that none outlives the sweep."""
        workers = pools.processes(self.pool)
        for p in workers:
            with contextlib.suppress(OSError, ValueError):
                p.kill()
        self.pool.shutdown(wait=False, cancel_futures=True)
        for p in workers:
            with contextlib.suppress(OSError, ValueError, AssertionError):
                p.join(5.0)  # a killed process ends at once; the bound only guards against the impossible

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


def check_scheduler(address: str) -> str:
    """The address's scheme, when a sweep can use it (``SCHEMES``; none given: tcp).

    Raises:
      InputError: another scheme. ``ucx://`` needs a UCX communication backend that ``.[cluster]``
        does not install and this command cannot set up; ``inproc://`` reaches only a scheduler in
        this very process.
    """
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in SCHEMES:
        why = (" (UCX needs its own communication backend, which .[cluster] does not install)" if scheme == "ucx"
               else "")
        raise InputError(f"scheduler {address}: {scheme}:// is not supported{why}; use tcp://HOST:PORT "
                         "(or tls://HOST:PORT with certificates in Dask's configuration)")
    if not rest:
        raise InputError(f"scheduler {address}: no host and port (use {scheme}://HOST:PORT)")
    return scheme


def _tls_security():
    """Dask's security settings for tls:// (certificates come from Dask's configuration: the CLI
    takes none), or InputError when it names none."""
    from distributed.security import Security

    security = Security()
    if security.get_connection_args("client").get("ssl_context") is None:
        raise InputError("a tls:// scheduler needs the client's certificates, which harness sweep reads from "
                         "Dask's configuration: set distributed.comm.tls.ca-file, distributed.comm.tls.client.cert "
                         "and distributed.comm.tls.client.key (e.g. DASK_DISTRIBUTED__COMM__TLS__CA_FILE=...), "
                         "or use tcp://")
    return security


def _hello(address: str, connection_args: dict, timeout: float) -> None:
    """Connects to the scheduler and asks who it is, all within ``timeout`` seconds.

    ``Client(timeout=...)`` bounds only the TCP connection: a server that accepts and never
    answers holds its handshake forever. This asks on a thread of its own (an event loop of its
    own, whatever the caller runs) and gives up at the deadline.

    Raises:
      InputError: no answer in time, no connection, or an answer that is not a scheduler's.
    """
    import asyncio

    from distributed.comm import connect

    async def ask():
        comm = await connect(address, timeout=timeout, **connection_args)
        try:
            await comm.write({"op": "identity", "reply": True, "n_workers": 0})
            return await comm.read()
        finally:
            comm.abort()

    box = {}

    def run():
        try:
            box["reply"] = asyncio.run(asyncio.wait_for(ask(), timeout))
        except BaseException as exc:  # noqa: BLE001 - reported below, in the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=run, name="harness-scheduler-hello", daemon=True)
    thread.start()
    thread.join(timeout + 2.0)  # wait_for ends the thread at the deadline; the margin is its own clean-up
    where = f"the Dask scheduler at {address}"
    if thread.is_alive() or isinstance(box.get("error"), (TimeoutError, asyncio.TimeoutError)):
        raise InputError(f"{where} did not answer within {num(timeout, 's')} (is it a Dask scheduler, and running?)")
    if "error" in box:
        raise InputError(f"cannot reach {where}: {one_line(box['error'], typed=True)}")
    reply = box.get("reply")
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise InputError(f"{where} answered, but not as a Dask scheduler")


class DaskPool:
    """A Dask cluster used as a concurrent.futures Executor (``Client.get_executor``)."""

    def __init__(self, address: str, timeout: float | None = None):
        timeout = SCHEDULER_TIMEOUT if timeout is None else timeout
        scheme = check_scheduler(address)
        try:
            from dask.distributed import Client
        except ImportError:
            raise InputError('the Dask scheduler needs dask: pip install ".[cluster]"') from None
        security = _tls_security() if scheme == "tls" else None
        args = security.get_connection_args("client") if security is not None else {}
        _hello(address, args, timeout)
        try:
            # answered a moment ago: the client's own handshake follows at once
            self.client = Client(address, timeout=f"{timeout}s", security=security)
        except Exception as exc:  # noqa: BLE001 - any failure to connect is the address's, in one line
            raise InputError(f"cannot reach the Dask scheduler at {address}: {one_line(exc, typed=True)}") from None
        self.pool = self.client.get_executor(pure=False)
        self.workers = max(1, sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values()))

    def submit(self, task):
        return self.pool.submit(execute, task)

    def restart(self):
        pass

    def interrupt(self, signum: int):
        """Remote workers cannot be signalled: cancelled tasks do not start, running ones finish."""

    def abandon(self):
        self.close()

    def close(self):
        try:
            self.pool.shutdown(wait=False)
        finally:
            self.client.close()


class _Stop:
    """SIGINT and SIGTERM for a sweep's life (main thread only): the first sets ``flag`` (the
    sweep stops handing out work and finishes), the second raises KeyboardInterrupt while there
    are runs to abandon (``abandonable``: the warm-up and the pool's life), later ones, and any
    once the pool is closed (the rows are in; the table and summary take moments), are only
    noted. Each is noted in ``el_harness.signals`` (the exit code says which came), and so is one
    that a run in this process caught itself (``runner.Interrupt`` during the warm-up): every
    signal noted since entry counts."""

    def __init__(self):
        self._mark = signals.mark()
        self._scope = None
        self.abandonable = False

    @property
    def flag(self) -> bool:
        return bool(signals.received_since(self._mark))

    def __enter__(self):
        self._mark = signals.mark()
        self._scope = signals.handled(self._react)
        self._scope.__enter__()
        return self

    def _react(self, name: str):
        if len(signals.received_since(self._mark)) == 2 and self.abandonable:  # the second, just noted
            raise KeyboardInterrupt(name)

    def __exit__(self, *exc):
        self._scope.__exit__(None, None, None)
        self._scope = None
        return False


def warm_up(spec: sweepspec.SweepSpec, scenarios: list) -> None:
    """Compiles (or loads) the backend's kernels once here, so that the workers load them from
    numba's cache instead of each compiling them at the same time."""
    import dataclasses as dc

    from el_harness.sim import batch_backend, runner

    if spec.backend == "engine" and spec.batch_size > 1:
        batch_backend.warm_up()
    sc = scenarios[0]
    try:
        runner.run(dc.replace(sc, duration=2 * sc.control_period, log_enabled=False), spec.backend)
    except HarnessError:
        pass  # only compiling matters here; the run itself is one of the sweep's


@dataclasses.dataclass
class Resume:
    """What a previous invocation left in OUT, matched to the current runs (read only)."""

    kept: dict
    """Run key -> its finished row, to reuse (index and log already the current run's)."""
    renames: list
    """(key, log as it is, log as the current index names it) for the kept rows whose index moved."""
    superseded: list
    """Rows whose key no current run has (an earlier configuration): moved, never dropped."""
    log_missing: int
    """Finished rows of current runs whose log is gone (run again)."""


def match_previous(runs: list, previous: dict, log_dir: Path) -> Resume:
    """Which previous rows are reused as they are, which runs run again, which rows are superseded.

    A row is reused when its key is a current run's, it is final and its log exists (an
    ``error`` row, which has no log, needs none); it takes the run's index and values.
    """
    current = {run.key for run in runs}
    res = Resume({}, [], [r for k, r in previous.items() if k not in current], 0)
    for run in runs:
        row = previous.get(run.key)
        if row is None or not row.get("final", True):
            continue
        row = {**row, "index": run.index, **run.values}
        if row.get("log") is not None:
            log = Path(row["log"])
            local = log_dir / log.name  # OUT moved or copied: its own logs/ is where the log is now
            log = local if local.is_file() else log
            if not log.is_file():
                res.log_missing += 1
                continue
            target = log_file(str(log_dir), RunItem(run.index, run.key, {}, ()))
            if log.parent == log_dir and log != target:
                res.renames.append((run.key, log, target))
                log = target
            row["log"] = str(log)
        elif row.get("status") != Status.ERROR:
            res.log_missing += 1  # a run that produced a result logs it: the log is what is missing
            continue
        res.kept[run.key] = row
    return res


def _open_out(spec: sweepspec.SweepSpec, out: Path, log_dir: Path, res: Resume, had_rows: bool):
    """Writes what resuming changes in OUT: manifest, superseded rows (first), logs renamed, the table
    without the superseded rows; returns the superseded file (None: none)."""
    param_keys = [p.key for p in spec.params]
    out.mkdir(parents=True, exist_ok=True)
    log_dir.mkdir(exist_ok=True)
    sweeptable.write_manifest(out, param_keys, spec.collect, spec=spec.name, base=spec.base, backend=spec.backend,
                              sources_sha256=_numba_cache.sources_sha256())
    moved = sweeptable.supersede(out, res.superseded) if res.superseded else None
    for key, old, new in res.renames:
        try:
            os.replace(old, new)
        except OSError:
            res.kept[key]["log"] = str(old)  # a name that does not match the index beats a row without its log
    if had_rows:
        sweeptable.write_tables(out, list(res.kept.values()), param_keys)
    return moved


def _new_folders(path: Path) -> list[Path]:
    """The folders ``safeout.output_dir(path)`` would create, deepest first."""
    made = []
    while not os.path.lexists(path) and path != path.parent:
        made.append(path)
        path = path.parent
    return made


def local_workers(spec: sweepspec.SweepSpec, workers: int | None) -> int:
    """The local pool's size: ``workers``, else the spec's, else one per CPU; InputError beyond
    ``sweepspec.max_workers()`` naming where the number came from."""
    if workers is not None:
        return sweepspec.check_workers(workers, "--workers")
    if spec.workers is not None:
        return sweepspec.check_workers(spec.workers, f"the sweep file's workers ({spec.name})")
    return sweepspec.default_workers()


def run_sweep(spec: sweepspec.SweepSpec, out: Path, *, workers: int | None = None, scheduler: str | None = None,
              progress=None) -> dict:
    """Runs (or resumes) a sweep into ``out``; returns the summary (see ``cli_main``).

    Args:
      workers: local worker processes (default: the spec's, else ``os.cpu_count()``).
      scheduler: Dask scheduler address (default: the spec's; None: local pool).
      progress: called with (rows done, rows to do) after each task.

    Raises:
      InputError: a run that does not validate, an unusable ``out``, ``out`` holding a sweep
        table with other columns or damaged files, ``out`` in use by another sweep, a scheduler
        that cannot be reached (nothing in ``out`` is changed then, and an ``out`` this call
        created is removed again).
    """
    t0 = time.perf_counter()
    scheduler = scheduler or spec.scheduler
    if scheduler:
        check_scheduler(scheduler)
    n_local = None if scheduler else local_workers(spec, workers)
    runs = spec.runs()
    scenarios = sweepspec.validate(spec, runs)
    runs = spec.keyed(runs, scenarios)
    t_valid = time.perf_counter() - t0
    made = _new_folders(Path(out).absolute())
    # resolved: log paths in the table (and on Dask workers) do not depend on a cwd
    out = safeout.output_dir(out, "--out").resolve()
    lock = sweeptable.OutLock(out)
    opened = False
    try:
        lock.acquire()
        summary = _run_locked(spec, out, runs, scenarios, scheduler, n_local, progress, t0, t_valid)
        opened = True
        return summary
    finally:
        lock.release()
        if not opened:
            for folder in made:  # only what this call created, and only while empty
                with contextlib.suppress(OSError):
                    os.rmdir(folder)


def _run_locked(spec, out: Path, runs, scenarios, scheduler, n_local, progress, t0, t_valid) -> dict:
    sweeptable.check_identity(out, [p.key for p in spec.params], spec.collect)
    log_dir = out / "logs"
    jsonl = out / sweeptable.RESULTS_JSONL
    previous = sweeptable.read_rows(jsonl)
    res = match_previous(runs, previous, log_dir)
    todo = [(run, sc) for run, sc in zip(runs, scenarios) if run.key not in res.kept]
    stats = {"executed": 0}
    n_workers = None
    # The executor first: a scheduler that cannot be reached leaves OUT as it was.
    ex = (DaskPool(scheduler) if scheduler else LocalPool(n_local)) if todo else None
    try:
        moved = _open_out(spec, out, log_dir, res, bool(previous))
    except BaseException:
        if ex is not None:
            ex.close()
        raise
    t1 = time.perf_counter()
    with _Stop() as stop:
        if ex is not None:
            n_workers = ex.workers
            stop.abandonable = True
            try:
                if not stop.flag:
                    warm_up(spec, scenarios)
                tasks = plan(spec, todo, ex.workers, log_dir)
                with sweeptable.Appender(jsonl) as sink:
                    _drive(ex, tasks, sink, stop, len(todo), progress, stats)
                ex.close()  # waits for the runs in flight: a second signal here abandons them too
            except KeyboardInterrupt:  # the second stop signal
                ex.abandon()
            except BaseException:
                ex.abandon()
                raise
            finally:
                stop.abandonable = False
        t_run = time.perf_counter() - t1
        rows = sweeptable.read_rows(jsonl)
        index = {run.key: run.index for run in runs}
        table = [{**r, "index": index[k]} for k, r in rows.items() if k in index]
        late = [r for k, r in rows.items() if k not in index]  # not this sweep's (OUT shared meanwhile): kept too
        if late:
            moved = sweeptable.supersede(out, late)
        csv_path, jsonl_path = sweeptable.write_tables(out, table, [p.key for p in spec.params])
        figures = []
        if spec.plots and table:
            from el_harness.sweep import plots as sweepplots

            figures = [str(p) for p in sweepplots.figures(spec, table, out / "plots")]
        signalled = stop.flag
    counts = collections.Counter(r["status"] for r in table)
    unfinished = len(runs) - sum(1 for r in table if r.get("final", True))
    # Interrupted only when a run is left to do: a signal after every run has its row changes nothing.
    interrupted = bool(unfinished) and (signalled or counts.get(Status.INTERRUPTED, 0) > 0)
    return {"spec": spec.name, "out": str(out), "runs": len(runs), "skipped": len(runs) - len(todo),
            "executed": stats["executed"], "missing": len(runs) - len(table), "interrupted": interrupted,
            "superseded": len(res.superseded) + len(late), "superseded_jsonl": str(moved) if moved else None,
            "log_missing": res.log_missing,
            "status": {s: counts.get(s, 0) for s in Status},
            "scheduler": scheduler, "workers": n_workers, "validate_time": t_valid, "run_time": t_run,
            "wall_time": time.perf_counter() - t0, "results_csv": str(csv_path), "results_jsonl": str(jsonl_path),
            "figures": figures}


def _drive(ex, tasks: list[Task], sink, stop: _Stop, n_todo: int, progress, stats: dict) -> None:
    """Submits the tasks, writes rows as tasks return; counts the runs executed in ``stats``
    (kept there, not returned, so that a second signal, which abandons this, loses no count)."""
    if stop.flag:
        return  # stopped before the first task (during the warm-up)
    futures = {ex.submit(t): t for t in tasks}
    pending = set(futures)
    cancelled = False
    while pending:
        if stop.flag and not cancelled:
            for f in pending:
                f.cancel()
            ex.interrupt(signals.last())
            cancelled = True
        done, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
        retry = []
        for f in done:
            task = futures.pop(f)
            if f.cancelled():
                continue
            try:
                rows = f.result()
            except cf.process.BrokenProcessPool as exc:
                rows = _lost(task, exc, retry, cancelled)
            except cf.CancelledError:
                continue
            except Exception as exc:  # noqa: BLE001 - a scheduler's own failure (e.g. KilledWorker)
                rows = [error_row(item, exc) for item in task.runs]
            for row in rows:
                sink.write(row)
            stats["executed"] += sum(1 for r in rows if r["status"] != Status.INTERRUPTED)
            if progress:
                progress(stats["executed"], n_todo)
        if retry:
            ex.restart()
            # every future of a broken pool fails; resubmit what has not come back yet
            for f in list(pending):
                retry.append(futures.pop(f))
            pending = set()
            for t in retry:
                nf = ex.submit(t)
                futures[nf] = t
                pending.add(nf)


def _lost(task: Task, exc: BaseException, retry: list, cancelled: bool) -> list[dict]:
    """A task whose worker process died: retried one run per task, or error rows after MAX_ATTEMPTS."""
    if task.attempt >= MAX_ATTEMPTS or cancelled:
        why = f"the worker process died running this run ({task.attempt} tries): {one_line(exc, typed=True)}"
        return [_row(item, Status.ERROR, why, final=not cancelled) for item in task.runs]
    for item in task.runs:
        retry.append(dataclasses.replace(task, runs=(item,), batched=False, cost=task.cost / len(task.runs),
                                         attempt=task.attempt + 1))
    return []


def default_out(spec: sweepspec.SweepSpec) -> Path:
    """``<log dir>/sweeps/<spec name>`` (``$HARNESS_LOG_DIR`` or ``logs/``)."""
    return runlog.default_dir() / "sweeps" / spec.name


def cli_main(args) -> int:
    """``harness sweep``: prints a summary (or ``--json``).

    Exit 0 when every run has its row, whatever the rows' statuses (diverged and boundary runs are
    results); 1 when a run has none or an ``error`` row (it failed to produce a result); 130
    (SIGINT) or 143 (SIGTERM) when a stop signal left runs to do; 2 (``InputError``) for bad input,
    an unusable ``--out`` or one holding another table, damaged files or a running sweep, or an
    unreachable scheduler.
    """
    import json

    if args.workers is not None:
        sweepspec.check_workers(args.workers, "--workers")  # before reading anything: a typo is a typo
    spec = sweepspec.load(args.spec)
    out = Path(args.out) if args.out else default_out(spec)
    with Progress(f"sweep {Path(args.spec).name}") as bar:
        summary = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                            progress=lambda done, total: bar(done / max(total, 1), f"{done} of {total} runs"))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        st = ", ".join(f"{k} {v}" for k, v in summary["status"].items() if v)
        where = f"Dask at {summary['scheduler']}" if summary["scheduler"] else f"{summary['workers'] or 0} local workers"
        print(f"sweep {summary['spec']}: {summary['runs']} runs ({summary['skipped']} already done, "
              f"{summary['executed']} run now on {where}) in {num(summary['wall_time'], 's')}: {st}")
        print(f"  results {summary['results_csv']}, {summary['results_jsonl']}")
        if summary["figures"]:
            print(f"  figures {Path(summary['figures'][0]).parent}/ ({len(summary['figures'])})")
        if summary["log_missing"]:
            print(f"  run again: {summary['log_missing']} finished runs whose log was missing")
        if summary["superseded"]:
            print(f"  {summary['superseded']} rows of an earlier configuration (scenario, [set], values or "
                  f"harness sources changed) moved to {summary['superseded_jsonl']}")
        if summary["interrupted"]:
            print("  interrupted: rerun the same command to finish the remaining runs")
    if summary["interrupted"]:
        return signals.exit_code()
    return 1 if summary["status"][Status.ERROR] or summary["missing"] else 0
