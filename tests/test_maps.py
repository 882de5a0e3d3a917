"""Condition maps: cells apply the claim's own rule, the sentence names exactly the held cells.

The sentence is checked by reading it back: ``_read_back`` parses what ``maps.describe``
writes into a set of cells, which must be the held cells, for hand-made and random grids.
A small real map (2 × 2, 0.1 s runs) is run on both backends and its verdicts recomputed from
the MCAP logs alone; the same claim with its rule negated gives the complementary map.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from el_harness.reproduce import claims, maps

X = maps.Axis("epsilon", "ε", full=(0.001, 0.002, 0.01, 0.02, 0.1), quick=(0.002, 0.01, 0.1), paper=(0.002,), log=True)
Y = maps.Axis("e0", "|e(0)|", full=(0.0, 0.1, 0.3, 0.5, 0.9), quick=(0.0, 0.5, 0.9), paper=(0.0,), unit="rad")
CMAP = maps.ConditionMap(X, Y, "test", lambda x, y: ({}, ()), (1.0, 1.0))


def grid_of(held_fn, xs, ys, stopped=()):
    return [[{"state": maps.STOPPED, "stopped": "p: diverged"} if (ix, iy) in stopped else
              {"state": maps.HELD if held_fn(ix, iy) else maps.FAILED, "stopped": ""}
              for ix in range(len(xs))] for iy in range(len(ys))]


def _span_cells(text: str, axis: maps.Axis, values) -> set[int]:
    """Indices of ``values`` a span of ``maps.describe``'s sentence names (its wording, read back)."""
    text = text.strip()
    num = lambda t: float(t.replace(axis.unit, "").strip())  # noqa: E731
    idx = range(len(values))
    if text == f"every {axis.label}":
        return set(idx)
    if m := re.fullmatch(re.escape(axis.label) + r" ∈ \{(.*)\}", text):
        wanted = {num(t) for t in m.group(1).split(", ")}
        return {i for i in idx if values[i] in wanted}
    if m := re.fullmatch(re.escape(axis.label) + r" = (.*)", text):
        return {i for i in idx if values[i] == num(m.group(1))}
    if m := re.fullmatch(re.escape(axis.label) + r" ≤ (.*)", text):
        return {i for i in idx if values[i] <= num(m.group(1))}
    if m := re.fullmatch(re.escape(axis.label) + r" ≥ (.*)", text):
        return {i for i in idx if values[i] >= num(m.group(1))}
    if m := re.fullmatch(r"(.*) ≤ " + re.escape(axis.label) + r" ≤ (.*)", text):
        return {i for i in idx if num(m.group(1)) <= values[i] <= num(m.group(2))}
    raise AssertionError(f"span not understood: {text!r}")


def _read_back(sentence: str, cmap, quick) -> set[tuple[int, int]]:
    """The held cells a (dense-grid) sentence of ``maps.describe`` states."""
    xs, ys = cmap.x.values(quick), cmap.y.values(quick)
    body = sentence.split(";")[0].rstrip(".")
    if body.startswith("held in all"):
        return {(ix, iy) for ix in range(len(xs)) for iy in range(len(ys))}
    if body.startswith("did not hold") or body.startswith("no cell"):
        return set()
    clauses = re.split(r", and |, (?=for )", body.split(": ", 1)[1])
    held = set()
    for c in clauses:
        assert c.startswith("for "), c
        c = c[4:]
        for outer, ov, inner, iv, swap in ((cmap.x, xs, cmap.y, ys, False), (cmap.y, ys, cmap.x, xs, True)):
            if c.endswith(f" at every {inner.label}"):
                try:
                    lines = _span_cells(c[: -len(f" at every {inner.label}")], outer, ov)
                except AssertionError:
                    continue
                held |= {((i, o) if swap else (o, i)) for o in lines for i in range(len(iv))}
                break
            if f" when {outer.label} = " in c:
                span, at = c.split(f" when {outer.label} = ")
                try:
                    inner_idx = _span_cells(span, inner, iv)
                except AssertionError:
                    continue
                o = ov.index(float(at.replace(outer.unit, "").strip()))
                held |= {((i, o) if swap else (o, i)) for i in inner_idx}
                break
        else:
            raise AssertionError(f"clause not understood: {c!r}")
    return held


def test_the_issues_example_reads_as_written():
    xs, ys = X.full, Y.full
    g = grid_of(lambda ix, iy: xs[ix] >= 0.02 or (xs[ix] == 0.01 and ys[iy] >= 0.3), xs, ys)
    s = maps.describe(CMAP, g, quick=False)
    print(s)
    assert s == "held in 13 of 25 cells: for ε ≥ 0.02 at every |e(0)|, and for |e(0)| ≥ 0.3 rad when ε = 0.01."


def test_stopped_cells_are_counted_apart_and_never_held():
    xs, ys = X.quick, Y.quick
    g = grid_of(lambda ix, iy: ix == 2, xs, ys, stopped={(0, 0)})
    s = maps.describe(CMAP, g, quick=True)
    print(s)
    assert s.startswith("held in 3 of 8 cells") and "1 cell stopped (diverged), not judged" in s
    assert _read_back(s, CMAP, True) == {(2, 0), (2, 1), (2, 2)}


def test_a_sparse_map_names_its_cells_and_no_region():
    xs, ys = X.quick, Y.quick
    g = [[None] * 3 for _ in ys]
    for ix, iy, state in ((0, 0, maps.HELD), (2, 0, maps.FAILED), (0, 2, maps.FAILED), (2, 2, maps.HELD)):
        g[iy][ix] = {"state": state, "stopped": ""}
    s = maps.describe(CMAP, g, quick=True)
    assert s == "held in 2 of the 4 cells run: at ε = 0.002, |e(0)| = 0 rad; ε = 0.1, |e(0)| = 0.9 rad."


@settings(max_examples=300, deadline=None)
@given(st.integers(2, 5), st.integers(2, 5), st.data())
def test_the_sentence_names_exactly_the_held_cells(nx, ny, data):
    """Read back, the sentence gives the held set: no cell added or lost, no boundary off the grid."""
    xa = dataclasses.replace(X, full=X.full[:nx])
    ya = dataclasses.replace(Y, full=Y.full[:ny])
    cmap = dataclasses.replace(CMAP, x=xa, y=ya)
    held = data.draw(st.lists(st.booleans(), min_size=nx * ny, max_size=nx * ny))
    g = grid_of(lambda ix, iy: held[iy * nx + ix], xa.full, ya.full)
    s = maps.describe(cmap, g, quick=False)
    want = {(ix, iy) for iy in range(ny) for ix in range(nx) if held[iy * nx + ix]}
    assert _read_back(s, cmap, False) == want, s
    assert f"{len(want)} of {nx * ny}" in s or len(want) in (0, nx * ny)
    grid_numbers = {f"{v:g}" for v in xa.full + ya.full}
    for number in re.findall(r"(?<![\w.])(\d+(?:\.\d+)?(?:e-?\d+)?)(?= rad|[,.;}]| at| when|$)", s.split(": ", 1)[-1]):
        assert number in grid_numbers, (number, s)


def _fake_claim(rule):
    return claims.Claim("T", "Part 0", "test", "m", "r", rule)


def test_a_negated_rule_gives_the_complementary_map():
    cmap = maps.ConditionMap(X, Y, "test", lambda x, y: ({"a": maps.MapRun("s", (f"x={x}", f"y={y}"))}, ()), (1, 1))
    results = {}
    for c in cmap.cells(True):
        run = c.runs["a"]
        results[run] = {"status": "diverged" if (c.ix, c.iy) == (1, 1) else "completed", "message": "",
                        "metrics": {"v": c.x * (1 + c.y)}}
    rule = lambda get, tfs: (get("a")["v"] > 0.009, "")  # noqa: E731
    flipped = lambda get, tfs: (not rule(get, tfs)[0], "")  # noqa: E731
    a = maps.states(maps.evaluate(_fake_claim(rule), cmap, True, {"engine": results.get})["engine"])
    b = maps.states(maps.evaluate(_fake_claim(flipped), cmap, True, {"engine": results.get})["engine"])
    comp = {maps.HELD: maps.FAILED, maps.FAILED: maps.HELD, maps.STOPPED: maps.STOPPED}
    assert {maps.HELD, maps.FAILED} <= {s for row in a for s in row}  # the map can fail
    assert b == [[comp[s] for s in row] for row in a]
    assert a[1][1] == maps.STOPPED


def test_a_boundary_stop_fails_a_constraint_claim():
    cmap = maps.ConditionMap(X, Y, "test", lambda x, y: ({"a": maps.MapRun("s", (f"x={x}",))}, ()), (1, 1))
    lookup = lambda run: {"status": "boundary", "message": "", "metrics": {}}  # noqa: E731
    rule = lambda get, tfs: (True, "")  # noqa: E731
    plain = maps.states(maps.evaluate(_fake_claim(rule), cmap, True, {"engine": lookup})["engine"])
    strict = maps.states(maps.evaluate(dataclasses.replace(_fake_claim(rule), fails_on=("boundary",)), cmap, True,
                                       {"engine": lookup})["engine"])
    assert {s for row in plain for s in row} == {maps.STOPPED}
    assert {s for row in strict for s in row} == {maps.FAILED}


@pytest.mark.parametrize("claim", claims.CLAIMS, ids=lambda c: c.id)
@pytest.mark.parametrize("quick", [True, False], ids=["quick", "full"])
def test_every_registered_map_resolves(claim, quick):
    """Every cell's runs load as scenarios (the registry holds no override a run would reject),
    the grids have the sizes the issue asks for and the paper's point lies on them."""
    from el_harness.sim import scenario

    cmap = claim.condition_map
    assert cmap is not None and claim.deciding is not None
    n = 3 if quick else 5
    assert len(cmap.x.values(quick)) >= n and len(cmap.y.values(quick)) >= n
    cells = cmap.cells(quick)
    assert any(c.paper for c in cells), "the paper's point is not on the grid"
    horizon = cmap.horizon_of(quick)
    seen = set()
    for c in cells:
        assert max(c.tfs, default=0) <= horizon  # the horizon covers every T_f the cell compares
        for run in c.runs.values():
            if run not in seen:
                seen.add(run)
                sc = scenario.load(run.scenario, list(run.overrides), horizon)
                tf = getattr(sc.law_params, "Tf", 0.0)
                assert sc.duration >= tf and sc.duration > claims.TRANSIENT


# ---------------------------------------------------------------- a small real map


def _tiny(claim_id):
    """The claim with a 2 × 2 map of its own axes and 0.1 s runs (the 50 ms window inside)."""
    c = next(c for c in claims.CLAIMS if c.id == claim_id)
    m = c.condition_map
    x = dataclasses.replace(m.x, quick=(m.x.paper[0], m.x.full[-1]))
    y = dataclasses.replace(m.y, quick=(m.y.paper[0], m.y.full[-1]))
    return dataclasses.replace(c, condition_map=dataclasses.replace(m, x=x, y=y, horizon=(0.1, 0.1)))


@pytest.fixture(scope="module")
def tiny_map(tmp_path_factory):
    """P2-energy-late's map, 2 × 2, both backends, run in this process (no pool); the engine's
    runs batched, the path ``harness reproduce`` leaves off by default (``plan.BATCH_MAP_RUNS``)."""
    from el_harness.reproduce import plan

    claim = _tiny("P2-energy-late")
    cfg = {**plan.QUICK, "duration": 0.1}
    mp = plan.MapPlan([claim], True, cfg, [])
    log_dir = tmp_path_factory.mktemp("maps")
    for fn, arg, _ in mp.jobs(2, batched=True):
        mp.add(fn(arg, str(log_dir)))
    return claim, mp, plan.map_json(claim, True, mp)


def _late_energy(log) -> float:
    """∫‖u‖² dt from claims.TRANSIENT on, from the log's /control channel (left sums on its grid)."""
    c = log.channels["/control"]
    t, u = c["t"], c["u"]
    dt = np.diff(t, append=t[-1])
    return float((((u ** 2).sum(axis=1)) * dt)[t >= claims.TRANSIENT].sum())


def test_tiny_map_verdicts_recomputed_from_the_logs(tiny_map):
    from el_harness.log import read_log

    claim, mp, m = tiny_map
    cmap = claim.condition_map
    h = cmap.horizon_of(True)
    n_checked = 0
    for backend, grid in m["grids"].items():
        find = mp.lookup(backend, h)
        for c in cmap.cells(True):
            cell = grid[c.iy][c.ix]
            if cell["state"] is None:
                continue
            res = {name: find(run) for name, run in c.runs.items()}
            logs = {name: read_log(r["log"], channels=["/control"]) for name, r in res.items()}
            statuses = {name: log.metadata["run"]["status"] for name, log in logs.items()}
            if any(s != "completed" for s in statuses.values()):
                # ε = 0.002 with p1 = 10 diverges in the sampled loop within steps: not judged
                assert cell["state"] == maps.STOPPED, (statuses, cell)
                n_checked += 1
                continue
            e = {name: _late_energy(log) for name, log in logs.items()}
            held = all(e["p2-nfctsm"] < e[o] for o in ("p2-blr2018", "p2-bir2021"))
            print(backend, (c.x, c.y), {k: f"{v:.6g}" for k, v in e.items()}, cell["state"])
            assert cell["state"] == (maps.HELD if held else maps.FAILED)
            # the deciding quantity of the cell, from the logs as well
            ratio = e["p2-nfctsm"] / min(e["p2-blr2018"], e["p2-bir2021"])
            assert cell["deciding"] == pytest.approx(ratio, rel=1e-12)
            n_checked += 1
    assert n_checked == 4 + 4  # every engine cell; on the reference the 4 corners (the paper's among them)
    assert m["sentences"]["engine"] and m["sentences"]["analytic"]


def test_tiny_map_with_the_rule_negated_is_the_complement(tiny_map):
    from el_harness.reproduce import plan

    claim, mp, m = tiny_map
    flipped = dataclasses.replace(claim, test=lambda get, tfs: (not claim.test(get, tfs)[0], "negated"))
    mf = plan.map_json(flipped, True, mp)
    comp = {maps.HELD: maps.FAILED, maps.FAILED: maps.HELD, maps.STOPPED: maps.STOPPED, None: None}
    for backend in m["grids"]:
        a, b = maps.states(m["grids"][backend]), maps.states(mf["grids"][backend])
        assert b == [[comp[s] for s in row] for row in a]


def test_the_parents_preparation_gives_the_map_plan_it_would_make():
    """``plan.prepare_parent`` (run while the pool starts) resolves the first phase's runs a map
    may reuse; a ``MapPlan`` given its memo is the one made without it, and makes no scenario
    load for those runs again."""
    from el_harness.reproduce import plan
    from el_harness.sim import scenario

    cfg = plan.QUICK
    specs = plan.plan(True)
    first = [{"spec": dataclasses.asdict(s), "metrics": {}} for s in specs]
    todo = [c for c in claims.CLAIMS if c.condition_map is not None]
    memo = plan.prepare_parent(specs, cfg)
    reusable = {(s.scenario, s.overrides) for s in specs if s.backend in plan.MAP_BACKENDS and s.case == "nominal"}
    assert len(memo) == len(reusable) > 0
    loads = []
    real = scenario.load

    def counting(name, *args, **kw):
        loads.append(name)
        return real(name, *args, **kw)

    try:
        scenario.load = counting
        with_memo = plan.MapPlan(todo, True, cfg, first, memo)
        n_with = len(loads)
        loads.clear()
        without = plan.MapPlan(todo, True, cfg, first)
    finally:
        scenario.load = real
    assert with_memo.first.keys() == without.first.keys() and with_memo.first
    assert with_memo.where == without.where
    assert with_memo.items == without.items
    assert len(loads) - n_with == len(reusable)  # exactly the prepared loads were saved
    # A scenario that does not load is its run's error to report (a row), not the preparation's.
    broken = dataclasses.replace(specs[0], scenario="no-such-scenario", backend="engine", case="nominal")
    assert plan.prepare_parent([broken, *specs], cfg) == plan.prepare_parent(specs, cfg)


def test_a_map_is_complete_once_every_run_its_cells_read_is_in():
    """``harness reproduce`` draws a map's figure as soon as ``MapPlan.complete`` says its runs
    are in: complete must mean that every run the map's cells look up (every cell on the engine,
    the reference cells on the reference) is found, and not wait for other maps' runs."""
    from el_harness.reproduce import plan

    todo = [c for c in claims.CLAIMS if c.condition_map is not None]
    mp = plan.MapPlan(todo, True, plan.QUICK, [])

    def found(claim) -> bool:
        cmap = claim.condition_map
        h = cmap.horizon_of(True)
        return all(mp.lookup(b, h)(run) is not None
                   for b in plan.MAP_BACKENDS
                   for c in (cmap.cells(True) if b == "engine" else cmap.reference_cells(True))
                   for run in c.runs.values())

    assert not any(mp.complete(c.id) or found(c) for c in todo)
    first = todo[0]
    key = {ident: item.key for ident, item in mp.items.items()}
    mp.add([{"key": key[i]} for i in mp.needs[first.id]])
    states = {c.id: (mp.complete(c.id), found(c)) for c in todo}
    assert states[first.id] == (True, True)
    assert all(done == ok for done, ok in states.values()), states
    assert any(not done for done, _ in states.values())  # some maps read other runs: they still wait
    mp.add([{"key": k} for k in key.values()])
    assert all(mp.complete(c.id) and found(c) for c in todo)
