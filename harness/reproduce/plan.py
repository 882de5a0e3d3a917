"""``harness reproduce``: the paper's Parts 1–3 re-run on MuJoCo and the continuous-time reference.

One command runs every part on the ``analytic`` and ``engine-ode`` backends and on the
``engine`` backend at the control period each registered scenario holds, logs every run to
MCAP, measures the largest stable control period per controller and scenario, runs the
engine-accuracy study, redraws the paper's figures from the logs and writes ``report.md``
and a self-contained ``report.html`` with the claims table (``harness/reproduce/claims.py``).

Runs (nominal and disturbed case each; the scenario files state every choice):

- Part 1 (figures 2–6): ``arm-nfctsm`` for T_f ∈ {0.5, 1, 2, 3} s;
- Part 2 (figures 7–11): ``arm-nfctsm`` (T_f = 1 s) against ``arm-funnel-blr2018`` (playing
  Berger's "(5)") and ``arm-funnel-bir2021`` (playing "(20)"), an assumed mapping;
- Part 3 (figures 13–15): ``car-nfctsm`` against ``car-funnel-blr2018`` ("(5)");
- deviations: ``arm-nfctsm`` with ``variant = "as_printed"`` against the corrected law.

``--quick``: 2 s horizons, T_f ∈ {0.5, 1}, solver rtol 1e-5 / atol 1e-7, control-period
bisection on a 0.5 s horizon (stated in the report).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from el_harness.reproduce import claims
from el_harness import signals

BACKENDS = ("analytic", "engine-ode", "engine")
CASES = ("nominal", "disturbed")
FULL = {"duration": 10.0, "tf": (0.5, 1, 2, 3), "rtol": None, "atol": None, "period_horizon": 10.0}
QUICK = {"duration": 2.0, "tf": (0.5, 1), "rtol": 1e-5, "atol": 1e-7, "period_horizon": 0.5}
PERIOD_SCENARIOS = ("arm-nfctsm", "arm-funnel-blr2018", "arm-funnel-bir2021", "car-nfctsm", "car-funnel-blr2018")
PERIOD_HIGH = 1e-2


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


def _derived(result, sc) -> dict:
    """Metrics the claims need beyond the runner's: ξ1 monotone, min law margin, ρ_T, status."""
    cols = result.layout.columns()
    out = {"status": result.status, "rho_T": float(sc.law_params.rho_T)}
    lm = result.records[:, cols["law_margin"]]
    out["law_min_margin"] = float(np.nanmin(lm)) if lm.size else float("nan")
    t = result.records[:, 0]
    u = result.records[:, cols["u"]]
    late = t >= claims.TRANSIENT
    dt = np.diff(t, append=t[-1] if t.size else 0.0)
    out["control_energy_late"] = float(np.sum((u[late] ** 2).sum(axis=1) * dt[late])) if t.size else float("nan")
    names = sc.law.state_names(sc.ny)
    if "xi" in names and len(result.records):
        xi1 = result.records[:, cols["z"]][:, 0]
        out["xi_monotone"] = bool(np.all(np.diff(xi1) >= 0))
        out["xi_min_after_start"] = float(xi1[1:].min()) if xi1.size > 1 else float("nan")
    return out


def _run_job(spec: RunSpec, duration: float, out_dir: str) -> dict:
    from el_harness.sim import runner, scenario

    t0 = time.perf_counter()
    try:
        sc = scenario.load(spec.scenario, list(spec.overrides), duration)
        r = runner.run(sc, spec.backend, out_dir=out_dir)
        metrics = {**r.metrics, **_derived(r, sc)}
        return {"spec": dataclasses.asdict(spec), "status": r.status, "message": r.message, "t_end": r.t_end,
                "metrics": metrics, "log": r.log, "final_state": r.final_state, "error": None,
                "wall": time.perf_counter() - t0}
    except Exception as exc:  # noqa: BLE001 - a run that could not be made is reported, not fatal here
        return {"spec": dataclasses.asdict(spec), "status": "error", "message": f"{type(exc).__name__}: {exc}",
                "metrics": None, "log": None, "error": str(exc), "wall": time.perf_counter() - t0}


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
        workers = list((getattr(pool, "_processes", None) or {}).values())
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
    cfg = QUICK if quick else FULL
    specs = plan(quick)
    workers = workers or min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    results, periods_out, acc = [], [], None
    with ProcessPoolExecutor(max_workers=workers, initializer=signals.stop_workers_on_signal) as pool, \
            _stopping_on_interrupt(pool):
        futs = {}
        # Longest jobs first so the two workers finish together.
        order = sorted(specs, key=lambda s: (s.backend != "engine", "nfctsm" not in s.scenario))
        for name in PERIOD_SCENARIOS:
            futs[pool.submit(_period_job, name, cfg["period_horizon"])] = ("period", name)
        for s in order:
            futs[pool.submit(_run_job, s, cfg["duration"], str(logs))] = ("run", s)
        futs[pool.submit(_accuracy_job)] = ("accuracy", None)
        done = 0
        for fut in as_completed(futs):
            kind, what = futs[fut]
            res = fut.result()
            if kind == "run":
                results.append(res)
            elif kind == "period":
                periods_out.append(res)
            else:
                acc = res
            done += 1
            if progress:
                progress(done / len(futs))
    wall = time.perf_counter() - t0
    data = {"quick": quick, "config": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg.items()},
            "wall_time": wall, "workers": workers, "runs": sorted(results, key=_run_sort),
            "periods": sorted(periods_out, key=lambda r: PERIOD_SCENARIOS.index(r["scenario"])),
            "accuracy": acc}
    data["verdicts"] = [_verdict_json(v) for v in evaluate_claims(data["runs"], cfg["tf"])]
    data["agreement"] = agreement(data["runs"])
    from el_harness.reproduce import report

    data["figures"] = report.figures(data, out_dir)
    (out_dir / "report.json").write_text(json.dumps(data, indent=2, default=_json_default))
    report.write(data, out_dir)
    return data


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
    return {"id": v.claim.id, "part": v.claim.part, "text": v.claim.text, "metric": v.claim.metric,
            "rule": v.claim.rule, "verdict": v.verdict, "reason": v.reason,
            "outcomes": {f"{c}/{b}": {"holds": o[0], "values": o[1]} for (c, b), o in v.outcomes.items()}}


def agreement(runs: list[dict]) -> list[dict]:
    """Per (key, case): max |Δe| of engine-ode and engine against analytic, on the log grid."""
    from el_harness.log import read_log

    by = {}
    for r in runs:
        if r["log"]:
            s = r["spec"]
            by.setdefault((s["key"], s["case"]), {})[s["backend"]] = r
    out = []
    for (key, case), rs in sorted(by.items()):
        if "analytic" not in rs:
            continue
        ref = read_log(rs["analytic"]["log"], channels=["/tracking"]).channels["/tracking"]
        row = {"key": key, "case": case}
        for b in ("engine-ode", "engine"):
            if b not in rs:
                continue
            other = read_log(rs[b]["log"], channels=["/tracking"]).channels["/tracking"]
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
