"""The claims registry: verdicts come from measurements, and a changed measurement flips them."""

import copy

import numpy as np
import pytest

from el_harness.reproduce import claims


def metrics(**over):
    base = {"constraint": {"violations": [0, 0]}, "control_energy": 100.0, "control_energy_late": 10.0,
            "peak_abs_u": 50.0, "settling_time": [0.5, 0.6], "final_abs_error": [1e-6, 2e-6], "rho_T": 0.01,
            "status": "completed", "law_min_margin": 0.2, "xi_monotone": True, "xi_min_after_start": 1e-3,
            "band_usage": 0.3, "u_max_late": 5.0, "xi_min_step": 1e-6, "energy_late_before_tf": 6.0, "Tf": 1.0}
    base.update(over)
    return base


def table():
    tf = {"p1-tf0.5": metrics(control_energy=300.0, peak_abs_u=90.0, control_energy_late=30.0),
          "p1-tf1": metrics(control_energy=200.0, peak_abs_u=70.0, control_energy_late=20.0)}
    runs = {**tf, "p2-nfctsm": tf["p1-tf1"],
            "p2-blr2018": metrics(control_energy=500.0, control_energy_late=50.0, settling_time=[None, 1.0], final_abs_error=[0.03, 0.01]),
            "p2-bir2021": metrics(control_energy=600.0, control_energy_late=60.0, settling_time=[None, None], final_abs_error=[0.03, 0.02]),
            "p3-nfctsm": metrics(final_abs_error=[1e-9]),
            "p3-blr2018": metrics(final_abs_error=[0.05], control_energy=1000.0, control_energy_late=100.0)}
    return {(c, b): copy.deepcopy(runs) for c in claims.CASES for b in claims.BACKENDS}


def verdict(claim_id, t):
    claim = next(c for c in claims.CLAIMS if c.id == claim_id)
    return claims.evaluate(claim, t, tf_values=(0.5, 1))


@pytest.mark.parametrize("claim", [c.id for c in claims.CLAIMS])
def test_every_claim_evaluates(claim):
    v = verdict(claim, table())
    assert v.verdict == "held", (claim, v.outcomes)


def test_changing_one_measurement_flips_to_a_stated_condition():
    t = table()
    t[("disturbed", "engine")]["p1-tf0.5"]["constraint"]["violations"] = [3, 0]
    v = verdict("P1-constraint", t)
    assert v.verdict == "held only under a stated condition"
    assert "disturbed (engine)" not in v.reason and "nominal (analytic)" in v.reason


def test_changing_every_measurement_flips_to_did_not_hold():
    t = table()
    for cond in t.values():
        cond["p2-nfctsm"]["control_energy"] = 1e6
    assert verdict("P2-energy", t).verdict == "did not hold"


def test_effort_needs_a_margin_not_noise():
    t = table()
    for cond in t.values():
        cond["p1-tf0.5"]["control_energy"] = cond["p1-tf1"]["control_energy"] * 1.001  # 0.1 %: not measurable
    assert verdict("P1-effort-energy", t).verdict == "did not hold"


def test_missing_run_is_not_measured():
    t = table()
    for cond in t.values():
        del cond["p3-blr2018"]
    v = verdict("P3-energy", t)
    assert v.verdict == "not measured"


# ---------------------------------------------------------------- deciding quantities from the logs


@pytest.fixture(scope="module")
def small_case(tmp_path_factory):
    """The runs every claim reads, nominal, on the engine, 0.15 s (car's T_f 0.1 s: its "before
    T_f" window ends inside the run), through the reproduction's own job."""
    from el_harness.reproduce import plan

    out = tmp_path_factory.mktemp("small")
    runs = {"p1-tf0.5": ("arm-nfctsm", ("controller.Tf=0.5",)), "p1-tf1": ("arm-nfctsm", ("controller.Tf=1",)),
            "p2-blr2018": ("arm-funnel-blr2018", ()), "p2-bir2021": ("arm-funnel-bir2021", ()),
            "p3-nfctsm": ("car-nfctsm", ("controller.Tf=0.1",)), "p3-blr2018": ("car-funnel-blr2018", ())}
    results = []
    for key, (name, over) in runs.items():
        spec = plan.RunSpec(key, "nominal", "engine", name, over, key, "test")
        r = plan.run_job(spec, 0.15, str(out))
        assert r["status"] == "completed", r["message"]
        results.append(r)
    return results


def _from_logs(results, tfs) -> dict:
    """Every claim's deciding quantity, computed here from the MCAP logs alone: channels, and
    the metrics record the log carries (peaks and whole-run integrals need every step)."""
    from el_harness.log import read_log

    logs = {r["spec"]["key"]: read_log(r["log"]) for r in results}
    logs["p2-nfctsm"] = logs["p1-tf1"]
    m = lambda n: logs[n].metadata["metrics"]  # noqa: E731
    ch = lambda n, topic: logs[n].channels[topic]  # noqa: E731
    ctl = lambda n: logs[n].metadata["scenario"]["config"]["controller"]  # noqa: E731

    def usage(n):
        tr = ch(n, "/tracking")
        return float(np.max(np.abs(tr["e"]).max(axis=1) / tr["rho"][:, 0]))

    def energy(n, lo, hi=np.inf):
        c = ch(n, "/control")
        t = c["t"]
        p = (c["u"] ** 2).sum(axis=1) * np.diff(t, append=t[-1])
        return float(p[(t >= lo) & (t < hi)].sum())

    def u_late(n):
        c = ch(n, "/control")
        return float(np.abs(c["u"][c["t"] >= claims.TRANSIENT]).max())

    def final(n):
        return max(m(n)["final_abs_error"])

    def settle(n):
        s = m(n)["settling_time"]
        return np.inf if None in s else max(s)

    def share(n):
        return 1 - energy(n, claims.TRANSIENT) / m(n)["control_energy"]

    def funnel_margin(n):
        e, i = ch(n, "/tracking")["e"], ch(n, "/internals")
        psi2 = i["psi"][:, 0] ** 2
        return float(np.min(np.minimum(1 - (e ** 2).sum(axis=1) / psi2, 1 - (i["e1"] ** 2).sum(axis=1) / psi2)))

    p1 = [f"p1-tf{tf:g}" for tf in tfs]
    lead = settle("p2-nfctsm") - min(settle("p2-blr2018"), settle("p2-bir2021"))
    return {
        "P1-constraint": 1 - max(usage(n) for n in p1),
        "P1-effort-energy": min(share(n) for n in p1),
        "P1-effort-energy-late": max(usage(n) for n in p1),
        "P1-effort-peak": min(m(n)["peak_abs_u"] / u_late(n) for n in p1),
        "P1-xi": float(np.diff(ch("p1-tf1", "/internals")["xi"][:, 0]).min()),
        "P2-faster": lead if not np.isnan(lead) else np.nan,
        "P2-accurate": final("p2-nfctsm") / min(final("p2-blr2018"), final("p2-bir2021")),
        "P2-energy": share("p2-nfctsm"),
        "P2-energy-late": energy("p2-nfctsm", claims.TRANSIENT) / min(energy(n, claims.TRANSIENT)
                                                                       for n in ("p2-blr2018", "p2-bir2021")),
        "P2-no-oscillation": final("p2-nfctsm") / ctl("p2-nfctsm")["rho_T"],
        "P3-constraint": min(1 - usage("p3-nfctsm"), funnel_margin("p3-blr2018")),
        "P3-berger-no-convergence": final("p3-blr2018") / ctl("p3-nfctsm")["rho_T"],
        "P3-nfctsm-converges": final("p3-nfctsm") / ctl("p3-nfctsm")["rho_T"],
        "P3-energy": share("p3-nfctsm"),
        "P3-energy-late": energy("p3-nfctsm", claims.TRANSIENT, ctl("p3-nfctsm")["Tf"])
        / energy("p3-nfctsm", claims.TRANSIENT),
    }


@pytest.mark.parametrize("claim", [c.id for c in claims.CLAIMS])
def test_deciding_quantity_recomputed_from_the_logs(small_case, claim):
    from el_harness.reproduce import plan

    tfs = (0.5, 1)
    table = plan.metrics_table(small_case)
    v = claims.evaluate(next(c for c in claims.CLAIMS if c.id == claim), table, tfs)
    value, text = v.deciding[("nominal", "engine")]
    want = _from_logs(small_case, tfs)[claim]
    print(claim, value, want, text)
    # the same rows, read from the file instead of memory: equal but for summation order
    assert value == pytest.approx(want, rel=1e-9, nan_ok=True)
    assert text
