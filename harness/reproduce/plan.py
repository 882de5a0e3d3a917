"""``harness reproduce``: the paper's Parts 1–3 re-run on MuJoCo and the continuous-time reference.

One command runs every part on the ``analytic`` and ``engine-ode`` backends and on the
``engine`` backend at the control period each registered scenario holds, logs every run to
MCAP, measures the largest stable control period per controller and scenario, runs the
engine-accuracy study, redraws the paper's figures from the logged rows (each run passes its
figure channels back, the values its log holds) and writes ``report.md``
and ``report.html`` with the claims table (``harness/reproduce/claims.py``): each claim's
verdict, the quantity that decides it and, for a claim that did not hold everywhere, its
condition maps (``harness/reproduce/maps.py``).

Two phases in one process pool: first the runs above, the period bisections and the accuracy
study; then, from the verdicts, the map runs of every claim that did not hold or held only
under a condition (engine: every cell; ``analytic``: the corners and the paper's point),
together with the paper figures, which need only the first phase's runs, and each map's
figure once its last run is in. A map run whose resolved scenario equals a first-phase run's is
not run again.

Runs (nominal and disturbed case each; the scenario files state every choice):

- Part 1 (figures 2–6): ``arm-nfctsm`` for T_f ∈ {0.5, 1, 2, 3} s;
- Part 2 (figures 7–11): ``arm-nfctsm`` (T_f = 1 s) against ``arm-funnel-blr2018`` (playing
  Berger's "(5)") and ``arm-funnel-bir2021`` (playing "(20)"), an assumed mapping;
- Part 3 (figures 13–15): ``car-nfctsm`` against ``car-funnel-blr2018`` ("(5)");
- deviations: ``arm-nfctsm`` with ``variant = "as_printed"`` against the corrected law.

``--quick``: 2 s horizons, T_f ∈ {0.5, 1}, solver rtol 1e-5 / atol 1e-7, control-period
bisection on a 0.5 s horizon, 3 × 3 maps (stated in the report).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import hashlib
import json
import math
import os
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, as_completed, wait
from pathlib import Path

import numpy as np

from el_harness.reproduce import claims, maps
from el_harness import pools, signals
from el_harness.status import Status

BACKENDS = ("analytic", "engine-ode", "engine")
CASES = ("nominal", "disturbed")
FULL = {"duration": 10.0, "tf": (0.5, 1, 2, 3), "rtol": None, "atol": None, "period_horizon": 10.0}
QUICK = {"duration": 2.0, "tf": (0.5, 1), "rtol": 1e-5, "atol": 1e-7, "period_horizon": 0.5}
PRELOAD = ("el_harness.reproduce.plan", "el_harness.reproduce.report", "el_harness.sim.runner",
           "matplotlib.pyplot")
"""What the reproduction's workers run, imported once by the forkserver (``pools.process_pool``);
pyplot for their figures (``report._pyplot`` picks its backend before the first)."""
PERIOD_SCENARIOS = ("arm-nfctsm", "arm-funnel-blr2018", "arm-funnel-bir2021", "car-nfctsm", "car-funnel-blr2018")
PERIOD_HIGH = 1e-2
MAP_BACKENDS = ("engine", "analytic")
"""Every map cell runs on the engine; the continuous-time reference runs the corners and the paper's point."""
BATCH_MAP_RUNS = False
"""Engine map runs stepped together (``batch_backend.run_batch``) or one by one (``runner.run``).
Same results bit for bit; one by one is the faster for a map's few long NFCTSM runs: each
``Batch.step`` call has a fixed cost before any simulation, which the 4-5 runs of a map's batch
do not amortize (it fades only at a sweep's hundreds of simulations). Figures and their bench
(``bench/map_engine_bench.py``): docs/performance.md."""
PHASE1_SHARE = 0.7
"""Part of the progress bar the first phase fills (the second's size is known only after the verdicts)."""


@dataclasses.dataclass(frozen=True)
class RunSpec:
    key: str
    case: str
    backend: str
    scenario: str
    overrides: tuple
    label: str
    part: str


def plan(quick: bool) -> list[RunSpec]:
    cfg = QUICK if quick else FULL
    specs = []
    for case in CASES:
        sfx = "-disturbed" if case == "disturbed" else ""
        items = [(f"p1-tf{tf:g}", "Part 1", f"arm-nfctsm{sfx}", (f"controller.Tf={tf}",), f"NFCTSM, T_f = {tf:g} s")
                 for tf in cfg["tf"]]
        items += [("p2-blr2018", "Part 2", f"arm-funnel-blr2018{sfx}", (), "Berger (5): BLR 2018 funnel"),
                  ("p2-bir2021", "Part 2", f"arm-funnel-bir2021{sfx}", (), "Berger (20): BIR 2021 funnel"),
                  ("p3-nfctsm", "Part 3", f"car-nfctsm{sfx}", (), "NFCTSM"),
                  ("p3-blr2018", "Part 3", f"car-funnel-blr2018{sfx}", (), "Berger (5): BLR 2018 funnel"),
                  ("dev-as_printed", "Deviations", f"arm-nfctsm{sfx}", ('controller.variant="as_printed"',),
                   "NFCTSM as printed")]
        for key, part, name, over, label in items:
            extra = []
            if cfg["rtol"] is not None:
                extra = [f"simulation.rtol={cfg['rtol']}", f"simulation.atol={cfg['atol']}"]
            for backend in BACKENDS:
                specs.append(RunSpec(key, case, backend, name, tuple(over) + tuple(extra), label, part))
    return specs


# Part 2's NFCTSM run is Part 1's T_f = 1 s run (same scenario): measured once.
ALIASES = {"p2-nfctsm": "p1-tf1", "dev-corrected": "p1-tf1"}


def derived_metrics(result, sc) -> dict:
    """Metrics the claims and their deciding quantities need beyond the runner's, from the rows
    the run logs (``result.records``, the 1 kHz log): the law's margin, energies from
    ``claims.TRANSIENT`` on (and of that, before T_f), the largest |u| from then on, the band
    usage max |e_i|/ρ, ξ1 monotone and its smallest step; and the status, ρ_T, T_f."""
    cols = result.layout.columns()
    rec = result.records
    tf = float(getattr(sc.law_params, "Tf", math.nan))
    out = {"status": result.status, "rho_T": float(sc.law_params.rho_T), "Tf": tf}
    lm = rec[:, cols["law_margin"]]
    out["law_min_margin"] = float(np.nanmin(lm)) if lm.size else float("nan")
    t = rec[:, 0]
    u = rec[:, cols["u"]]
    late = t >= claims.TRANSIENT
    dt = np.diff(t, append=t[-1] if t.size else 0.0)
    power = (u ** 2).sum(axis=1) * dt
    out["control_energy_late"] = float(np.sum(power[late])) if t.size else float("nan")
    out["energy_late_before_tf"] = float(np.sum(power[late & (t < tf)])) if t.size else float("nan")
    out["u_max_late"] = float(np.abs(u[late]).max()) if late.any() else float("nan")
    e = np.abs(rec[:, cols["e"]]).max(axis=1) if t.size else np.zeros(0)
    rho = rec[:, cols["rho"]][:, 0] if t.size else np.zeros(0)
    usage = e / rho
    out["band_usage"] = float(np.nanmax(usage)) if np.isfinite(usage).any() else float("nan")
    names = sc.law.state_names(sc.ny)
    if "xi" in names and len(rec):
        xi1 = rec[:, cols["z"]][:, 0]
        out["xi_monotone"] = bool(np.all(np.diff(xi1) >= 0))
        out["xi_min_after_start"] = float(xi1[1:].min()) if xi1.size > 1 else float("nan")
        out["xi_min_step"] = float(np.diff(xi1).min()) if xi1.size > 1 else float("nan")
    return out


def run_job(spec: RunSpec, duration: float, out_dir: str) -> dict:
    """One of the reproduction's runs, as a pool job: its result as a picklable dict (status,
    metrics with ``derived_metrics``, log path, final state), or status ``error`` and the
    exception's message if it raised."""
    from el_harness.log import runlog
    from el_harness.reproduce import report
    from el_harness.sim import runner, scenario

    t0 = time.perf_counter()
    try:
        sc = scenario.load(spec.scenario, list(spec.overrides), duration)
        r = runner.run(sc, spec.backend, out_dir=out_dir)
        metrics = {**r.metrics, **derived_metrics(r, sc)}
        out = {"spec": dataclasses.asdict(spec), "status": r.status, "message": r.message, "t_end": r.t_end,
               "metrics": metrics, "log": r.log, "final_state": r.final_state, "error": None,
               "tracking": _tracking(r), "wall": time.perf_counter() - t0}
        if r.log and spec.backend in report.FIGURE_BACKENDS:
            out["channels"] = report.figure_channels(runlog.channel_arrays(r.layout, r.records, spec.backend))
        return out
    except Exception as exc:  # noqa: BLE001 - a run that could not be made is reported, not fatal here
        return {"spec": dataclasses.asdict(spec), "status": Status.ERROR, "message": f"{type(exc).__name__}: {exc}",
                "metrics": None, "log": None, "error": str(exc), "wall": time.perf_counter() - t0}


def _tracking(result) -> dict | None:
    """t and e of the rows the run logged (``result.records`` are the log's rows, the log's
    /tracking t and e bit for bit): what ``agreement`` compares, without reading the log back."""
    if not result.log:
        return None
    cols = result.layout.columns()
    return {"t": result.records[:, 0].copy(), "e": result.records[:, cols["e"]].copy()}


@dataclasses.dataclass(frozen=True)
class MapItem:
    """A map run to make (plain data: it crosses process boundaries)."""

    key: str
    """Log file stem and result key: scenario, backend and a hash of the resolved scenario."""
    backend: str
    scenario: str
    overrides: tuple
    horizon: float


def _map_row(item: MapItem, r, sc, t0: float) -> dict:
    return {"key": item.key, "status": r.status, "message": r.message, "metrics": {**r.metrics, **derived_metrics(r, sc)},
            "log": r.log, "error": None, "wall": time.perf_counter() - t0}


def _map_error(item: MapItem, exc: Exception, t0: float) -> dict:
    return {"key": item.key, "status": Status.ERROR, "message": f"{type(exc).__name__}: {exc}", "metrics": None,
            "log": None, "error": str(exc), "wall": time.perf_counter() - t0}


def _map_engine_job(items: list[MapItem], log_dir: str, batched: bool = BATCH_MAP_RUNS) -> list[dict]:
    """Engine map runs of one compiled model: stepped together (``batch_backend.run_batch``) when
    ``batched``, else, and when the batch cannot be made, one by one, each run reporting its
    own error."""
    from el_harness.sim import batch_backend, runner, scenario

    t0 = time.perf_counter()
    rows, ready = [], []
    for item in items:
        try:
            ready.append((item, scenario.load(item.scenario, list(item.overrides), item.horizon)))
        except Exception as exc:  # noqa: BLE001 - becomes the run's error row
            rows.append(_map_error(item, exc, t0))
    logs = [Path(log_dir) / f"{item.key}.mcap" for item, _ in ready]
    results = None
    if batched and len(ready) > 1:
        try:
            results = batch_backend.run_batch([sc for _, sc in ready], log_files=logs, keep_records=True)
        except Exception:  # noqa: BLE001
            pass
    if results is not None:
        # the batch's wall time, shared: each row carries its share
        share = (time.perf_counter() - t0) / max(1, len(ready))
        return rows + [{**_map_row(item, r, sc, t0), "wall": share} for (item, sc), r in zip(ready, results)]
    for (item, sc), log in zip(ready, logs):
        t1 = time.perf_counter()
        try:
            rows.append(_map_row(item, runner.run(sc, "engine", log_file=log), sc, t1))
        except Exception as exc:  # noqa: BLE001
            rows.append(_map_error(item, exc, t1))
    return rows


def _map_analytic_job(item: MapItem, log_dir: str) -> list[dict]:
    from el_harness.sim import runner, scenario

    t0 = time.perf_counter()
    try:
        sc = scenario.load(item.scenario, list(item.overrides), item.horizon)
        return [_map_row(item, runner.run(sc, item.backend, log_file=Path(log_dir) / f"{item.key}.mcap"), sc, t0)]
    except Exception as exc:  # noqa: BLE001
        return [_map_error(item, exc, t0)]


def _figure_job(data: dict, out_dir: str, indices: list[int]) -> list[dict]:
    from el_harness.reproduce import report

    return [report.draw_figure(data, Path(out_dir), k) for k in indices]


def _map_figure_job(maps_out: list[dict], out_dir: str) -> list[dict]:
    from el_harness.reproduce import report

    return report.map_figures({"maps": maps_out}, Path(out_dir))


def _config_key(backend: str, name: str, overrides, duration: float, memo: dict | None = None) -> str:
    """A run's identity: its backend and its resolved scenario (every default filled in).
    ``memo``: resolved scenarios by (name, overrides, duration), for a caller that asks for the
    same run on several backends or maps (one scenario load each)."""
    from el_harness.sim import scenario

    key = (name, tuple(overrides), duration)
    text = memo.get(key) if memo is not None else None
    if text is None:
        sc = scenario.load(name, list(overrides), duration)
        text = json.dumps(_numbers_as_floats(sc.config), sort_keys=True, default=repr)
        if memo is not None:
            memo[key] = text
    return backend + ":" + text


def _numbers_as_floats(v):
    """``--set controller.Tf=1`` keeps an int where a map writes 1.0: the same run."""
    if isinstance(v, dict):
        return {k: _numbers_as_floats(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_numbers_as_floats(x) for x in v]
    if isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    return v


def tolerance_overrides(cfg: dict) -> tuple:
    if cfg["rtol"] is None:
        return ()
    return (f"simulation.rtol={cfg['rtol']}", f"simulation.atol={cfg['atol']}")


class MapPlan:
    """The map runs of the claims in ``todo``: which to make, and where each cell finds its run.

    Cells on the engine read every cell, on the reference the corners and the paper's point
    (``maps.ConditionMap.reference_cells``). Runs are identified by backend and resolved scenario,
    so runs shared by cells or maps are made once and a first-phase run with the same identity
    (``--quick``: the nominal runs at the paper's point) is used as it is.
    """

    def __init__(self, todo: list, quick: bool, cfg: dict, first_phase: list[dict], memo: dict | None = None):
        """``memo``: resolved scenarios already made (``_config_key``'s), added to."""
        extra = tolerance_overrides(cfg)
        self.quick = quick
        self.first = {}
        memo = {} if memo is None else memo
        for r in first_phase:
            s = r["spec"]
            if r["metrics"] is not None and s["backend"] in MAP_BACKENDS and s["case"] == "nominal":
                self.first[_config_key(s["backend"], s["scenario"], s["overrides"], cfg["duration"], memo)] = r
        self.where: dict = {}   # (backend, MapRun, horizon) -> identity
        self.needs: dict = {}   # claim id -> the identities of its map's runs
        items: dict = {}
        for claim in todo:
            cmap = claim.condition_map
            h = cmap.horizon_of(quick)
            needs = self.needs.setdefault(claim.id, set())
            for backend in MAP_BACKENDS:
                cells = cmap.cells(quick) if backend == "engine" else cmap.reference_cells(quick)
                for run in (run for c in cells for run in c.runs.values()):
                    if (backend, run, h) in self.where:
                        needs.add(self.where[(backend, run, h)])
                        continue
                    over = tuple(run.overrides) + extra
                    ident = _config_key(backend, run.scenario, over, h, memo)
                    self.where[(backend, run, h)] = ident
                    needs.add(ident)
                    if ident not in self.first and ident not in items:
                        digest = hashlib.sha256(ident.encode()).hexdigest()[:10]
                        items[ident] = MapItem(f"{run.scenario}-{backend}-{digest}", backend, run.scenario, over, h)
        self.items = items
        self.results: dict = {}

    def jobs(self, workers: int, batched: bool = BATCH_MAP_RUNS) -> list[tuple]:
        """(function, args, cost) per job, largest first: batched, the engine runs of one model
        and horizon in up to ``workers`` batches; else, like the reference runs, one per job."""
        groups: dict = {}
        for item in self.items.values():
            if item.backend == "engine":
                groups.setdefault((item.scenario, item.horizon) if batched else item.key, []).append(item)
        jobs = []
        for members in groups.values():
            n = max(1, min(workers, len(members) // 4))
            for k in range(n):
                part = members[k * len(members) // n:(k + 1) * len(members) // n]
                jobs.append((functools.partial(_map_engine_job, batched=batched), part,
                             len(part) * part[0].horizon))
        # a stiff reference run costs about what a few engine runs of its horizon do
        jobs += [(_map_analytic_job, item, 3 * item.horizon) for item in self.items.values() if item.backend != "engine"]
        return sorted(jobs, key=lambda j: -j[2])

    def add(self, rows: list[dict]) -> None:
        by_key = {item.key: ident for ident, item in self.items.items()}
        for r in rows:
            self.results[by_key[r["key"]]] = r

    def complete(self, claim_id: str) -> bool:
        """Whether every run of the claim's map is in (made, reused, or failed with its error row)."""
        return all(i in self.first or i in self.results for i in self.needs[claim_id])

    def lookup(self, backend: str, horizon: float):
        def find(run):
            ident = self.where.get((backend, run, horizon))
            if ident is None:
                return None
            return self.first.get(ident) or self.results.get(ident)

        return find

    @property
    def reused(self) -> int:
        return len(set(self.where.values()) & set(self.first))


def prepare_parent(specs: list[RunSpec], cfg: dict) -> dict:
    """What this process needs once the first phase is done, made while the pool starts (the
    forkserver importing the workers' modules leaves this process idle): the report's module
    (without matplotlib: the workers draw) and the scenario machinery imported, and the resolved
    scenario of every first-phase run a map may reuse (``MapPlan``'s memo). Done then, the second
    phase's figures are submitted as soon as the first phase ends, instead of the workers waiting
    on imports."""
    from el_harness.reproduce import report  # noqa: F401 - the import is the point

    memo: dict = {}
    for s in specs:
        if s.backend in MAP_BACKENDS and s.case == "nominal":
            try:
                _config_key(s.backend, s.scenario, s.overrides, cfg["duration"], memo)
            except Exception:  # noqa: BLE001 - the run's own job reports it, and a map never reuses it
                pass
    return memo


def _period_job(name: str, horizon: float) -> dict:
    from el_harness.sim import periods, scenario

    sc = scenario.load(name, [], horizon)
    try:
        res = periods.find_max_period(sc, sc.timestep, PERIOD_HIGH)
        res["error"] = None
    except Exception as exc:  # noqa: BLE001
        res = {"scenario": name, "error": f"{type(exc).__name__}: {exc}"}
    res["base_timestep"] = sc.timestep
    return res


def _accuracy_job() -> dict:
    from el_harness.validate import accuracy
    from el_harness.sim.plant import load_plant

    return {name: accuracy.study(load_plant(name)).to_json() for name in ("two_link_arm", "mass_on_car")}


@contextlib.contextmanager
def _stopping_on_interrupt(pool):
    """On an interrupt (SIGINT or SIGTERM, a KeyboardInterrupt here): cancel the runs not
    started, pass the signal to the workers (runs in flight stop at their next block with
    finished logs; later ones start stopped) and wait for them; a second interrupt ends them."""
    try:
        yield
    except KeyboardInterrupt:
        workers = pools.processes(pool)
        signals.forward([p.pid for p in workers], signals.last())
        try:
            pool.shutdown(wait=True, cancel_futures=True)
        except KeyboardInterrupt:
            for p in workers:
                p.terminate()
        raise


def reproduce(out_dir: Path, quick: bool = False, workers: int | None = None, progress=None) -> dict:
    """Runs everything; returns the report data (also written as report.json)."""
    out_dir = Path(out_dir)
    logs = out_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    map_logs = logs / "maps"
    cfg = QUICK if quick else FULL
    specs = plan(quick)
    workers = workers or min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    results, periods_out, acc, tracks = [], [], None, {}
    figure_rows, map_figure_rows, map_plan, map_wall = [], [], None, 0.0
    with pools.process_pool(workers, preload=PRELOAD) as pool, \
            _stopping_on_interrupt(pool):
        # While the forkserver imports the workers' modules (the first submit waits for them).
        prep_thread = ThreadPoolExecutor(1, thread_name_prefix="reproduce-prepare")
        prepared = prep_thread.submit(prepare_parent, specs, cfg)
        prep_thread.shutdown(wait=False)
        futs = {}
        # Longest jobs first (the bisections, the accuracy study, then the NFCTSM and engine
        # runs) so that the workers finish together: the maps wait for the last run.
        order = sorted(specs, key=lambda s: (s.backend != "engine", "nfctsm" not in s.scenario))
        for name in PERIOD_SCENARIOS:
            futs[pool.submit(_period_job, name, cfg["period_horizon"])] = ("period", name)
        futs[pool.submit(_accuracy_job)] = ("accuracy", None)
        for s in order:
            futs[pool.submit(run_job, s, cfg["duration"], str(logs))] = ("run", s)
        for done, fut in enumerate(as_completed(futs), 1):
            kind, what = futs[fut]
            res = fut.result()
            if kind == "run":
                tracks[_track_key(res["spec"])] = res.pop("tracking", None)
                results.append(res)
            elif kind == "period":
                periods_out.append(res)
            else:
                acc = res
            if progress:
                progress(PHASE1_SHARE * done / len(futs))

        # Phase 2: the paper figures (they need only the logs of phase 1), submitted first so the
        # workers draw while this process makes the agreement table (from the runs' logged e,
        # returned with them) and plans the maps of the claims that did not hold everywhere.
        t1 = time.perf_counter()
        memo = prepared.result()
        from el_harness.reproduce import report

        futs = {}
        for group in report.figure_groups(workers):
            futs[pool.submit(_figure_job, report.figure_data(results, cfg["tf"], group), str(out_dir), group)] = "figure"
        for r in results:
            r.pop("channels", None)  # drawn from; not part of report.json
        agreement_rows = agreement(results, tracks)
        verdicts = evaluate_claims(results, cfg["tf"])
        todo = [v.claim for v in verdicts if v.verdict in (claims.FAILED, claims.CONDITIONAL)
                and v.claim.condition_map is not None]
        map_plan = MapPlan(todo, quick, cfg, results, memo)
        map_logs.mkdir(exist_ok=True)
        # Each map's figure is drawn by a worker as soon as the map's last run is in, while the
        # other maps' runs go on (the figure of a map whose runs were all reused, at once). The
        # map runs are fed to the pool a few at a time: a job submitted waits behind every job
        # submitted before it, and a figure must not wait for the runs of every other map.
        backlog = collections.deque(map_plan.jobs(workers))
        maps_out, waiting = {}, {c.id: c for c in todo}
        total = len(futs) + len(backlog) + len(waiting)

        def submit(fn, *args, kind: str):
            fut = pool.submit(fn, *args)
            futs[fut] = kind
            return fut

        def feed(pending: set) -> None:
            while backlog and sum(futs[f] == "map" for f in pending) < workers + 1:
                fn, arg, _ = backlog.popleft()
                pending.add(submit(fn, arg, str(map_logs), kind="map"))
            for cid in [cid for cid in waiting if map_plan.complete(cid)]:
                maps_out[cid] = map_json(waiting.pop(cid), quick, map_plan)
                pending.add(submit(_map_figure_job, [maps_out[cid]], str(out_dir), kind="map figure"))

        pending, done = set(futs), 0
        feed(pending)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                kind = futs[fut]
                res = fut.result()
                if kind == "map":
                    map_plan.add(res)
                    map_wall += sum(r["wall"] for r in res)
                elif kind == "map figure":
                    map_figure_rows += res
                else:
                    figure_rows += res
                done += 1
                if progress:
                    progress(PHASE1_SHARE + (1 - PHASE1_SHARE) * done / total)
            feed(pending)
        maps_out = [maps_out[c.id] for c in todo]
    t2 = time.perf_counter()
    data = {"quick": quick, "config": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg.items()},
            "workers": workers, "runs": sorted(results, key=_run_sort),
            "periods": sorted(periods_out, key=lambda r: PERIOD_SCENARIOS.index(r["scenario"])),
            "accuracy": acc}
    data["verdicts"] = [_verdict_json(v) for v in verdicts]
    data["agreement"] = agreement_rows
    data["figures"] = sorted(figure_rows, key=lambda f: [x[0] for x in report.FIGURES].index(f["file"]))
    data["maps"] = maps_out
    data["map_runs"] = {"made": len(map_plan.items), "reused": map_plan.reused, "worker_seconds": map_wall,
                        "failed": sorted(r["key"] + ": " + r["message"] for r in map_plan.results.values()
                                         if r["status"] == Status.ERROR)}
    data["map_figures"] = sorted(map_figure_rows, key=lambda f: [m["claim"] for m in maps_out].index(f["claim"]))
    data["wall_time"] = time.perf_counter() - t0
    data["phase_walls"] = {"runs": t1 - t0, "maps_figures_agreement": t2 - t1, "report": data["wall_time"] - (t2 - t0)}
    (out_dir / "report.json").write_text(json.dumps(data, indent=2, default=_json_default))
    report.write(data, out_dir)
    return data


def map_json(claim, quick: bool, mp: MapPlan) -> dict:
    """A claim's condition map, evaluated: axes, grids per backend, the generated sentences."""
    cmap = claim.condition_map
    h = cmap.horizon_of(quick)
    grids = maps.evaluate(claim, cmap, quick, {b: mp.lookup(b, h) for b in MAP_BACKENDS})

    def axis(a):
        return {"key": a.key, "label": a.label, "values": list(a.values(quick)), "paper": list(a.paper),
                "unit": a.unit, "log": a.log, "note": a.note}

    return {"claim": claim.id, "x": axis(cmap.x), "y": axis(cmap.y), "why": cmap.why, "horizon": h,
            "grids": grids, "sentences": {b: maps.describe(cmap, g, quick) for b, g in grids.items()},
            "paper_cells": [[c.ix, c.iy] for c in cmap.cells(quick) if c.paper]}


def _run_sort(r):
    s = r["spec"]
    return (s["part"], s["key"], CASES.index(s["case"]), BACKENDS.index(s["backend"]))


def metrics_table(runs: list[dict]) -> dict:
    """(case, backend) -> run key -> metrics (aliases included)."""
    table: dict = {}
    for r in runs:
        if r["metrics"] is None:
            continue
        s = r["spec"]
        table.setdefault((s["case"], s["backend"]), {})[s["key"]] = r["metrics"]
    for t in table.values():
        for alias, src in ALIASES.items():
            if src in t:
                t[alias] = t[src]
    return table


def evaluate_claims(runs: list[dict], tf_values) -> list:
    table = metrics_table(runs)
    return [claims.evaluate(c, table, tf_values) for c in claims.CLAIMS]


def _verdict_json(v) -> dict:
    d = v.claim.deciding
    return {"id": v.claim.id, "part": v.claim.part, "text": v.claim.text, "metric": v.claim.metric,
            "rule": v.claim.rule, "verdict": v.verdict, "reason": v.reason,
            "outcomes": {f"{c}/{b}": {"holds": o[0], "values": o[1]} for (c, b), o in v.outcomes.items()},
            "deciding": {"name": d.name if d else None, "why": d.why if d else None,
                         "values": {f"{c}/{b}": {"value": q[0], "text": q[1]} for (c, b), q in v.deciding.items()}}}


def _track_key(spec: dict) -> tuple:
    return spec["key"], spec["case"], spec["backend"]


def agreement(runs: list[dict], tracks: dict | None = None) -> list[dict]:
    """Per (key, case): max |Δe| of engine-ode and engine against analytic, on the log grid.

    ``tracks``: (key, case, backend) -> the run's logged t and e (``_tracking``); a run not in
    it is read from its log."""
    from el_harness.log import read_log

    def tracking(r):
        got = (tracks or {}).get(_track_key(r["spec"]))
        return got if got is not None else read_log(r["log"], channels=["/tracking"]).channels["/tracking"]

    by = {}
    for r in runs:
        if r["log"]:
            s = r["spec"]
            by.setdefault((s["key"], s["case"]), {})[s["backend"]] = r
    out = []
    for (key, case), rs in sorted(by.items()):
        if "analytic" not in rs:
            continue
        ref = tracking(rs["analytic"])
        row = {"key": key, "case": case}
        for b in ("engine-ode", "engine"):
            if b not in rs:
                continue
            other = tracking(rs[b])
            n = min(len(ref["t"]), len(other["t"]))
            if n == 0:
                continue
            # Same log grid (1 kHz from t = 0) up to the shorter run's end.
            dt = float(np.abs(ref["t"][:n] - other["t"][:n]).max())
            de = float(np.abs(ref["e"][:n] - other["e"][:n]).max())
            row[b] = {"max_abs_e_diff": de, "samples": n, "max_time_mismatch": dt,
                      "status": rs[b]["status"]}
        out.append(row)
    return out


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, float) and math.isinf(obj):
        return str(obj)
    raise TypeError(type(obj).__name__)
