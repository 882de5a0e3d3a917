"""Command-line interface: ``harness <command>`` (also ``python -m harness``).

Exit codes: 0 success, 1 a check failed or a run diverged, 2 bad input, 130 interrupted.
Bad input is reported in one line on stderr, never as a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from harness.errors import HarnessError, InputError


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors in one line (exit 2), without the usage block."""

    def error(self, message):
        self.exit(2, f"harness: error: {message} (see '{self.prog} --help')\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="harness", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    v = sub.add_parser("validate", help="cross-check analytic dynamics against MuJoCo",
                       description="Compare each model's analytic M, C, G and passive forces with "
                                   "MuJoCo at random states, check the structural identities, and "
                                   "measure the engine's integration accuracy.")
    v.add_argument("--model", default="all", help="two_link_arm, mass_on_car or all (default: all)")
    v.add_argument("--samples", type=_positive_int, default=1000, metavar="N",
                   help="random states per model (default: 1000)")
    v.add_argument("--seed", type=_int, default=0, metavar="S", help="random seed (default: 0)")
    v.add_argument("--mjcf", metavar="PATH", help="validate this MJCF against the named analytic model")
    v.add_argument("--no-accuracy", action="store_true", help="skip the integrator accuracy study")
    v.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    v.set_defaults(func=cmd_validate)
    return parser


def cmd_validate(args) -> int:
    import models
    from harness.plant import load_plant
    from harness.validate import validate_plant

    names = models.NAMES if args.model == "all" else (args.model,)
    if args.model != "all":
        models.get(args.model)  # unknown name -> InputError
    if args.mjcf and args.model == "all":
        raise InputError("--mjcf needs --model two_link_arm or --model mass_on_car")
    reports = []
    for name in names:
        plant = load_plant(name, mjcf_path=args.mjcf)
        reports.append(validate_plant(plant, args.samples, args.seed, with_accuracy=not args.no_accuracy))
    passed = all(r.passed for r in reports)
    if args.json:
        out = {"passed": passed, "samples": args.samples, "seed": args.seed,
               "versions": _versions(), "models": {r.plant.name: r.to_json() for r in reports}}
        print(json.dumps(out, indent=2, default=_json_default))
    else:
        for r in reports:
            print(_format_report(r))
        print("ALL CHECKS PASSED" if passed else "SOME CHECKS FAILED")
    return 0 if passed else 1


def _versions() -> dict:
    import platform

    import mujoco
    import numpy
    import scipy

    from harness import __version__

    return {"harness": __version__, "mujoco": mujoco.__version__, "numpy": numpy.__version__,
            "scipy": scipy.__version__, "python": platform.python_version()}


def _json_default(obj):
    import numpy as np

    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return f"{x:.2e}"


def _format_report(r) -> str:
    lines = [f"{r.plant.name}: {r.plant.source}"]
    params = ", ".join(f"{k}={v:.6g}" for k, v in vars(r.plant.params).items())
    lines.append(f"  analytic parameters read from the model: {params}")
    lines.append(f"  {'check':<17} {'max abs':>9} {'max rel':>9} {'tol':>8}  {'result':<6}  negative control")
    for c in r.checks:
        ctl = c.control
        verdict = "fails, as required" if ctl.failed else "PASSES: check cannot detect it"
        lines.append(f"  {c.name:<17} {_fmt(c.max_abs_error):>9} {_fmt(c.max_rel_error):>9} "
                     f"{c.tolerance:>8.0e}  {'pass' if c.passed else 'FAIL':<6}  "
                     f"{ctl.description}: rel {_fmt(ctl.max_rel_error)} ({verdict})")
    a = r.accuracy
    if a is not None:
        integs = list(a.errors)
        lines.append(f"  engine accuracy: max |q error| at {a.hold * 1e3:g} ms hold boundaries over "
                     f"{a.duration:g} s vs DOP853 (rtol 1e-12, est. error {a.reference_error:.1e})")
        lines.append("    " + f"{'dt [s]':>8}" + "".join(f"{i:>14}" for i in integs))
        for k, dt in enumerate(a.ladder):
            lines.append("    " + f"{dt:>8.0e}" + "".join(f"{_fmt(a.errors[i][k]['qpos_error']):>14}" for i in integs))
        orders = "".join(f"{(_fmt2(a.orders[i]['order'])):>14}" for i in integs)
        lines.append("    " + f"{'order':>8}" + orders)
        if a.energy_drift:
            drift = ", ".join(f"{i} {d['relative']:.1e}" for i, d in a.energy_drift.items())
            lines.append(f"  energy drift, unforced undamped, dt=1e-3 s over 10 s (max |ΔE| / max kinetic): {drift}")
    return "\n".join(lines)


def _fmt2(x):
    return "-" if x is None else f"{x:.2f}"


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except HarnessError as exc:
        print(f"harness: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("harness: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
