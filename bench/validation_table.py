"""MuJoCo against Pinocchio on every dm_control suite model: prints docs/validation.md's table.

    .venv/bin/python bench/validation_table.py [--samples N] [--seed S]

One row per ``dm_control/suite/*.xml`` (from the installed dm_control package): nv, the joint
kinds, the largest relative error of M, of the bias forces and of q̈ (forward dynamics, raw
|Δq̈|/|q̈|; the check itself scales it by cond(M)), the verdict of ``harness validate --mjcf``
for that file (the same function, ``el_harness.validate.validate_mjcf``), and what was not
compared and why, or why the model could not be validated. Ends with the timing of the
humanoid over the same number of states.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import pathlib
import platform
import sys
import time
import warnings

import dm_control
import mujoco
import numpy as np

from el_harness.errors import HarnessError
from el_harness.validate import checks, refcheck, validate_mjcf


def _short(note: str) -> str:
    for key, short in (("excluded: qfrc_fluid", None), ("inputs, not compared", None)):
        if note.startswith(key):
            return short
    if checks.ZERO_NOTE in note:  # the rule for a quantity zero on both sides: its gist
        return note.split(" (")[0] + ": compared exactly, absolute control"
    return note


def _excluded(model: mujoco.MjModel, report) -> str:
    parts = []
    fluid = model.opt.density > 0 or model.opt.viscosity > 0
    grav = bool(np.any(model.body_gravcomp != 0))
    parts.append("fluid forces (present)" if fluid else "")
    parts.append("gravcomp (present)" if grav else "")
    parts += [n for n in (_short(x) for x in report.notes) if n]
    return "; ".join(p for p in parts if p) or "—"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    suite = pathlib.Path(dm_control.__file__).parent / "suite"
    files = sorted(suite.glob("*.xml"))
    import pinocchio

    print(f"{datetime.date.today().isoformat()}, `.venv/bin/python bench/validation_table.py"
          f"{'' if args.samples == 1000 else f' --samples {args.samples}'}`: {args.samples} states per "
          f"model, seed {args.seed}; MuJoCo {mujoco.__version__}, Pinocchio {pinocchio.__version__}, "
          f"dm_control {importlib.metadata.version('dm-control')}, Python {platform.python_version()}\n")
    print("| model | nv | joints | max rel M | max rel bias | max rel q̈ (cond M) | verdict | not compared / why |")
    print("|---|---|---|---|---|---|---|---|")
    worst = 0
    for f in files:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model = mujoco.MjModel.from_xml_path(str(f))
        except Exception as exc:  # a suite file that needs dm_control's Python to be assembled
            print(f"| {f.stem} | – | – | – | – | – | not loaded | {' '.join(str(exc).split())[:120]} |")
            continue
        J = mujoco.mjtJoint
        kinds = {int(J.mjJNT_FREE): "free", int(J.mjJNT_BALL): "ball", int(J.mjJNT_SLIDE): "slide",
                 int(J.mjJNT_HINGE): "hinge"}
        counts = {}
        for t in model.jnt_type:
            counts[kinds[int(t)]] = counts.get(kinds[int(t)], 0) + 1
        joints = ", ".join(f"{v} {k}" for k, v in counts.items()) or "none"
        t0 = time.perf_counter()
        try:
            r = validate_mjcf(str(f), args.samples, args.seed)
        except HarnessError as exc:
            print(f"| {f.stem} | {model.nv} | {joints} | – | – | – | exit {exc.exit_code} | {exc} |")
            # exit 2 is right only for a model without degrees of freedom (lqr.xml as shipped)
            worst = max(worst, 1 if exc.exit_code == 1 or model.nv > 0 else 0)
            continue
        checks = {c.name: c for c in r.pairs[refcheck.PAIR_ENGINE]}

        def rel(name, key="max_rel_error"):
            c = checks.get(name)
            if c is None:
                return "not compared"
            return f"{getattr(c, key) if key == 'max_rel_error' else c.extra[key]:.1e}"

        fwd = checks.get("forward_dynamics")
        qacc = (f"{fwd.extra['max_rel_qacc_error']:.1e} ({fwd.extra['max_cond_M']:.0e})"
                if fwd else "not compared")
        verdict = "pass" if r.passed else "FAIL " + ", ".join(r.failed())
        worst = max(worst, 0 if r.passed else 1)
        print(f"| {f.stem} | {model.nv} | {joints} | {rel('mass_matrix')} | {rel('bias')} | {qacc} | "
              f"{verdict} ({time.perf_counter() - t0:.1f} s) | {_excluded(model, r)} |")
    # The speed target: every check but the accuracy study, 1000 states of the humanoid, warm.
    path = str(suite / "humanoid.xml")
    validate_mjcf(path, 50, args.seed)  # warm: imports, first calls
    best = min(_timed(path, 1000, args.seed) for _ in range(3))
    print(f"\nhumanoid (nv 27), 1000 states, every check, warm: {best:.2f} s (best of 3; "
          f"`harness validate --mjcf {pathlib.Path(path).relative_to(suite.parent.parent)}` runs the same)")
    return worst


def _timed(path, n, seed) -> float:
    t0 = time.perf_counter()
    validate_mjcf(path, n, seed)
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
