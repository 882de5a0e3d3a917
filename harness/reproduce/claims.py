"""The claims registry: what the paper says about Parts 1–3, and the rule that tests each.

Every claim the paper's text makes about its simulations is registered here *before* any run,
with the metric that tests it, the rule (comparison and threshold), the runs it reads, the
quantity that decides it (``Deciding``: what makes it hold or fail, shown beside its verdict)
and its condition map (``maps.ConditionMap``: two choices the paper leaves open, gridded, run
when the claim does not hold everywhere). A verdict is computed from measured metrics only:
``evaluate(claim, metrics)``. The condition grid is fixed too: each claim is tested on the
nominal and the disturbed case and on the continuous-time reference (``analytic``) and the
engine; the verdict is

- ``held``: the rule holds in every condition;
- ``did not hold``: it holds in none;
- ``held only under …``: it holds in some; the report names which.

A claim that does not hold is a finding, not an error.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable

from el_harness.reproduce.maps import Axis, ConditionMap, MapRun
from el_harness.status import Status

CASES = ("nominal", "disturbed")
BACKENDS = ("analytic", "engine")


@dataclasses.dataclass(frozen=True)
class Deciding:
    """The quantity that decides a claim: what makes it hold or fail, from the runs' metrics.

    Log-derived metrics (``band_usage``, ``control_energy_late``, ``energy_late_before_tf``,
    ``u_max_late``, ``xi_min_step``) are computed from the rows each run logs
    (``plan.derived_metrics``); peaks come from the metrics, which see every step (the 1 kHz
    log does not).
    """

    name: str
    why: str
    """Why this quantity decides the claim."""
    compute: Callable[[Callable[[str], dict], tuple], tuple[float, str]]
    """Like ``Claim.test``: ``(get, tf_values) -> (value, text shown)``."""


@dataclasses.dataclass(frozen=True)
class Claim:
    id: str
    part: str
    text: str
    """The paper's statement (paraphrased closely; section 4 of the paper)."""
    metric: str
    rule: str
    test: Callable[[Callable[[str], dict], tuple], tuple[bool, str]]
    """Given ``get(run_name) -> metrics`` for one (case, backend) and the T_f values run,
    returns (holds, values shown)."""
    deciding: Deciding | None = None
    condition_map: ConditionMap | None = None
    fails_on: tuple[Status, ...] = ()
    """Run statuses that fail the claim outright in a map cell (a constraint claim: ``boundary``,
    the law stopped where the error reached the band); any other stop leaves the cell unjudged."""


def _fmt(x) -> str:
    if x is None:
        return "never"
    if isinstance(x, float):
        return f"{x:.3g}"
    return str(x)


def _max(v) -> float:
    return max(v) if isinstance(v, list) else v


def _settle(m) -> float:
    """Settling time into the ρ_T band, worst output; inf when it never settles."""
    s = m["settling_time"]
    return math.inf if any(x is None for x in s) else max(s)


def _constraint_all_tf(get, tfs):
    vals = {tf: sum(get(f"p1-tf{tf:g}")["constraint"]["violations"]) for tf in tfs}
    return all(v == 0 for v in vals.values()), ", ".join(f"T_f={tf}: {v} violations" for tf, v in vals.items())


# A smaller T_f must cost measurably more: more than 1 % from each T_f to the next larger
# one. Differences below that are of the order of what the solver tolerance and the sampled
# controller change between backends (see the agreement table), so they prove nothing.
EFFORT_MARGIN = 0.01
# The NFCTSM input starts with a sub-millisecond spike of ~1e5–1e6 N m (equations note, §5)
# that dominates ∫‖u‖² dt; effort "after the transient" integrates from this time on.
TRANSIENT = 0.05


def _decreasing(metric: str):
    def test(get, tfs):
        e = [get(f"p1-tf{tf:g}")[metric] for tf in tfs]
        ok = all(a > b * (1 + EFFORT_MARGIN) for a, b in zip(e, e[1:]))
        return ok, ", ".join(f"T_f={tf:g}: {x:.5g}" for tf, x in zip(tfs, e))

    return test


def _xi_increasing(get, tfs):
    m = get("p1-tf1")
    return m["xi_monotone"] and m["xi_min_after_start"] > 0, \
        f"xi1 nondecreasing: {m['xi_monotone']}, min xi1 after t=0: {m['xi_min_after_start']:.3g}"


def _compare(metric, label, better=lambda a, b: a < b, runs=("p2-nfctsm", "p2-blr2018", "p2-bir2021")):
    def test(get, tfs):
        vals = [metric(get(r)) for r in runs]
        ok = all(better(vals[0], v) for v in vals[1:])
        return ok, ", ".join(f"{r.split('-', 1)[1]}: {_fmt(v)}" for r, v in zip(runs, vals))

    return test


def _car_constraint(get, tfs):
    n = sum(get("p3-nfctsm")["constraint"]["violations"])
    blr = get("p3-blr2018")
    inside = blr["status"] == Status.COMPLETED and blr["law_min_margin"] > 0
    return n == 0 and inside, (f"NFCTSM rho violations {n}; Berger (5) inside its funnel: {inside} "
                               f"(min gain margin {blr['law_min_margin']:.3g})")


def _car_berger_no_zero(get, tfs):
    f = _max(get("p3-blr2018")["final_abs_error"])
    rho_T = get("p3-nfctsm")["rho_T"]
    return f > rho_T, f"Berger (5) final |e| {f:.3g} vs rho_T {rho_T:g}"


def _car_nfctsm_zero(get, tfs):
    f = _max(get("p3-nfctsm")["final_abs_error"])
    rho_T = get("p3-nfctsm")["rho_T"]
    return f <= rho_T, f"NFCTSM final |e| {f:.3g} vs rho_T {rho_T:g}"


# ---------------------------------------------------------------- deciding quantities


def _tf_runs(get, tfs):
    return [(tf, get(f"p1-tf{tf:g}")) for tf in tfs]


def _start_share(m) -> float:
    """Share of ∫‖u‖² dt before ``TRANSIENT`` (the whole run's integral, less the log's from then on)."""
    total = m["control_energy"]
    return 1.0 - m["control_energy_late"] / total if total > 0 else float("nan")


def _dq_band_margin(get, tfs):
    worst = max(_tf_runs(get, tfs), key=lambda r: r[1]["band_usage"])
    v = 1.0 - worst[1]["band_usage"]
    # six digits: a margin of 0.99996 printed as 1 would read as an error of exactly zero
    return v, f"min (ρ − |e_i|)/ρ = {v:.6g} (T_f = {worst[0]:g} s)"


def _dq_start_share(get, tfs):
    least = min(_tf_runs(get, tfs), key=lambda r: _start_share(r[1]))
    v = _start_share(least[1])
    return v, f"{100 * v:.4g} % of ∫‖u‖² dt in the first {TRANSIENT * 1e3:g} ms (least: T_f = {least[0]:g} s)"


def _dq_band_usage(get, tfs):
    most = max(_tf_runs(get, tfs), key=lambda r: r[1]["band_usage"])
    v = most[1]["band_usage"]
    return v, f"max |e_i|/ρ = {_fmt(v)} (most: T_f = {most[0]:g} s)"


def _dq_spike(get, tfs):
    ratio = lambda m: m["peak_abs_u"] / m["u_max_late"] if m["u_max_late"] > 0 else math.inf  # noqa: E731
    least = min(_tf_runs(get, tfs), key=lambda r: ratio(r[1]))
    v = ratio(least[1])
    return v, (f"peak |u| = {_fmt(v)} × the largest logged |u| from {TRANSIENT * 1e3:g} ms on "
               f"(least: T_f = {least[0]:g} s)")


def _dq_xi_step(get, tfs):
    v = get("p1-tf1")["xi_min_step"]
    return v, f"smallest Δξ1 between log samples {_fmt(v)}"


def _dq_settling_lead(get, tfs):
    nf = _settle(get("p2-nfctsm"))
    best = min(_settle(get("p2-blr2018")), _settle(get("p2-bir2021")))
    v = nf - best if not (math.isinf(nf) and math.isinf(best)) else float("nan")
    return v, f"NFCTSM settles at {_fmt_time(nf)} (T_f = {get('p2-nfctsm')['Tf']:g} s); fastest funnel law: {_fmt_time(best)}"


def _dq_final_ratio(nf_run, others):
    def dq(get, tfs):
        nf = _max(get(nf_run)["final_abs_error"])
        best = min(_max(get(r)["final_abs_error"]) for r in others)
        v = nf / best if best > 0 else math.inf
        return v, f"final |e|: NFCTSM / best funnel law = {_fmt(v)}"

    return dq


def _dq_run_start_share(run):
    def dq(get, tfs):
        v = _start_share(get(run))
        return v, f"{100 * v:.4g} % of NFCTSM's ∫‖u‖² dt in the first {TRANSIENT * 1e3:g} ms"

    return dq


def _dq_late_ratio(get, tfs):
    nf = get("p2-nfctsm")["control_energy_late"]
    best = min(get(r)["control_energy_late"] for r in ("p2-blr2018", "p2-bir2021"))
    v = nf / best if best > 0 else math.inf
    return v, f"∫‖u‖² dt from {TRANSIENT * 1e3:g} ms: NFCTSM / smaller funnel law = {_fmt(v)}"


def _dq_envelope(get, tfs):
    m = get("p2-nfctsm")
    v = _max(m["final_abs_error"]) / m["rho_T"]
    return v, f"NFCTSM steady-state envelope = {_fmt(v)} ρ_T"


def _dq_car_margins(get, tfs):
    nf = 1.0 - get("p3-nfctsm")["band_usage"]
    blr = get("p3-blr2018")["law_min_margin"]
    return min(nf, blr), f"NFCTSM min (ρ − |e|)/ρ = {nf:.6g}; Berger (5) min gain margin {_fmt(blr)}"


def _dq_final_over_band(run, who):
    def dq(get, tfs):
        v = _max(get(run)["final_abs_error"]) / get("p3-nfctsm")["rho_T"]
        return v, f"{who} final |e| = {_fmt(v)} ρ_T"

    return dq


def _dq_before_tf(get, tfs):
    m = get("p3-nfctsm")
    late = m["control_energy_late"]
    v = m["energy_late_before_tf"] / late if late > 0 else float("nan")
    return v, (f"{100 * v:.3g} % of NFCTSM's ∫‖u‖² dt from {TRANSIENT * 1e3:g} ms is spent before "
               f"T_f = {m['Tf']:g} s")


def _fmt_time(t) -> str:
    return "never" if math.isinf(t) else f"{t:.3g} s"


BAND_MARGIN = Deciding(
    "smallest relative margin to the band, min over t and joints of (ρ − |e_i|)/ρ (1 kHz log)",
    "the constraint holds while this stays above 0; how close to 0 it came says how hard the band was pushed",
    _dq_band_margin)
START_SHARE = Deciding(
    f"share of ∫‖u‖² dt in the first {TRANSIENT * 1e3:g} ms",
    "near 1, the integral is the start spike of the adaptive term (ε = 0.002), set at t = 0 where ρ(0) is the "
    "same for every T_f; the comparison then measures the spike, not the convergence the claim is about",
    _dq_start_share)
BAND_USAGE = Deciding(
    "band usage, max over t and joints of |e_i|/ρ (1 kHz log)",
    "T_f shapes only ρ(t); while |e| stays far inside ρ the band never binds and T_f has nothing to act on, so "
    "the effort cannot follow it",
    _dq_band_usage)
SPIKE = Deciding(
    f"peak |u| over the largest logged |u| from {TRANSIENT * 1e3:g} ms on",
    "far above 1, the peak is the sub-millisecond start spike (at t = 0, before ρ differs between T_f values), "
    "not an effort of the convergence",
    _dq_spike)
XI_STEP = Deciding(
    "smallest increment of ξ1 between log samples",
    "ξ1 is the integral of a positive function: the claim holds while no increment is negative",
    _dq_xi_step)


# ---------------------------------------------------------------- condition maps

P1_TF = (0.25, 0.5, 1.0, 2.0, 3.0, 4.0)
"""T_f values the Part 1 maps run [s]; an effort cell compares one with the next."""


@functools.lru_cache(maxsize=None)
def _rho_start(name: str) -> float:
    """ρ(0) = ρ0 + ρ_T of a registered scenario (its file is the one source of both)."""
    from el_harness.sim import scenario

    ctl = scenario.load_file(scenario.registered()[name]).get("controller", {})
    return float(ctl["rho0"]) + float(ctl["rho_T"])


def _arm_run(tf, e0_share, *extra) -> MapRun:
    a = e0_share * _rho_start("arm-nfctsm")
    return MapRun("arm-nfctsm", (f"controller.Tf={tf!r}", f"initial.qpos=[{a!r}, {a!r}]", *extra))


def _p1_pair_cell(tf, e0_share):
    nxt = P1_TF[P1_TF.index(tf) + 1]
    return {f"p1-tf{tf:g}": _arm_run(tf, e0_share), f"p1-tf{nxt:g}": _arm_run(nxt, e0_share)}, (tf, nxt)


def _p1_single_cell(name=None):
    def cell(tf, e0_share):
        return {name or f"p1-tf{tf:g}": _arm_run(tf, e0_share)}, (tf,)

    return cell


def _eps_p1_cell(nfctsm_run, nfctsm_scenario, others):
    def cell(eps, p1):
        runs = {nfctsm_run: MapRun(nfctsm_scenario, (f"controller.epsilon={eps!r}", f"controller.p1={p1!r}"))}
        runs.update({name: MapRun(sc) for name, sc in others})
        return runs, ()

    return cell


ARM_FUNNELS = (("p2-blr2018", "arm-funnel-blr2018"), ("p2-bir2021", "arm-funnel-bir2021"))
CAR_FUNNEL = (("p3-blr2018", "car-funnel-blr2018"),)


def _funnel_cell(nfctsm, funnels, x_key, y_key):
    """Cells over funnel (or NFCTSM T_f) parameters; ``x_key``/``y_key``: ``controller.<key>`` of the funnel
    laws, or ``nfctsm.Tf`` for the NFCTSM run's T_f."""

    def cell(x, y):
        nf_over = tuple(f"controller.{k.split('.', 1)[1]}={v!r}" for k, v in ((x_key, x), (y_key, y))
                        if k.startswith("nfctsm."))
        fn_over = tuple(f"controller.{k}={v!r}" for k, v in ((x_key, x), (y_key, y)) if not k.startswith("nfctsm."))
        runs = {nfctsm[0]: MapRun(nfctsm[1], nf_over)}
        runs.update({name: MapRun(sc, fn_over) for name, sc in funnels})
        return runs, ()

    return cell


def _car_band_cell(rho0, tf):
    return {"p3-nfctsm": MapRun("car-nfctsm", (f"controller.rho0={rho0!r}", f"controller.Tf={tf!r}")),
            "p3-blr2018": MapRun("car-funnel-blr2018")}, ()


E0_AXIS = Axis("e0", "|e(0)|/ρ(0)", full=(0.0, 0.225, 0.45, 0.675, 0.9), quick=(0.0, 0.45, 0.9), paper=(0.0,),
               note="both joints start at q_i(0) = |e(0)| while q_d(0) = 0; up to 0.9 ρ(0)")
TF_PAIR_AXIS = Axis("Tf", "T_f", full=P1_TF[:-1], quick=P1_TF[:3], paper=(0.5, 1.0, 2.0), unit="s", log=True,
                    note=f"each cell: that T_f against the next of {', '.join(f'{t:g}' for t in P1_TF)} s")
TF_AXIS = Axis("Tf", "T_f", full=P1_TF, quick=P1_TF[:4], paper=(0.5, 1.0, 2.0, 3.0), unit="s", log=True)
EPS_AXIS = Axis("epsilon", "ε", full=(0.001, 0.002, 0.005, 0.02, 0.1), quick=(0.002, 0.01, 0.1), paper=(0.002,),
                log=True)
P1_AXIS = Axis("p1", "p1", full=(0.01, 0.1, 0.5, 2.0, 10.0), quick=(0.01, 0.1, 10.0), paper=(0.1,), log=True)
PSI_INF_AXIS = Axis("psi_inf", "ψ∞", full=(0.005, 0.01, 0.02, 0.05, 0.1), quick=(0.005, 0.05, 0.1), paper=(0.05,),
                    log=True, note="both funnel laws")
DECAY_AXIS = Axis("decay", "a", full=(0.5, 1.0, 2.0, 4.0, 8.0), quick=(1.0, 2.0, 4.0), paper=(2.0,), unit="1/s",
                  log=True, note="both funnel laws")
TF2_AXIS = Axis("Tf", "T_f", full=(0.25, 0.5, 1.0, 2.0, 4.0), quick=(0.5, 1.0, 2.0), paper=(1.0,), unit="s",
                log=True, note="the NFCTSM run's")
CAR_RHO0_AXIS = Axis("rho0", "ρ0", full=(1.2, 1.5, 1.99, 3.0, 5.0), quick=(1.2, 1.99, 5.0), paper=(1.99,),
                     note="ρ(0) = ρ0 + ρ_T must exceed |e(0)| = 1")
CAR_PSI_INF_AXIS = Axis("psi_inf", "ψ∞", full=(0.01, 0.02, 0.05, 0.1, 0.2), quick=(0.02, 0.1, 0.2), paper=(0.1,),
                        log=True)
CAR_DECAY_AXIS = Axis("decay", "a", full=(0.5, 1.0, 2.0, 4.0, 8.0), quick=(1.0, 2.0, 4.0), paper=(2.0,),
                      unit="1/s", log=True)

P1_HORIZON = (4.5, 2.0)
"""Part 1 map runs [s] (full, quick): past the largest T_f of the grid (4 s), in ``--quick`` up to
it (2 s), the quick horizon: its nominal runs at the paper's point serve the maps as they are."""
SHORT_HORIZON = (2.0, 2.0)
"""Maps at T_f = 1 s [s]: T_f, the 50 ms window and a second of steady state (``--quick``: its horizon,
whose nominal runs serve the paper's point as they are)."""

P1_EFFORT_WHY = ("The paper starts at e(0) = 0, where the band never binds (the deciding quantity), so T_f has "
                 "nothing to act on; an initial error up to 0.9 ρ(0) makes the band bind early, where T_f shapes "
                 "it. T_f itself: the paper's values are only in its figures (chosen 0.5, 1, 2, 3 s).")
ENERGY_WHY = ("ε sets how hard θ̂/(2ε²) acts at the start and p1 how fast θ̂ grows: the two set the start spike "
              "that dominates ∫‖u‖² dt (the deciding quantity). The paper states both (ε = 0.002, p1 = 0.1) but not "
              "why; the map asks whether the claim survives other values.")


def _p1_map(cell, x=TF_PAIR_AXIS):
    return ConditionMap(x, E0_AXIS, P1_EFFORT_WHY, cell, P1_HORIZON)


CLAIMS = (
    Claim("P1-constraint", "Part 1",
          "The proposed control meets the constraint on the tracking error for every T_f, even a small one.",
          "ρ-band violations of both joints (count of samples with |e_i| ≥ ρ(t))",
          "0 violations for every T_f", _constraint_all_tf, deciding=BAND_MARGIN,
          condition_map=_p1_map(_p1_single_cell(), TF_AXIS), fails_on=(Status.BOUNDARY,)),
    Claim("P1-effort-energy", "Part 1",
          "The smaller the convergence time T_f, the larger the control effort required.",
          "control energy ∫‖u‖² dt over the run", "more than 1 % larger for each smaller T_f",
          _decreasing("control_energy"), deciding=START_SHARE, condition_map=_p1_map(_p1_pair_cell)),
    Claim("P1-effort-energy-late", "Part 1",
          "The smaller the convergence time T_f, the larger the control effort required (after the start spike).",
          f"∫‖u‖² dt from t = {TRANSIENT:g} s (1 kHz log)", "more than 1 % larger for each smaller T_f",
          _decreasing("control_energy_late"), deciding=BAND_USAGE, condition_map=_p1_map(_p1_pair_cell)),
    Claim("P1-effort-peak", "Part 1",
          "The smaller the convergence time T_f, the larger the control effort required (peak input).",
          "peak |u|", "more than 1 % larger for each smaller T_f", _decreasing("peak_abs_u"), deciding=SPIKE,
          condition_map=_p1_map(_p1_pair_cell)),
    Claim("P1-xi", "Part 1",
          "ξ1 is positive and increasing (the integral of a positive function).",
          "ξ1(t) over the run", "ξ1 nondecreasing and > 0 after t = 0", _xi_increasing, deciding=XI_STEP,
          condition_map=_p1_map(_p1_single_cell("p1-tf1"), TF_AXIS)),
    Claim("P2-faster", "Part 2",
          "The proposed approach converges faster than Berger's controllers (5) and (20).",
          "settling time into the ρ_T band (worst joint; never = ∞)", "NFCTSM below both funnel laws",
          _compare(_settle, "settling"),
          deciding=Deciding("NFCTSM settling time less the fastest funnel law's",
                            "negative when NFCTSM settles first; a funnel law settles into ρ_T only if its "
                            "funnel ψ(t) narrows below ρ_T, which ψ∞ sets",
                            _dq_settling_lead),
          condition_map=ConditionMap(
              TF2_AXIS, PSI_INF_AXIS,
              "Settling into the ρ_T band is set by NFCTSM's T_f and by the funnel's floor ψ∞ (both chosen: the paper "
              "states neither for Part 2).",
              _funnel_cell(("p2-nfctsm", "arm-nfctsm"), ARM_FUNNELS, "nfctsm.Tf", "psi_inf"), P1_HORIZON)),
    Claim("P2-accurate", "Part 2",
          "The proposed approach converges more accurately; Berger's controls do not drive the error to zero.",
          "final |e| (max over the last 10 % of the horizon, worst joint)", "NFCTSM below both funnel laws",
          _compare(lambda m: _max(m["final_abs_error"]), "final"),
          deciding=Deciding("final |e| of NFCTSM over the best funnel law's",
                            "below 1 when NFCTSM ends closer; a funnel law's final error is bounded by its ψ∞ and "
                            "reached at the rate a",
                            _dq_final_ratio("p2-nfctsm", ("p2-blr2018", "p2-bir2021"))),
          condition_map=ConditionMap(
              PSI_INF_AXIS, DECAY_AXIS,
              "The funnel laws' final error follows their funnel ψ(t) = (ψ0 − ψ∞) e^(−a t) + ψ∞, whose ψ∞ and a the "
              "paper does not state (chosen 0.05, 2 1/s).",
              _funnel_cell(("p2-nfctsm", "arm-nfctsm"), ARM_FUNNELS, "psi_inf", "decay"), SHORT_HORIZON)),
    Claim("P2-energy", "Part 2",
          "Despite the better performance, the proposed approach requires less control energy.",
          "control energy ∫‖u‖² dt", "NFCTSM below both funnel laws",
          _compare(lambda m: m["control_energy"], "energy"),
          deciding=Deciding(START_SHARE.name, START_SHARE.why, _dq_run_start_share("p2-nfctsm")),
          condition_map=ConditionMap(EPS_AXIS, P1_AXIS, ENERGY_WHY,
                                     _eps_p1_cell("p2-nfctsm", "arm-nfctsm", ARM_FUNNELS), SHORT_HORIZON)),
    Claim("P2-energy-late", "Part 2",
          "The proposed approach requires less control energy (after the start spike).",
          f"∫‖u‖² dt from t = {TRANSIENT:g} s (1 kHz log)", "NFCTSM below both funnel laws",
          _compare(lambda m: m["control_energy_late"], "energy"),
          deciding=Deciding("∫‖u‖² dt from 50 ms, NFCTSM over the smaller funnel law's",
                            "below 1 when NFCTSM spends less once the start spike is over", _dq_late_ratio),
          condition_map=ConditionMap(EPS_AXIS, P1_AXIS, ENERGY_WHY,
                                     _eps_p1_cell("p2-nfctsm", "arm-nfctsm", ARM_FUNNELS), SHORT_HORIZON)),
    Claim("P2-no-oscillation", "Part 2",
          "The error under the proposed control shows no oscillation in the transient or steady state.",
          "steady-state error envelope: max |e| over the last 10 % of the horizon, relative to ρ_T",
          "NFCTSM envelope below ρ_T and below both funnel laws' envelopes",
          _compare(lambda m: _max(m["final_abs_error"]) / m["rho_T"], "envelope",
                   better=lambda a, b: a < 1.0 and a < b),
          deciding=Deciding("NFCTSM's steady-state envelope over ρ_T",
                            "below 1, NFCTSM stays inside its final band; the funnel laws' envelopes follow ψ∞ and a",
                            _dq_envelope),
          condition_map=ConditionMap(
              PSI_INF_AXIS, DECAY_AXIS,
              "The comparison's other side is the funnel laws' envelope, set by ψ∞ and a (chosen, not stated).",
              _funnel_cell(("p2-nfctsm", "arm-nfctsm"), ARM_FUNNELS, "psi_inf", "decay"), SHORT_HORIZON)),
    Claim("P3-constraint", "Part 3",
          "Both controllers keep the error within the permitted region of the performance function.",
          "NFCTSM ρ-band violations; Berger (5): completed inside its own funnel",
          "0 violations and Berger (5) never at its funnel boundary", _car_constraint,
          deciding=Deciding("the smaller of NFCTSM's min (ρ − |e|)/ρ and Berger (5)'s min gain margin",
                            "above 0, both stayed inside their bands", _dq_car_margins),
          condition_map=ConditionMap(
              CAR_RHO0_AXIS, TF2_AXIS,
              "The car starts at |e(0)| = 1: its margin is set by ρ(0) (ρ0 chosen 1.99; the paper's text is cut off) "
              "and by how fast the band shrinks, T_f (chosen 1 s).",
              _car_band_cell, P1_HORIZON),
          fails_on=(Status.BOUNDARY,)),
    Claim("P3-berger-no-convergence", "Part 3",
          "Berger's controller (5) could not drive the error on the car to zero.",
          "final |e| of Berger (5)", "above ρ_T", _car_berger_no_zero,
          deciding=Deciding("Berger (5)'s final |e| over ρ_T", "above 1, it did not converge into the band",
                            _dq_final_over_band("p3-blr2018", "Berger (5)")),
          condition_map=ConditionMap(
              CAR_PSI_INF_AXIS, CAR_DECAY_AXIS,
              "A funnel law's final error is bounded by its floor ψ∞, reached at the rate a (the literature's "
              "0.1 and 2 1/s, not the paper's).",
              _funnel_cell(("p3-nfctsm", "car-nfctsm"), CAR_FUNNEL, "psi_inf", "decay"), SHORT_HORIZON)),
    Claim("P3-nfctsm-converges", "Part 3",
          "The proposed control drives the car's error to zero (perfect tracking).",
          "final |e| of NFCTSM", "at most ρ_T", _car_nfctsm_zero,
          deciding=Deciding("NFCTSM's final |e| over ρ_T", "at most 1, it converged into the band",
                            _dq_final_over_band("p3-nfctsm", "NFCTSM")),
          condition_map=ConditionMap(
              CAR_RHO0_AXIS, TF2_AXIS,
              "Convergence into ρ_T by T_f from |e(0)| = 1 depends on ρ(0) (ρ0 chosen) and T_f (chosen).",
              _car_band_cell, P1_HORIZON)),
    Claim("P3-energy", "Part 3",
          "Although the proposed control performs better, it requires less control energy than Berger's (5).",
          "control energy ∫‖u‖² dt", "NFCTSM below Berger (5)",
          _compare(lambda m: m["control_energy"], "energy", runs=("p3-nfctsm", "p3-blr2018")),
          deciding=Deciding(START_SHARE.name, START_SHARE.why, _dq_run_start_share("p3-nfctsm")),
          condition_map=ConditionMap(EPS_AXIS, P1_AXIS, ENERGY_WHY,
                                     _eps_p1_cell("p3-nfctsm", "car-nfctsm", CAR_FUNNEL), SHORT_HORIZON)),
    Claim("P3-energy-late", "Part 3",
          "The proposed control requires less control energy than Berger's (5) (after the start spike).",
          f"∫‖u‖² dt from t = {TRANSIENT:g} s (1 kHz log)", "NFCTSM below Berger (5)",
          _compare(lambda m: m["control_energy_late"], "energy", runs=("p3-nfctsm", "p3-blr2018")),
          deciding=Deciding(f"share of NFCTSM's ∫‖u‖² dt from {TRANSIENT * 1e3:g} ms spent before T_f",
                            "near 1, what NFCTSM spends after the spike is the finite-time convergence from "
                            "|e(0)| = 1 within T_f, which the funnel law, with its slow funnel, does not attempt",
                            _dq_before_tf),
          condition_map=ConditionMap(EPS_AXIS, P1_AXIS, ENERGY_WHY,
                                     _eps_p1_cell("p3-nfctsm", "car-nfctsm", CAR_FUNNEL), SHORT_HORIZON)),
)


HELD, FAILED, CONDITIONAL, NOT_MEASURED = "held", "did not hold", "held only under a stated condition", "not measured"


@dataclasses.dataclass(frozen=True)
class Verdict:
    claim: Claim
    verdict: str
    reason: str
    outcomes: dict
    """(case, backend) -> (holds, values) or (None, error message) when a run is missing."""
    deciding: dict = dataclasses.field(default_factory=dict)
    """(case, backend) -> (value, text) of the claim's deciding quantity, where its runs were measured."""


def evaluate(claim: Claim, metrics: dict, tf_values=(0.5, 1, 2, 3)) -> Verdict:
    """``metrics[(case, backend)][run_name]`` -> metrics dict. Missing runs count as not measured.

    ``tf_values``: the T_f values Part 1 ran (``harness reproduce``: 0.5, 1, 2, 3 s; --quick
    0.5 and 1 s).
    """
    outcomes, deciding = {}, {}
    for case in CASES:
        for backend in BACKENDS:
            table = metrics.get((case, backend), {})

            def get(name, table=table):
                if name not in table:
                    raise KeyError(name)
                return table[name]

            try:
                outcomes[(case, backend)] = claim.test(get, tuple(tf_values))
            except KeyError as exc:
                outcomes[(case, backend)] = (None, f"run {exc.args[0]} missing")
                continue
            if claim.deciding is not None:
                deciding[(case, backend)] = claim.deciding.compute(get, tuple(tf_values))
    measured = {k: v for k, v in outcomes.items() if v[0] is not None}
    held = [k for k, v in measured.items() if v[0]]
    if not measured:
        verdict, reason = NOT_MEASURED, "no run of this claim completed"
    elif len(held) == len(outcomes):
        verdict, reason = HELD, "holds on the nominal and disturbed cases, continuous-time and engine"
    elif not held:
        verdict, reason = FAILED, "fails in every condition measured"
    else:
        names = ", ".join(f"{c} ({b})" for c, b in held)
        verdict, reason = CONDITIONAL, f"holds only for: {names}"
    return Verdict(claim, verdict, reason, outcomes, deciding)
