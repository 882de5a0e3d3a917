"""Condition maps: where a claim holds over two choices the paper leaves open (issue #18).

A map is fixed in the claims registry (``claims.py``), with its claim, before any run: two
axes (grid values for the full and for the quick reproduction, the paper's values marked),
the horizon of its runs, and per cell the runs the claim's own test reads (by the names the
test uses, each a scenario and ``--set`` overrides) and the T_f values it compares.

``harness reproduce`` runs the map of every claim that did not hold or held only under a
condition, nominal case only: every cell on the engine (batched, ``batch_backend.run_batch``)
and the corners and the paper's cells on the continuous-time reference (``analytic``). A
cell's verdict is the claim's own rule applied to that cell's runs (``evaluate_cell``); a cell
with a run that did not complete is ``stopped`` and not judged, unless the claim names that
stop as failing it (a constraint claim and a run stopped at the band's boundary).
``describe`` states the region where the claim held by the grid values at its edges, never
finer than the grid.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

from el_harness.status import Status

HELD, FAILED, STOPPED = "held", "did not hold", "stopped"
"""A cell's state (``None``: not run on that backend)."""


@dataclasses.dataclass(frozen=True)
class Axis:
    """One parameter of a map."""

    key: str
    label: str
    """As the report writes it: ``"ε"``, ``"|e(0)|/ρ(0)"``."""
    full: tuple
    """Grid values of the full reproduction (ascending)."""
    quick: tuple
    """Grid values of ``--quick`` (ascending)."""
    paper: tuple
    """The paper's values on this axis (or the harness's stated choice where the paper gives
    none); the cells at the paper's values on both axes are the paper's point."""
    unit: str = ""
    log: bool = False
    note: str = ""
    """What a cell at a value means, where it is not plain (``"each T_f against the next grid value"``)."""

    def values(self, quick: bool) -> tuple:
        return self.quick if quick else self.full

    def text(self, v) -> str:
        return f"{v:g} {self.unit}" if self.unit else f"{v:g}"


@dataclasses.dataclass(frozen=True)
class MapRun:
    """A run a cell reads: a registered scenario with overrides (the map's horizon applies)."""

    scenario: str
    overrides: tuple = ()


@dataclasses.dataclass(frozen=True)
class ConditionMap:
    x: Axis
    y: Axis
    why: str
    """Why these two parameters: what the claim's deciding quantity points to."""
    cell: Callable[[float, float], tuple[dict, tuple]]
    """(x, y) -> (the claim test's run names -> ``MapRun``, the T_f values the test compares)."""
    horizon: tuple[float, float]
    """Horizon of the map's runs [s], (full, quick): it covers every T_f of the map and the claim's window."""

    def horizon_of(self, quick: bool) -> float:
        return self.horizon[1] if quick else self.horizon[0]

    def cells(self, quick: bool) -> list[Cell]:
        xs, ys = self.x.values(quick), self.y.values(quick)
        out = []
        for iy, y in enumerate(ys):
            for ix, x in enumerate(xs):
                runs, tfs = self.cell(x, y)
                out.append(Cell(ix, iy, x, y, runs, tuple(tfs), x in self.x.paper and y in self.y.paper))
        return out

    def reference_cells(self, quick: bool) -> list[Cell]:
        """The cells the continuous-time reference runs: the four corners and the paper's point."""
        nx, ny = len(self.x.values(quick)), len(self.y.values(quick))
        corners = {(0, 0), (nx - 1, 0), (0, ny - 1), (nx - 1, ny - 1)}
        return [c for c in self.cells(quick) if (c.ix, c.iy) in corners or c.paper]


@dataclasses.dataclass(frozen=True)
class Cell:
    ix: int
    iy: int
    x: float
    y: float
    runs: dict
    tfs: tuple
    paper: bool


def evaluate_cell(claim, cell: Cell, lookup: Callable) -> dict:
    """The claim's rule (and deciding quantity) on one cell's runs.

    Args:
      claim: a ``claims.Claim``.
      lookup: ``MapRun -> {"status", "message", "metrics"}`` or None (not run on this backend).

    Returns:
      ``{"state", "values", "deciding", "deciding_text", "stopped"}``; state None when a run
      of the cell was not run on this backend.
    """
    results = {name: lookup(run) for name, run in cell.runs.items()}
    out = {"state": None, "values": "", "deciding": None, "deciding_text": "", "stopped": ""}
    if any(r is None for r in results.values()):
        return out
    bad = {name: r for name, r in results.items() if r["status"] != Status.COMPLETED}
    if bad:
        stops = ", ".join(sorted({r["status"] for r in bad.values()}))
        out["stopped"] = "; ".join(f"{n}: {r['status']}" + (f" ({r['message']})" if r.get("message") else "")
                                   for n, r in bad.items())
        if all(r["status"] in claim.fails_on for r in bad.values()):
            out["state"], out["values"] = FAILED, f"stopped: {stops}"
        else:
            out["state"] = STOPPED
        return out
    metrics = {name: r["metrics"] for name, r in results.items()}

    def get(name):
        if name not in metrics:
            raise KeyError(name)
        return metrics[name]

    holds, values = claim.test(get, cell.tfs)
    out["state"], out["values"] = (HELD if holds else FAILED), values
    if claim.deciding is not None:
        out["deciding"], out["deciding_text"] = claim.deciding.compute(get, cell.tfs)
    return out


def evaluate(claim, cmap: ConditionMap, quick: bool, lookups: dict) -> dict:
    """Verdict grids per backend: ``{backend: [[cell result] per x] per y]}`` (``lookups``: backend -> lookup)."""
    xs, ys = cmap.x.values(quick), cmap.y.values(quick)
    grids = {}
    for backend, lookup in lookups.items():
        grid = [[None] * len(xs) for _ in ys]
        for c in cmap.cells(quick):
            grid[c.iy][c.ix] = evaluate_cell(claim, c, lookup)
        grids[backend] = grid
    return grids


def states(grid) -> list[list]:
    return [[cell["state"] if cell else None for cell in row] for row in grid]


def _span(axis: Axis, values: tuple, idx: list[int]) -> str:
    """The grid values at indices ``idx`` (ascending) of an axis, by the values at their edges."""
    if len(idx) == len(values):
        return f"every {axis.label}"
    v = [axis.text(values[i]) for i in idx]
    if idx != list(range(idx[0], idx[-1] + 1)):
        return f"{axis.label} ∈ {{{', '.join(v)}}}"
    if len(idx) == 1:
        return f"{axis.label} = {v[0]}"
    if idx[0] == 0:
        return f"{axis.label} ≤ {v[-1]}"
    if idx[-1] == len(values) - 1:
        return f"{axis.label} ≥ {v[0]}"
    return f"{v[0]} ≤ {axis.label} ≤ {v[-1]}"


def _by_lines(outer: Axis, outer_values: tuple, inner: Axis, inner_values: tuple, st: list[list]) -> list[str]:
    """Clauses naming the held cells line by line along ``outer`` (``st[o][i]``): the lines held
    throughout first, as one span, then each partly held line with its span along ``inner``."""
    full, partial = [], []
    for o, line in enumerate(st):
        measured = [i for i, s in enumerate(line) if s in (HELD, FAILED)]
        held = [i for i in measured if line[i] == HELD]
        if not held:
            continue
        if len(held) == len(inner_values):
            full.append(o)
        else:
            partial.append((o, held))
    clauses = []
    if full:
        clauses.append(f"for {_span(outer, outer_values, full)} at every {inner.label}")
    for o, held in partial:
        clauses.append(f"for {_span(inner, inner_values, held)} when {outer.label} = {outer.text(outer_values[o])}")
    return clauses


def describe(cmap: ConditionMap, grid, quick: bool) -> str:
    """One sentence: where the claim held on this grid, by the grid values at the region's edges.

    A fully run grid is described line by line (along x or along y, whichever takes fewer
    clauses); a sparse one (the reference's corners and the paper's point) by naming its held
    cells. Stopped cells are counted apart, never as held or failed.
    """
    xs, ys = cmap.x.values(quick), cmap.y.values(quick)
    st = states(grid)
    flat = [(ix, iy, s) for iy, row in enumerate(st) for ix, s in enumerate(row)]
    measured = [(ix, iy) for ix, iy, s in flat if s in (HELD, FAILED)]
    held = [(ix, iy) for ix, iy, s in flat if s == HELD]
    stopped = [(ix, iy) for ix, iy, s in flat if s == STOPPED]
    total = len(xs) * len(ys)
    sparse = len(measured) + len(stopped) < total
    tail = ""
    if stopped:
        why = sorted({s for ix, iy in stopped for s in _stop_kinds(grid[iy][ix]["stopped"])})
        tail = f"; {len(stopped)} cell{'s' if len(stopped) != 1 else ''} stopped ({', '.join(why)}), not judged"
    if not measured:
        return f"no cell could be judged{tail}."
    n = len(measured)
    noun = "cells run" if sparse else "cells"
    if not held:
        return f"did not hold in any of the {n} {noun}{tail}."
    if len(held) == n:
        return f"held in all {n} {noun}{tail}."
    head = f"held in {len(held)} of the {n} {noun}" if sparse else f"held in {len(held)} of {n} cells"
    if sparse:
        cells = [f"{cmap.x.label} = {cmap.x.text(xs[ix])}, {cmap.y.label} = {cmap.y.text(ys[iy])}" for ix, iy in held]
        return f"{head}: at {'; '.join(cells)}{tail}."
    by_x = _by_lines(cmap.x, xs, cmap.y, ys, [list(col) for col in zip(*st)])
    by_y = _by_lines(cmap.y, ys, cmap.x, xs, st)
    clauses = by_x if len(by_x) <= len(by_y) else by_y
    body = clauses[0] if len(clauses) == 1 else ", ".join(clauses[:-1]) + ", and " + clauses[-1]
    return f"{head}: {body}{tail}."


def _stop_kinds(text: str) -> list[str]:
    """The statuses named in a cell's ``stopped`` text (``"name: status (message); ..."``)."""
    return [part.split(": ", 1)[-1].split(" (")[0] for part in text.split("; ") if part]
