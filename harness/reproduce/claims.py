"""The claims registry: what the paper says about Parts 1–3, and the rule that tests each.

Every claim the paper's text makes about its simulations is registered here *before* any run,
with the metric that tests it, the rule (comparison and threshold) and the runs it reads. A
verdict is computed from measured metrics only: ``evaluate(claim, metrics)``. The condition
grid is fixed too: each claim is tested on the nominal and the disturbed case and on the
continuous-time reference (``analytic``) and the engine; the verdict is

- ``held``: the rule holds in every condition;
- ``did not hold``: it holds in none;
- ``held only under …``: it holds in some; the report names which.

A claim that does not hold is a finding, not an error.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

CASES = ("nominal", "disturbed")
BACKENDS = ("analytic", "engine")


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
    inside = blr["status"] == "completed" and blr["law_min_margin"] > 0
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


CLAIMS = (
    Claim("P1-constraint", "Part 1",
          "The proposed control meets the constraint on the tracking error for every T_f, even a small one.",
          "ρ-band violations of both joints (count of samples with |e_i| ≥ ρ(t))",
          "0 violations for every T_f", _constraint_all_tf),
    Claim("P1-effort-energy", "Part 1",
          "The smaller the convergence time T_f, the larger the control effort required.",
          "control energy ∫‖u‖² dt over the run", "more than 1 % larger for each smaller T_f",
          _decreasing("control_energy")),
    Claim("P1-effort-energy-late", "Part 1",
          "The smaller the convergence time T_f, the larger the control effort required (after the start spike).",
          f"∫‖u‖² dt from t = {TRANSIENT:g} s (1 kHz log)", "more than 1 % larger for each smaller T_f",
          _decreasing("control_energy_late")),
    Claim("P1-effort-peak", "Part 1",
          "The smaller the convergence time T_f, the larger the control effort required (peak input).",
          "peak |u|", "more than 1 % larger for each smaller T_f", _decreasing("peak_abs_u")),
    Claim("P1-xi", "Part 1",
          "ξ1 is positive and increasing (the integral of a positive function).",
          "ξ1(t) over the run", "ξ1 nondecreasing and > 0 after t = 0", _xi_increasing),
    Claim("P2-faster", "Part 2",
          "The proposed approach converges faster than Berger's controllers (5) and (20).",
          "settling time into the ρ_T band (worst joint; never = ∞)", "NFCTSM below both funnel laws",
          _compare(_settle, "settling")),
    Claim("P2-accurate", "Part 2",
          "The proposed approach converges more accurately; Berger's controls do not drive the error to zero.",
          "final |e| (max over the last 10 % of the horizon, worst joint)", "NFCTSM below both funnel laws",
          _compare(lambda m: _max(m["final_abs_error"]), "final")),
    Claim("P2-energy", "Part 2",
          "Despite the better performance, the proposed approach requires less control energy.",
          "control energy ∫‖u‖² dt", "NFCTSM below both funnel laws",
          _compare(lambda m: m["control_energy"], "energy")),
    Claim("P2-energy-late", "Part 2",
          "The proposed approach requires less control energy (after the start spike).",
          f"∫‖u‖² dt from t = {TRANSIENT:g} s (1 kHz log)", "NFCTSM below both funnel laws",
          _compare(lambda m: m["control_energy_late"], "energy")),
    Claim("P2-no-oscillation", "Part 2",
          "The error under the proposed control shows no oscillation in the transient or steady state.",
          "steady-state error envelope: max |e| over the last 10 % of the horizon, relative to ρ_T",
          "NFCTSM envelope below ρ_T and below both funnel laws' envelopes",
          _compare(lambda m: _max(m["final_abs_error"]) / m["rho_T"], "envelope",
                   better=lambda a, b: a < 1.0 and a < b)),
    Claim("P3-constraint", "Part 3",
          "Both controllers keep the error within the permitted region of the performance function.",
          "NFCTSM ρ-band violations; Berger (5): completed inside its own funnel",
          "0 violations and Berger (5) never at its funnel boundary", _car_constraint),
    Claim("P3-berger-no-convergence", "Part 3",
          "Berger's controller (5) could not drive the error on the car to zero.",
          "final |e| of Berger (5)", "above ρ_T", _car_berger_no_zero),
    Claim("P3-nfctsm-converges", "Part 3",
          "The proposed control drives the car's error to zero (perfect tracking).",
          "final |e| of NFCTSM", "at most ρ_T", _car_nfctsm_zero),
    Claim("P3-energy", "Part 3",
          "Although the proposed control performs better, it requires less control energy than Berger's (5).",
          "control energy ∫‖u‖² dt", "NFCTSM below Berger (5)",
          _compare(lambda m: m["control_energy"], "energy", runs=("p3-nfctsm", "p3-blr2018"))),
    Claim("P3-energy-late", "Part 3",
          "The proposed control requires less control energy than Berger's (5) (after the start spike).",
          f"∫‖u‖² dt from t = {TRANSIENT:g} s (1 kHz log)", "NFCTSM below Berger (5)",
          _compare(lambda m: m["control_energy_late"], "energy", runs=("p3-nfctsm", "p3-blr2018"))),
)


@dataclasses.dataclass(frozen=True)
class Verdict:
    claim: Claim
    verdict: str
    reason: str
    outcomes: dict
    """(case, backend) -> (holds, values) or (None, error message) when a run is missing."""


def evaluate(claim: Claim, metrics: dict, tf_values=(0.5, 1, 2, 3)) -> Verdict:
    """``metrics[(case, backend)][run_name]`` -> metrics dict. Missing runs count as not measured.

    ``tf_values``: the T_f values Part 1 ran (``harness reproduce``: 0.5, 1, 2, 3 s; --quick
    0.5 and 1 s).
    """
    outcomes = {}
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
    measured = {k: v for k, v in outcomes.items() if v[0] is not None}
    held = [k for k, v in measured.items() if v[0]]
    if not measured:
        verdict, reason = "not measured", "no run of this claim completed"
    elif len(held) == len(outcomes):
        verdict, reason = "held", "holds on the nominal and disturbed cases, continuous-time and engine"
    elif not held:
        verdict, reason = "did not hold", "fails in every condition measured"
    else:
        names = ", ".join(f"{c} ({b})" for c, b in held)
        verdict, reason = "held only under a stated condition", f"holds only for: {names}"
    return Verdict(claim, verdict, reason, outcomes)
