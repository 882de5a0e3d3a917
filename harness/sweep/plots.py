"""Summary figures of a sweep's results table (matplotlib, Agg; PNG).

- ``<metric>.png``: each collected metric against each varied parameter (one panel per
  parameter, one colour per output of a per-output metric; runs that did not complete are
  crosses). The x axis is logarithmic where the parameter is log-spaced, the y axis where
  the metric is positive over more than two decades.
- ``stability_<x>_vs_<y>.png``: with two or more varied parameters, the fraction of runs
  that completed (neither diverged, nor reached the law's boundary, nor failed) at each
  pair of values, aggregated over the other parameters; y is the timestep or control
  period when one of them is varied. Cells are labelled with the dominant outcome.
"""

from __future__ import annotations

import collections
import json
import math
import re
from pathlib import Path

from el_harness.status import Status

STEP_KEYS = ("simulation.timestep", "simulation.control_period")
_MARK = {Status.COMPLETED: "ok", Status.DIVERGED: "D", Status.BOUNDARY: "B", Status.INTERRUPTED: "I", Status.ERROR: "E"}


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _label(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _ident(v) -> str:
    """A value's identity in the table (JSON text: lists and floats compare exactly)."""
    return json.dumps(v)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def figures(spec, rows: list[dict], out: Path) -> list[Path]:
    """Draws the summary figures of ``rows`` (the sweep's table) into ``out``; returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    metric_cols = collections.OrderedDict()
    for name in spec.collect:
        cols = []
        for row in rows:
            for c in row:
                if (c == name or (c.startswith(name + "[") and c.endswith("]"))) and c not in cols:
                    cols.append(c)
        if cols:
            metric_cols[name] = cols
    for name, cols in metric_cols.items():
        fig, axes = plt.subplots(1, len(spec.params), figsize=(4.2 * len(spec.params), 3.4), squeeze=False)
        for ax, param in zip(axes[0], spec.params):
            positions = None if _numeric(param.values) else {_ident(v): i for i, v in enumerate(param.values)}
            ys_all = []
            for k, col in enumerate(cols):
                for ok in (True, False):
                    xs, ys = [], []
                    for row in rows:
                        y = row.get(col)
                        x = row.get(param.key)
                        if y is None or x is None or isinstance(y, (list, dict, str)) or not math.isfinite(y):
                            continue
                        if (row["status"] == Status.COMPLETED) != ok:
                            continue
                        if positions is not None and _ident(x) not in positions:
                            continue
                        xs.append(positions[_ident(x)] if positions is not None else x)
                        ys.append(y)
                    ys_all += ys
                    if xs:
                        ax.scatter(xs, ys, s=14 if ok else 22, marker="o" if ok else "x", color=f"C{k}",
                                   alpha=0.7, label=(col if ok else f"{col} (not completed)"))
            if param.log and positions is None:
                ax.set_xscale("log")
            elif positions is None:
                ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
            pos = [y for y in ys_all if y > 0]
            if pos and len(pos) == len(ys_all) and max(pos) / min(pos) > 100:
                ax.set_yscale("log")
            if positions is not None:
                ax.set_xticks(list(positions.values()), [_label(v) for v in param.values], rotation=45)
            ax.set_xlabel(param.key)
            ax.set_ylabel(name)
            ax.grid(True, alpha=0.3)
        handles, labels = axes[0][0].get_legend_handles_labels()
        if handles:
            axes[0][-1].legend(handles, labels, fontsize=7, loc="best")
        fig.suptitle(f"{spec.name}: {name}", fontsize=10)
        fig.tight_layout()
        path = out / f"{_safe(name)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    for px, py in _pairs(spec):
        paths.append(_stability(plt, spec, rows, px, py, out))
    return paths


def _pairs(spec):
    """(x, y) parameter pairs of the stability maps: each parameter against a varied step size,
    or the first two parameters when no step size is varied."""
    params = list(spec.params)
    if len(params) < 2:
        return []
    steps = [p for p in params if p.key in STEP_KEYS]
    if steps:
        return [(p, s) for s in steps for p in params if p is not s and p.key not in STEP_KEYS]
    return [(params[0], params[1])]


def _stability(plt, spec, rows, px, py, out: Path) -> Path:
    import numpy as np

    xi = {_ident(v): i for i, v in enumerate(px.values)}
    yi = {_ident(v): i for i, v in enumerate(py.values)}
    counts = collections.defaultdict(collections.Counter)
    for row in rows:
        x, y = _ident(row.get(px.key)), _ident(row.get(py.key))
        if x in xi and y in yi:
            counts[(xi[x], yi[y])][row["status"]] += 1
    frac = np.full((len(yi), len(xi)), np.nan)
    for (i, j), c in counts.items():
        frac[j, i] = c[Status.COMPLETED] / sum(c.values())
    fig, ax = plt.subplots(figsize=(max(4.5, 0.55 * len(xi) + 2.5), max(3.5, 0.45 * len(yi) + 2)))
    im = ax.imshow(frac, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for (i, j), c in counts.items():
        if c[Status.COMPLETED] in (0, sum(c.values())):
            text = "+".join(_MARK[s] for s, _ in c.most_common())
        else:
            text = f"{frac[j, i]:.2f}"
        ax.text(i, j, text, ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(xi)), [_label(v) for v in px.values], rotation=45, fontsize=7)
    ax.set_yticks(range(len(yi)), [_label(v) for v in py.values], fontsize=7)
    ax.set_xlabel(px.key)
    ax.set_ylabel(py.key)
    fig.colorbar(im, ax=ax, label="fraction completed")
    ax.set_title(f"{spec.name}: stable runs (ok; D diverged, B boundary, E error)", fontsize=9)
    fig.tight_layout()
    path = out / f"stability_{_safe(px.key)}_vs_{_safe(py.key)}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
