"""The reproduction's figures (from the logs) and its report (``report.md``, ``report.html``)."""

from __future__ import annotations

import datetime
import functools
import html
import math
from pathlib import Path

import numpy as np

from el_harness.log import read_log
from el_harness.reproduce.plan import ALIASES
from el_harness.status import Status

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")
E_FLOOR = 1e-14      # |e| axes are logarithmic; exact zeros are drawn at this floor
U_LINTHRESH = 10.0   # symmetric-log input axes: linear within ±10 N m (N)


FIGURE_FIELDS = {"/tracking": ("e", "rho"), "/control": ("u",), "/internals": ("xi", "psi")}
"""What the paper figures draw, per channel (each field with its ``min_``/``max_`` extremes)."""


@functools.lru_cache(maxsize=256)
def _load(path: str) -> dict:
    return read_log(path, channels=list(FIGURE_FIELDS)).channels


def figure_channels(channels: dict) -> dict:
    """The part of a run's logged channels (topic -> {"t", field: array}, as ``read_log`` and
    ``runlog.channel_arrays`` give them) the figures draw: handed to the figure jobs with the
    run, so they need not decode the log (the same values bit for bit: the rows written to it)."""
    out = {}
    for topic, names in FIGURE_FIELDS.items():
        ch = channels.get(topic)
        if ch is not None:
            out[topic] = {k: v for k, v in ch.items()
                          if k == "t" or k.removeprefix("min_").removeprefix("max_") in names}
    return out


def _runs_by(data: dict) -> dict:
    by = {}
    for r in data["runs"]:
        s = r["spec"]
        by[(s["key"], s["case"], s["backend"])] = r
    by.update({(alias, c, b): by[(src, c, b)] for (src_key, c, b) in list(by)
               for alias, src in ALIASES.items() if src_key == src})
    return by


def _series(by, key, case, backend, what, index, prefix=""):
    """(t, values) of a logged quantity; ``prefix`` "min_" or "max_": its extremes over the
    samples between rows (log format 3; None for an older log)."""
    r = by.get((key, case, backend))
    if r is None or not r["log"]:
        return None
    ch = r.get("channels") or _load(r["log"])
    topic, field = {"e": ("/tracking", "e"), "u": ("/control", "u"), "xi": ("/internals", "xi"),
                    "rho": ("/tracking", "rho"), "psi": ("/internals", "psi")}[what]
    field = prefix + field
    if field not in ch[topic]:
        return None
    return ch[topic]["t"], ch[topic][field][:, index]


def _envelope(by, key, case, backend, what, index):
    """(t, low, high): the range of the quantity between logged rows, which a 1 kHz curve
    misses (the NFCTSM input's sub-millisecond start spike); for |e| from |e| to its peak."""
    lo, hi = (_series(by, key, case, backend, what, index, p) for p in ("min_", "max_"))
    if lo is None or hi is None:
        return None
    if what == "e":
        a, b = np.abs(lo[1]), np.abs(hi[1])
        low = np.where(np.sign(lo[1]) == np.sign(hi[1]), np.minimum(a, b), 0.0)  # 0 where e crossed zero
        return lo[0], np.maximum(low, E_FLOOR), np.maximum(np.maximum(a, b), E_FLOOR)
    return lo[0], lo[1], hi[1]


FIGURES = [
    # (file, paper figure, part, keys with labels, quantity, index, y label)
    ("fig02_part1_e1.png", "Figure 2", "Part 1", "tf", "e", 0, "|e1| = |q1 − q1d| [rad]"),
    ("fig03_part1_e2.png", "Figure 3", "Part 1", "tf", "e", 1, "|e2| = |q2 − q2d| [rad]"),
    ("fig04_part1_u1.png", "Figure 4", "Part 1", "tf", "u", 0, "u1 [N m]"),
    ("fig05_part1_u2.png", "Figure 5", "Part 1", "tf", "u", 1, "u2 [N m]"),
    ("fig06_part1_xi1.png", "Figure 6", "Part 1", "tf", "xi", 0, "ξ1"),
    ("fig07_part2_e1.png", "Figure 7", "Part 2", "p2", "e", 0, "|e1| [rad]"),
    ("fig08_part2_e2.png", "Figure 8", "Part 2", "p2", "e", 1, "|e2| [rad]"),
    ("fig09_part2_u1.png", "Figure 9", "Part 2", "p2", "u", 0, "u1 [N m]"),
    ("fig10_part2_u2.png", "Figure 10", "Part 2", "p2", "u", 1, "u2 [N m]"),
    ("fig11_part2_xi1.png", "Figure 11", "Part 2", "p2xi", "xi", 0, "ξ1"),
    ("fig13_part3_e.png", "Figure 13", "Part 3", "p3", "e", 0, "|e| = |y − y_ref| [m]"),
    ("fig14_part3_u.png", "Figure 14", "Part 3", "p3", "u", 0, "u [N]"),
    ("fig15_part3_xi.png", "Figure 15", "Part 3", "p3xi", "xi", 0, "ξ"),
    ("dev_variants_e1.png", "Deviation", "Deviations", "dev", "e", 0, "|e1| [rad]"),
]


def _keys(group: str, tf_values) -> list[tuple[str, str]]:
    return {
        "tf": [(f"p1-tf{tf:g}", f"T_f = {tf:g} s") for tf in tf_values],
        "p2": [("p2-nfctsm", "NFCTSM (T_f = 1 s)"), ("p2-blr2018", "Berger (5) = BLR 2018"),
               ("p2-bir2021", "Berger (20) = BIR 2021")],
        "p2xi": [("p2-nfctsm", "NFCTSM (T_f = 1 s)")],
        "p3": [("p3-nfctsm", "NFCTSM"), ("p3-blr2018", "Berger (5) = BLR 2018")],
        "p3xi": [("p3-nfctsm", "NFCTSM")],
        "dev": [("dev-corrected", "corrected"), ("dev-as_printed", "as printed")],
    }[group]


def figures(data: dict, out_dir: Path) -> list[dict]:
    """Draws every paper figure from the runs' logs; returns [{file, figure, part, caption}]."""
    return [draw_figure(data, out_dir, k) for k in range(len(FIGURES))]


def figure_groups(n: int) -> list[list[int]]:
    """``FIGURES`` indices in up to n jobs, the figures of one part together: a job reads each
    log it draws from once (``_load`` caches per process), Part 1's (and the deviation's, whose
    corrected run is Part 1's T_f = 1 s) apart from Parts 2 and 3's."""
    parts = [[k for k, f in enumerate(FIGURES) if f[2] in ("Part 1", "Deviations")],
             [k for k, f in enumerate(FIGURES) if f[2] not in ("Part 1", "Deviations")]]
    return parts if n > 1 else [parts[0] + parts[1]]


FIGURE_BACKENDS = ("analytic", "engine")
"""The backends the paper figures draw (the reference solid, the engine dotted)."""


def figure_data(runs: list[dict], tf_values, indices: list[int]) -> dict:
    """The ``data`` a figure job draws ``FIGURES[indices]`` from: spec, log and (where the run
    returned them) ``channels`` of only the runs those figures show."""
    keys = {key for k in indices for key, _ in _keys(FIGURES[k][3], tf_values)}
    keys |= {src for alias, src in ALIASES.items() if alias in keys}
    return {"config": {"tf": list(tf_values)},
            "runs": [{k: r[k] for k in ("spec", "log", "channels") if k in r} for r in runs
                     if r["spec"]["key"] in keys and r["spec"]["backend"] in FIGURE_BACKENDS]}


LEGEND_COLUMNS = 4
PNG = {"compress_level": 1}
"""zlib level 1, not 6: encoding dominates a figure's writing at level 6, for few bytes saved
(docs/performance.md)."""


def _pyplot():
    """matplotlib's pyplot on the Agg backend, imported by the first figure drawn: the process
    that plans the reproduction and writes its report draws none (its workers do, from a
    forkserver that preloaded pyplot: ``plan.PRELOAD``), and would carry matplotlib through its
    start and its exit for nothing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_figure(data: dict, out_dir: Path, index: int) -> dict:
    """Draws ``FIGURES[index]`` from the logs of ``data["runs"]`` (each ``spec`` and ``log``,
    and the log's ``channels`` where the run passed them on: ``figure_channels``)."""
    by = _runs_by(data)
    tf_values = data["config"]["tf"]
    fname, fig_id, part, group, what, idx, ylabel = FIGURES[index]
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
    for ax, case in zip(axes, ("nominal", "disturbed")):
        marked = False
        for k, (key, label) in enumerate(_keys(group, tf_values)):
            color = COLORS[k % len(COLORS)]
            for backend, lw, ls in (("analytic", 1.3, "-"), ("engine", 0.9, ":")):
                s = _series(by, key, case, backend, what, idx)
                if s is not None:
                    y = np.maximum(np.abs(s[1]), E_FLOOR) if what == "e" else s[1]
                    ax.plot(s[0], y, color=color, lw=lw, ls=ls, label=f"{label} ({backend})")
                env = _envelope(by, key, case, backend, what, idx)
                if env is not None:
                    ax.fill_between(env[0], env[1], env[2], color=color, alpha=0.18 if backend == "analytic" else 0.1,
                                    lw=0, step="pre")
                    # The window of a spike is a sliver of a 10 s axis: its extreme gets a marker.
                    k = int(np.argmax(np.abs(env[2]) if what == "e" else np.maximum(np.abs(env[1]), np.abs(env[2]))))
                    top = env[2][k] if what == "e" or abs(env[2][k]) >= abs(env[1][k]) else env[1][k]
                    ax.plot([env[0][k]], [top], ls="none", marker="v" if top < 0 else "^", ms=5, color=color,
                            label="largest between rows" if not marked else None)
                    marked = True
            if what == "e":
                band = _series(by, key, case, "analytic", "rho", 0)
                funnel = _series(by, key, case, "analytic", "psi", 0)
                if funnel is not None:
                    ax.plot(funnel[0], funnel[1], color=color, lw=0.8, ls="-.",
                            label=f"ψ(t) of {label.split(' =')[0]}")
                elif band is not None and (group == "tf" or k == 0):
                    ax.plot(band[0], band[1], color=color if group == "tf" else "k", lw=0.8, ls="--",
                            label="ρ(t)" if group != "tf" else f"ρ(t), T_f = {label.split('= ')[1]}")
        if what == "e":
            ax.set_yscale("log")
        elif what == "u":
            ax.set_yscale("symlog", linthresh=U_LINTHRESH)
        ax.set_title(f"{fig_id} ({part}), {case}")
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(ylabel)
    handles, labels = axes[0].get_legend_handles_labels()
    rows = math.ceil(len(labels) / LEGEND_COLUMNS)
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(LEGEND_COLUMNS, len(labels)), fontsize=7,
                   bbox_to_anchor=(0.5, 0.0))
    # Fixed margins (the x label, then the legend's rows), not tight_layout: it lays out every
    # tick label of every axis twice, a large share of the drawing time (docs/performance.md).
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.075, right=0.99, top=0.91, wspace=0.05, bottom=(0.55 + 0.17 * rows) / height)
    path = out_dir / fname
    fig.savefig(path, dpi=100, pil_kwargs=PNG)
    plt.close(fig)
    scale = {"e": f"|e| on a log axis (zeros at {E_FLOOR:g}) with the band ρ(t) and funnels ψ(t)",
             "u": f"symmetric-log axis, linear within ±{U_LINTHRESH:g}"}.get(what, "linear axis")
    return {"file": fname, "figure": fig_id, "part": part,
            "caption": f"{fig_id} ({part}): {ylabel}; solid: analytic (continuous-time reference), "
                       f"dotted: MuJoCo engine; {scale}. Lines: the 1 kHz log rows; shaded: the range "
                       f"of the quantity between rows (every engine control tick, every solver step "
                       f"of the reference), with a marker at its largest value: the sub-millisecond "
                       f"start spike of the NFCTSM input."}


STATE_COLORS = {"held": "#7fc97f", "did not hold": "#f0777a", "stopped": "#bdbdbd", None: "#ffffff"}
MAP_BACKEND_TITLES = {"engine": "engine (MuJoCo, sampled controller): every cell",
                      "analytic": "continuous-time reference: corners and the paper's point"}


def map_file(claim_id: str) -> str:
    return f"map_{claim_id}.png"


def map_figures(data: dict, out_dir: Path) -> list[dict]:
    """One figure per condition map: a verdict grid per backend, the paper's cells framed, each
    judged cell labelled with the claim's deciding quantity."""
    from matplotlib.patches import Patch, Rectangle

    plt = _pyplot()
    out = []
    for m in data["maps"]:
        xs, ys = m["x"]["values"], m["y"]["values"]
        fig, axes = plt.subplots(1, len(m["grids"]), figsize=(4.2 * len(m["grids"]), 1.3 + 0.5 * len(ys)),
                                 squeeze=False)
        for ax, (backend, grid) in zip(axes[0], m["grids"].items()):
            for iy, row in enumerate(grid):
                for ix, cell in enumerate(row):
                    state = cell["state"] if cell else None
                    ax.add_patch(Rectangle((ix - 0.5, iy - 0.5), 1, 1, facecolor=STATE_COLORS[state],
                                           edgecolor="#888888", lw=0.5, hatch="//" if state is None else None))
                    if cell and cell["deciding"] is not None and state in ("held", "did not hold"):
                        ax.text(ix, iy, f"{cell['deciding']:.2g}", ha="center", va="center", fontsize=7)
                    elif state == "stopped":
                        ax.text(ix, iy, "stopped", ha="center", va="center", fontsize=6)
            for ix, iy in m["paper_cells"]:
                ax.add_patch(Rectangle((ix - 0.5, iy - 0.5), 1, 1, fill=False, edgecolor="k", lw=2.2))
            ax.set_xlim(-0.5, len(xs) - 0.5)
            ax.set_ylim(-0.5, len(ys) - 0.5)
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
            ax.set_xlabel(_axis_label(m["x"]), fontsize=8)
            ax.set_ylabel(_axis_label(m["y"]), fontsize=8)
            ax.set_title(MAP_BACKEND_TITLES.get(backend, backend), fontsize=8)
        fig.suptitle(f"{m['claim']}: where the claim held (nominal, {m['horizon']:g} s runs); "
                     f"framed: the paper's point; numbers: the deciding quantity", fontsize=8)
        fig.legend([Patch(facecolor=STATE_COLORS[k], edgecolor="#888888", hatch="//" if k is None else None)
                    for k in ("held", "did not hold", "stopped", None)],
                   ["held", "did not hold", "run stopped, not judged", "not run"], loc="lower center", ncol=4,
                   fontsize=7, bbox_to_anchor=(0.5, 0.0))
        height = fig.get_figheight()
        fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.45 / height, bottom=0.8 / height, wspace=0.3)
        fname = map_file(m["claim"])
        fig.savefig(out_dir / fname, dpi=100, pil_kwargs=PNG)
        plt.close(fig)
        out.append({"file": fname, "claim": m["claim"]})
    return out


def _axis_label(a: dict) -> str:
    unit = f" [{a['unit']}]" if a["unit"] else ""
    return f"{a['label']}{unit}" + (" (log grid)" if a["log"] else "")


# ---------------------------------------------------------------- report text

PAPER_STATED = [
    ("K1, K2, K3, K4", "diag(2,2), diag(1,1), diag(1,1), diag(5,5)", "as stated"),
    ("γ1, γ2", "0.9, 0.6", "as stated"),
    ("p1, p2", "0.1, 0.1", "as stated"),
    ("ε", "0.002", "as stated"),
    ("ρ0, ρ_T, κ", "1, 0.01, 0.5", "as stated (arm)"),
    ("arm: m1, m2, l1, l2, g", "1 kg, 1 kg, 1 m, 1 m, 9.81 m/s²", "as stated; point masses at the tips"),
    ("arm: q(0), q̇(0), q_d", "0, 0, (sin t, sin 2t)", "as stated"),
    ("car: y_ref", "cos t", "as stated"),
]
CHOSEN = [
    ("T_f (Part 1)", "values only in the figures", "0.5, 1, 2, 3 s (--quick: 0.5, 1)"),
    ("T_f (Parts 2, 3)", "not stated", "1 s"),
    ("horizon", "not stated", "10 s (--quick: 2 s)"),
    ("θ̂(0), ξ(0)", "not stated", "0, 0"),
    ("car: m1, m2, k, d, α", "text cut off", "4 kg, 1 kg, 2 N/m, 1 N s/m, π/4 (the literature's values)"),
    ("car: ρ0", "not stated", "1.99, so that ρ(0) = 2 > |e(0)| = 1"),
    ("Berger (5), (20)", "reference list missing", "BLR 2018 and BIR 2021 funnel laws (an assumption)"),
    ("funnel ψ (arm, car)", "not stated", "3 e^(−2t)-shaped to 0.05; 5 e^(−2t) + 0.1"),
    ("disturbance (arm)", "not stated", "multisine 2 N m (1.3, 3.7 rad/s) + 0.5 N m bias per joint; 0.2 kg tip payload"),
    ("disturbance (car)", "not stated", "multisine 1 N (0.7, 2.3 rad/s) + 0.2 N bias on the car; masses +10 % / −10 %"),
    ("engine integrator, timestep", "continuous time", "Euler; 5 µs for NFCTSM and BLR on the arm, 20 µs, 100 µs others"),
    ("reference solver", "not stated", "Radau, rtol 1e-6, atol 1e-8 (--quick: 1e-5, 1e-7)"),
    ("divergence guard", "—", "|u| ≤ 1e9"),
]
DEVIATIONS = [
    "Eq. (25): the printed M has a garbled second row; the harness uses the Christoffel-consistent M.",
    "Eq. (25): the printed C gives the right C q̇ but is not the Christoffel form (Ṁ − 2C not skew); "
    "harness validate uses it as the skew check's negative control.",
    "Eq. (11): Ṡ = Λ(Y + τ + τ_d) − K1 S cannot hold; the exact identity is Ṡ = Λ(Y + τ + τ_d) − (K1 + ξ) S "
    "with Y containing γ1 ξ σ; with the printed Y the identity fails by −ξ x1 (tested).",
    "Eq. (11): the k2 exponents of Λ and Y are swapped (harmless with K2 = I, as in the paper).",
    "Eq. (13): \"Λ²‖S‖²\" is read as ‖Λ S‖², the form the stability proof needs.",
    "Eq. (26): no gravity term; the MJCF has gravity off so that the engine reproduces (26) exactly.",
]


def _fmt(x, nd=3):
    if x is None:
        return "—"
    if isinstance(x, str):
        return x
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, (list, tuple)):
        return ", ".join(_fmt(v, nd) for v in x)
    if isinstance(x, float):
        if math.isinf(x):
            return "∞"
        if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e5):
            return f"{x:.{nd}g}"
        return f"{x:.{nd}g}"
    return str(x)


def markdown_table(header, rows) -> list[str]:
    """A GitHub Markdown table's lines; every cell's ``|`` escaped."""
    def cell(c) -> str:
        return str(c).replace("|", "\\|")  # a bare | would split the cell (headers too: "max |e|")

    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for r in rows:
        out.append("| " + " | ".join(cell(c) for c in r) + " |")
    return out


def _details(summary: str, body: str) -> str:
    """A mark with its values on demand (HTML ``<details>``, which Markdown passes through)."""
    return f"<details><summary>{summary}</summary>{html.escape(str(body), quote=False)}</details>"


def _deciding_cell(v: dict) -> str:
    d = v.get("deciding") or {}
    vals = d.get("values") or {}
    if not vals:
        return "—"
    first = vals.get("nominal/analytic") or next(iter(vals.values()))
    rest = "; ".join(f"{k}: {q['text']}" for k, q in vals.items())
    return _details(first["text"], rest)


def _why(data: dict) -> list[str]:
    """Per claim: the deciding quantity, and for a claim that did not hold everywhere its maps."""
    maps_by = {m["claim"]: m for m in data.get("maps", [])}
    figs = {f["claim"]: f["file"] for f in data.get("map_figures", [])}
    info = data.get("map_runs") or {}
    lines = ["## Why each claim held or not", "",
             "For every claim, the quantity that decides it (registered with the claim), per condition. For every "
             "claim that did not hold or held only under a condition, its condition map: the claim's own rule "
             "applied cell by cell, nominal case, over two choices the paper leaves open or states without "
             "reason; the engine runs every cell, the continuous-time reference the corners and the paper's point. Map runs use the horizon stated with each map, shorter than the claims' runs "
             f"({data['config']['duration']:g} s) where it still covers T_f and the claim's window.", ""]
    if info:
        lines += [f"Map runs: {info['made']} made ({info['worker_seconds']:.0f} s of worker time), {info['reused']} "
                  f"taken from the runs above (same resolved scenario)."
                  + (f" Could not be made: {'; '.join(info['failed'])}." if info.get("failed") else ""), ""]
    for v in data["verdicts"]:
        d = v.get("deciding") or {}
        lines += [f"### {v['id']}: {v['verdict']}", ""]
        if d.get("name"):
            lines += [f"Deciding quantity: {d['name']}. Why: {d['why']}.", ""]
            lines += [f"- {k}: {q['text']}" for k, q in d["values"].items()] + [""]
        m = maps_by.get(v["id"])
        if m is None:
            if v["verdict"] != "held":
                lines += ["No condition map: its runs were not measured.", ""]
            continue
        x, y = m["x"], m["y"]
        lines += [f"Condition map: {_axis_label(x)} ∈ {{{_values(x)}}} × {_axis_label(y)} ∈ {{{_values(y)}}}, "
                  f"{m['horizon']:g} s runs. {m['why']}"
                  + "".join(f" {a['label']}: {a['note']}." for a in (x, y) if a["note"]), ""]
        for backend, sentence in m["sentences"].items():
            lines += [f"- {'Engine' if backend == 'engine' else 'Continuous-time reference'}: the claim {sentence}"]
        lines += [""]
        if v["id"] in figs:
            lines += [f"![condition map of {v['id']}]({figs[v['id']]})", ""]
    return lines


def _values(axis: dict) -> str:
    return ", ".join(f"{v:g}" for v in axis["values"])


def _phases(data: dict) -> str:
    p = data.get("phase_walls")
    if not p:
        return ""
    return (f" (runs, periods and accuracy {p['runs']:.0f} s; condition maps, figures and agreement "
            f"{p['maps_figures_agreement']:.0f} s; report {p['report']:.0f} s)")


def markdown(data: dict) -> str:
    mode = "quick (--quick)" if data["quick"] else "full"
    cfg = data["config"]
    lines = [f"# Reproduction of Xuan-Mung & Golestani (2022), Parts 1–3 — {mode}",
             "",
             f"Generated {datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} by "
             f"`harness reproduce{' --quick' if data['quick'] else ''}` in {data['wall_time']:.0f} s on "
             f"{data['workers']} worker process(es){_phases(data)}. Horizon {cfg['duration']:g} s; Part 1 T_f ∈ "
             f"{{{', '.join(f'{t:g}' for t in cfg['tf'])}}} s.",
             ""]
    if data["quick"]:
        lines += ["**Quick mode**: shorter horizon, fewer T_f, solver tolerances "
                  f"rtol {cfg['rtol']:g} / atol {cfg['atol']:g}, control-period bisection on a "
                  f"{cfg['period_horizon']:g} s horizon, 3 × 3 condition maps. Verdicts on a 2 s horizon are not the paper's "
                  "10 s ones.", ""]
    errors = [r for r in data["runs"] if r["status"] == Status.ERROR]
    if errors:
        lines += ["**Runs that could not be made:**", ""] + [f"- {r['spec']['key']} {r['spec']['case']} "
                                                             f"{r['spec']['backend']}: {r['message']}" for r in errors] + [""]

    lines += ["## Claims", "",
              "Each claim's metric, rule, conditions, deciding quantity and condition map are fixed in "
              "`harness/reproduce/claims.py` before any run; the verdict is computed from the measured metrics below "
              "(analytic = continuous-time reference, engine = MuJoCo with the sampled controller). ✔ / ✘: the rule "
              "held / did not hold in that condition (open a mark for the values).", ""]
    conds = [("nominal", "analytic"), ("nominal", "engine"), ("disturbed", "analytic"), ("disturbed", "engine")]
    rows = []
    for v in data["verdicts"]:
        marks = []
        for c, b in conds:
            o = v["outcomes"].get(f"{c}/{b}", {"holds": None, "values": "not run"})
            mark = "✔" if o["holds"] else ("✘" if o["holds"] is False else "?")
            marks.append(_details(mark, o["values"]))
        rows.append([v["id"], v["text"], f"{v['metric']}; rule: {v['rule']}", *marks, f"**{v['verdict']}**",
                     _deciding_cell(v)])
    lines += markdown_table(["claim", "paper says", "metric and rule", *(f"{c}, {b}" for c, b in conds), "verdict",
                     "deciding quantity (nominal, analytic)"], rows) + [""]
    lines += _why(data)

    lines += ["## Parameters", "", "Stated by the paper:", ""]
    lines += markdown_table(["parameter", "paper", "here"], PAPER_STATED) + ["", "Left open by the paper, chosen here "
                                                                      "(equations note, section 3):", ""]
    lines += markdown_table(["parameter", "paper", "chosen"], CHOSEN) + [""]

    lines += ["## Runs", "", "Every run's log is an MCAP file (open it in Foxglove with `docs/foxglove_layout.json`; "
              "`harness replay LOG --verify` re-runs it).", ""]
    rows = []
    for r in data["runs"]:
        s, m = r["spec"], r["metrics"] or {}
        c = m.get("constraint", {})
        rows.append([s["key"], s["case"], s["backend"], r["status"] + (f" ({r['message']})" if r["message"] else ""),
                     _fmt(m.get("max_abs_error")), _fmt(m.get("final_abs_error")), _fmt(c.get("violations")),
                     _fmt(c.get("min_margin")), _fmt(m.get("settling_time")), _fmt(m.get("peak_abs_u")),
                     _fmt(m.get("control_energy")), _fmt(m.get("total_variation_u")), _fmt(r.get("wall"), 2),
                     f"`{Path(r['log']).name}`" if r["log"] else "—"])
    lines += markdown_table(["run", "case", "backend", "status", "max |e|", "final |e|", "ρ violations", "min margin ρ−|e|",
                     "settling [s]", "peak |u|", "∫‖u‖² dt", "TV(u)", "wall [s]", "log"], rows) + [""]

    lines += ["## Largest stable control period", "",
              "Engine timestep = control period = h (Euler), controller states advanced by forward Euler over each "
              "period, whole horizon without divergence or boundary; log-space bisection to 10 % between the "
              "scenario's own timestep and 1e-2 s (equations note, section 5).", ""]
    rows = []
    for p in data["periods"]:
        if p.get("error"):
            rows.append([p["scenario"], "—", "—", "—", p["error"]])
        else:
            rows.append([p["scenario"], _fmt(p["max_stable_period"]), _fmt(p["min_unstable_period"]),
                         _fmt(p["duration"]), p.get("note") or f"{p['probes']} probes"])
    lines += markdown_table(["scenario", "largest stable h [s]", "smallest unstable h [s]", "horizon [s]", "note"], rows) + [""]

    lines += ["## Engine accuracy (open loop, `harness validate`)", "",
              "Max |q error| at the 10 ms hold boundaries over 1 s against DOP853 (rtol 1e-12) on the same held "
              "multisine input; order = log-log slope over the points above 100× the reference's error.", ""]
    for model, acc in (data["accuracy"] or {}).items():
        integs = list(acc["errors"])
        rows = []
        for k, dt in enumerate(acc["ladder"]):
            rows.append([f"{dt:g}"] + [_fmt(acc["errors"][i][k]["qpos_error"]) for i in integs])
        rows.append(["order"] + [_fmt(acc["orders"][i]["order"]) for i in integs])
        lines += [f"**{model}** (reference error estimate {acc['reference_error']:.1e})", ""]
        lines += markdown_table(["dt [s]"] + integs, rows) + [""]
        lines += [f"- {n}" for n in acc.get("notes", [])] + ([""] if acc.get("notes") else [])
        if acc["energy_drift"]:
            lines += ["Energy drift of the unforced, undamped arm (dt = 1 ms, 10 s, max |ΔE| / max kinetic energy): "
                      + ", ".join(f"{i} {d['relative']:.2g}" for i, d in acc["energy_drift"].items()), ""]

    lines += ["## Analytic against engine in closed loop", "",
              "Max |Δe| on the common 1 kHz log grid: engine-ode − analytic isolates the engine's dynamics "
              "(same solver); engine − analytic adds sampling and integration.", ""]
    rows = [[a["key"], a["case"], _fmt(a.get("engine-ode", {}).get("max_abs_e_diff")),
             _fmt(a.get("engine", {}).get("max_abs_e_diff")),
             _fmt(a.get("engine", {}).get("samples"))] for a in data["agreement"]]
    lines += markdown_table(["run", "case", "engine-ode vs analytic", "engine vs analytic", "samples"], rows) + [""]

    lines += ["## Deviations found in the paper's equations", ""] + [f"- {d}" for d in DEVIATIONS] + [""]
    lines += ["Effect, measured (arm, T_f = 1 s, analytic backend): corrected law against the printed one.", ""]
    by = _runs_by(data)
    rows = []
    for case in ("nominal", "disturbed"):
        for key, name in (("dev-corrected", "corrected"), ("dev-as_printed", "as printed")):
            r = by.get((key, case, "analytic"))
            if r and r["metrics"]:
                m = r["metrics"]
                rows.append([case, name, r["status"], _fmt(m["max_abs_error"]), _fmt(m["final_abs_error"]),
                             _fmt(m["constraint"]["violations"]), _fmt(m["peak_abs_u"]), _fmt(m["control_energy"])])
    lines += markdown_table(["case", "variant", "status", "max |e|", "final |e|", "ρ violations", "peak |u|", "∫‖u‖² dt"],
                    rows) + [""]
    lines += ["## Figures", ""]
    for f in data["figures"]:
        lines += [f"![{f['figure']}]({f['file']})", "", f"*{f['caption']}*", ""]
    return "\n".join(lines) + "\n"


def write(data: dict, out_dir: Path) -> None:
    md = markdown(data)
    (out_dir / "report.md").write_text(md)
    (out_dir / "report.html").write_text(to_html(md))


STYLE = ("body{font-family:sans-serif;max-width:1400px;margin:auto;font-size:14px;padding:0 12px}"
         "table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 6px;"
         "vertical-align:top;font-size:12px}th{background:#eee}img{max-width:100%}"
         "details summary{cursor:pointer}details[open] summary{font-weight:bold}")


def to_html(md: str) -> str:
    """The report's Markdown as an HTML page; figures stay files beside it, referenced relatively.

    ``markdown-it-py`` (CommonMark with GitHub's tables): what GitHub shows for report.md and
    what the browser shows for report.html come from the same grammar, escapes included.
    """
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark", {"html": True}).enable("table").render(md)
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>Reproduction report</title>"
            f"<style>{STYLE}</style></head><body>{body}</body></html>\n")
