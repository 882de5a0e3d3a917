"""Command-line interface: ``harness <command>`` (also ``python -m harness``).

Exit codes: 0 success; 1 a check failed, or harness run's run diverged or hit a boundary, or a
sweep's run produced no row; 2 bad input; 130 interrupted (SIGINT), 143 terminated (SIGTERM).
Bad input is reported in one line on stderr, never as a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys

from el_harness import signals
from el_harness.progress import Progress
from el_harness.errors import HarnessError, InputError, OutputError
from el_harness.numfmt import json_default, mapping, num, nums
from el_harness.status import Status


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


MAX_SAMPLES = 1_000_000
"""validate holds every state and its results in memory (~0.8 kB per state on the arm,
``/usr/bin/time -f %M harness validate --model two_link_arm --samples 100000 --no-accuracy``):
a million states is under 1 GB; a billion would exhaust any machine before the first check."""


def _samples(text: str) -> int:
    value = _positive_int(text)
    if value > MAX_SAMPLES:
        raise argparse.ArgumentTypeError(f"at most {MAX_SAMPLES} states (they are held in memory), got {value}")
    return value


def _seed(text: str) -> int:
    """A random seed: numpy's generators take integers in [0, 2**128)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if not 0 <= value < 2**128:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2**128), got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="harness", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    v = sub.add_parser("validate", help="cross-check analytic dynamics against MuJoCo",
                       description="Compare each model's analytic M, C, G and passive forces with "
                                   "MuJoCo at random states, check the structural identities, and "
                                   "measure the engine's integration accuracy.")
    v.add_argument("--model", default=None,
                   help="two_link_arm, mass_on_car or all (default: all; with --mjcf: none, the MJCF "
                        "against Pinocchio alone)")
    v.add_argument("--samples", type=_samples, default=1000, metavar="N",
                   help=f"random states per model, at most {MAX_SAMPLES} (default: 1000)")
    v.add_argument("--seed", type=_seed, default=0, metavar="S", help="random seed (default: 0)")
    v.add_argument("--mjcf", metavar="PATH",
                   help="validate this MJCF: against Pinocchio (needs the 'validate' extra), and "
                        "against the analytic model named by --model when given (three-way)")
    v.add_argument("--no-accuracy", action="store_true", help="skip the integrator accuracy study")
    v.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    v.set_defaults(func=cmd_validate)

    cp = sub.add_parser("compile", help="compile the loops scenarios run, ahead of their first run",
                        description="Compile (or load from numba's cache) the compiled loops the given "
                                    "scenarios run on the given backends, so that their first run does not "
                                    "wait for numba. Each (plant, law) pair is compiled once per backend; "
                                    "the README's set-up runs this for the built-in scenarios.")
    cp.add_argument("scenarios", nargs="*", metavar="scenario",
                    help="registered names or TOML files (default: every registered scenario)")
    cp.add_argument("--backend", action="append", dest="backends", metavar="BACKEND",
                    help="engine, engine-ode or analytic; repeatable (default: engine)")
    cp.add_argument("--jobs", type=_positive_int, default=None, help="processes (default: one per CPU)")
    cp.set_defaults(func=cmd_compile)

    ls = sub.add_parser("list", help="list the registered scenarios")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_list)

    r = sub.add_parser("run", help="run a scenario on one backend",
                       description="Run a registered scenario (or a TOML file) closed loop on the engine "
                                   "(mj_step, sampled controller), engine-ode (stiff solver, MuJoCo "
                                   "forward dynamics) or analytic (stiff solver, analytic plant).")
    r.add_argument("scenario", help="registered name (see 'harness list') or FILE.toml")
    r.add_argument("--backend", default="engine", help="engine, engine-ode or analytic (default: engine)")
    r.add_argument("--duration", type=float, metavar="S", help="override simulation.duration [s]")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a scenario key, e.g. --set controller.epsilon=0.01 (repeatable)")
    r.add_argument("--out", metavar="DIR", help="folder for the run's log (default: logs/)")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.add_argument("--show-config", action="store_true", help="print the resolved scenario and exit")
    r.add_argument("--find-max-period", action="store_true",
                   help="bisect the engine's largest stable control period (timestep = period)")
    r.add_argument("--period-bounds", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                   help="bounds for --find-max-period [s] (default: 1e-7 1e-2)")
    r.set_defaults(func=cmd_run)

    rp = sub.add_parser("replay", help="summarise, plot or re-verify a run log",
                        description="Print a log's scenario, status, metrics and channel counts (from the "
                                    "MCAP summary section), draw its figures, write a Foxglove layout for it, or "
                                    "re-run it from its own scenario record and MJCF and compare every logged signal.")
    rp.add_argument("log", help="an .mcap written by harness run")
    rp.add_argument("--plot", metavar="DIR", help="draw the standard figures into DIR")
    rp.add_argument("--verify", action="store_true", help="re-run and compare every logged signal")
    rp.add_argument("--foxglove-layout", metavar="FILE",
                    help="write a Foxglove layout made for this log's channels (errors with ±rho and ±psi where "
                         "present, inputs, controller internals, events) to FILE, a new file")
    rp.add_argument("--force", action="store_true", help="let --foxglove-layout replace an existing regular file")
    rp.add_argument("--json", action="store_true")
    rp.set_defaults(func=cmd_replay)

    rr = sub.add_parser("reproduce", help="re-run the paper's Parts 1-3 and write the report",
                        description="Run the paper's three simulation parts on the analytic, engine-ode and "
                                    "engine backends, log every run, redraw the figures and write report.md and "
                                    "report.html with a verdict per claim.")
    rr.add_argument("--quick", action="store_true", help="2 s horizons, T_f in {0.5, 1}, coarser tolerances")
    rr.add_argument("--out", metavar="DIR", default="logs/reproduce", help="output folder (default: logs/reproduce)")
    rr.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                    help="worker processes (default: min(2, CPUs))")
    rr.add_argument("--json", action="store_true", help="print the report data as JSON")
    rr.set_defaults(func=cmd_reproduce)

    rc = sub.add_parser("recover", help="salvage a truncated or unfinished log into a valid MCAP",
                        description="Salvage every intact record of a truncated, unfinished (.partial) or "
                                    "damaged log into a new MCAP, and say what is missing (gaps per channel, "
                                    "dropped chunks, the run record's counts). OUTPUT must not exist; the input "
                                    "is never modified.")
    rc.add_argument("input", help="damaged or .partial log")
    rc.add_argument("output", help="where to write the salvaged MCAP (a new file)")
    rc.add_argument("--force", action="store_true", help="replace OUTPUT if it is an existing regular file")
    rc.add_argument("--json", action="store_true")
    rc.set_defaults(func=cmd_recover)

    sw = sub.add_parser("sweep", help="run every point of a sweep file in parallel (local pool or Dask)",
                        description="Run the product of a sweep file's varied parameters (TOML, see "
                                    "harness/sweep/spec.py) on a local process pool or a Dask cluster; every run "
                                    "logs to MCAP, the table goes to OUT/results.csv and OUT/results.jsonl, "
                                    "figures to OUT/plots. Rerunning with the same --out resumes.")
    sw.add_argument("spec", help="sweep file (TOML)")
    sw.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                    help="local worker processes, at most 4 per CPU (default: the spec's, else the number of CPUs)")
    sw.add_argument("--scheduler", metavar="ADDRESS",
                    help="Dask scheduler, e.g. tcp://host:8786 (tls:// with certificates in Dask's configuration)")
    sw.add_argument("--out", metavar="DIR", help="output folder (default: logs/sweeps/<spec name>)")
    sw.add_argument("--json", action="store_true", help="print the summary as JSON")
    sw.set_defaults(func=cmd_sweep)
    return parser


def cmd_sweep(args) -> int:
    from el_harness.sweep.execute import cli_main

    return cli_main(args)


def cmd_replay(args) -> int:
    from pathlib import Path

    from el_harness import replay
    from el_harness.errors import LogError

    path = Path(args.log)
    if not path.is_file():
        raise LogError(f"log not found: {path}")
    if args.force and not args.foxglove_layout:
        raise InputError("--force is only used with --foxglove-layout")
    if args.foxglove_layout:
        from el_harness.safeout import check_target

        check_target(Path(args.foxglove_layout), force=args.force)  # before anything runs
    out = {"summary": replay.summary(path)}
    if args.foxglove_layout:
        from el_harness import foxglove

        out["foxglove_layout"] = str(foxglove.write(path, args.foxglove_layout, force=args.force))
    if args.plot:
        from el_harness import plots
        from el_harness.log import read_log
        from el_harness.safeout import output_dir

        data = read_log(path)
        plots.check_channels(data.channels)
        plot_dir = output_dir(args.plot, "--plot")
        title = out["summary"]["scenario"] or path.stem
        figures = plots.standard_figures(data.channels, title, plot_dir, data.attachments.get("model.xml"))
        out["figures"] = [str(p) for p in figures]
    rc = 0
    if args.verify:
        out["verify"] = replay.verify(path)
        rc = 0 if out["verify"]["passed"] else 1
    if args.json:
        print(json.dumps(out, indent=2, default=json_default))
        return rc
    s = out["summary"]
    t_end = s["t_end"]
    print(f"{s['log']}\n  scenario {s['scenario']} on {s['backend']}: {s['status']}"
          + (f" ({s['message']})" if s["message"] else "")
          + f", t_end {num(t_end)}")
    if s["metrics"]:
        print("  " + _metrics_line(s["metrics"]))
    print("  channels: " + ", ".join(f"{k} {v}" for k, v in s["channels"].items()))
    if s["problems"]:
        print("  salvaged, incomplete:" if s["salvaged"] else "  inconsistent:")
        for line in s["problems"]:
            print(f"    {line}")
    for f in out.get("figures", []):
        print(f"  figure {f}")
    if "foxglove_layout" in out:
        print(f"  foxglove layout {out['foxglove_layout']}")
    if "verify" in out:
        v = out["verify"]
        if v["versions_differ"]:
            print("  recorded with other versions: " + ", ".join(f"{k} {a} (now {b})" for k, (a, b) in v["versions_differ"].items()))
        if v["harness_differs"]:
            built = ", ".join(f"{k} {a} (now {b})" for k, (a, b) in v["harness_differs"].items())
            print(f"  written by another harness build: {built}; compared bit for bit all the same")
        for note in v["notes"]:
            print(f"  note: {note}")
        print(f"  verify: {'PASS' if v['passed'] else 'FAIL'} ({v['compared']} values compared, bit-identical: "
              f"{v['bit_identical']}, worst relative difference {num(v['worst_relative_diff'])}, "
              f"tolerance {num(v['tolerance'])})")
        for line in v["problems"][:20]:
            print(f"    {line}")
        if len(v["problems"]) > 20:
            print(f"    ... and {len(v['problems']) - 20} more (--json lists them all)")
        for topic, fields in v["channels"].items():
            worst = max((d["max_abs_diff"] for d in fields.values()), default=0.0)
            print(f"    {topic}: largest difference {num(worst)}")
    return rc


def _metrics_line(m: dict) -> str:
    """The headline metrics of a log, whatever the metrics record holds (it may be old or damaged)."""
    c = m.get("constraint") if isinstance(m.get("constraint"), dict) else {}
    return (f"max |e| {nums(m.get('max_abs_error'))}, final |e| {nums(m.get('final_abs_error'))}, "
            f"peak |u| {num(m.get('peak_abs_u'))}, energy {num(m.get('control_energy'))}, "
            f"violations {nums(c.get('violations'))}")


def cmd_reproduce(args) -> int:
    from pathlib import Path

    from el_harness.reproduce import plan as reproduce

    from el_harness.safeout import output_dir

    out_dir = output_dir(args.out)
    with Progress(f"reproduce ({'quick' if args.quick else 'full'})") as bar:
        data = reproduce.reproduce(out_dir, quick=args.quick, workers=args.workers, progress=bar)
    failed = [r for r in data["runs"] if r["status"] == Status.ERROR]
    if args.json:
        print(json.dumps(data, indent=2, default=json_default))
    else:
        print(f"reproduction ({'quick' if args.quick else 'full'}): {len(data['runs'])} runs in "
              f"{num(data['wall_time'], 's')}, report {Path(args.out) / 'report.md'} and report.html")
        for v in data["verdicts"]:
            print(f"  {v['id']:<26} {v['verdict']}")
        for r in failed:
            print(f"  could not run {r['spec']['key']} {r['spec']['case']} {r['spec']['backend']}: {r['message']}")
    return 1 if failed else 0


def cmd_recover(args) -> int:
    from pathlib import Path

    from el_harness.errors import LogError
    from el_harness.log import recover

    src, dst = Path(args.input), Path(args.output)
    if not src.is_file():
        raise LogError(f"log not found: {src}")
    salvage = recover(src, dst, force=args.force)
    if args.json:
        print(json.dumps({"input": str(src), "output": str(dst), **salvage.to_json()}, indent=2))
        return 0
    counts = salvage.kept
    print(f"salvaged {sum(counts.values())} messages into {dst}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    problems = salvage.describe()
    if problems:
        print("  incomplete:" if not salvage.data_complete else "  note:")
        for line in problems:
            print(f"    {line}")
    return 0


def cmd_compile(args) -> int:
    from el_harness.sim import compile_ahead

    done = compile_ahead.compile_scenarios(args.scenarios or None, args.backends or ["engine"], args.jobs)
    for line in done:
        print(line)
    return 0


def cmd_list(args) -> int:
    from el_harness.sim import scenario

    rows = []
    for name, path in scenario.registered().items():
        raw = scenario.load_file(path)
        rows.append({"name": name, "model": raw.get("model", {}).get("name"),
                     "law": raw.get("controller", {}).get("law"),
                     "description": raw.get("meta", {}).get("description", "")})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        width = max(len(r["name"]) for r in rows)
        for r in rows:
            print(f"{r['name']:<{width}}  {r['description']}")
    return 0


def cmd_run(args) -> int:
    from el_harness.sim import runner, scenario

    if args.backend not in runner.BACKENDS:
        raise InputError(f"unknown backend {args.backend!r} (known: {', '.join(runner.BACKENDS)})")
    if args.period_bounds is not None and not args.find_max_period:
        raise InputError("--period-bounds is only used with --find-max-period")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration must be a positive number, got {args.duration!r}")
    sc = scenario.load(args.scenario, args.overrides, args.duration)
    if args.show_config:
        if args.json:
            print(json.dumps(sc.config, indent=2, default=json_default))
        else:
            print(scenario.to_toml(sc.config), end="")
        return 0
    if args.find_max_period:
        from el_harness.sim import periods

        with Progress(f"{sc.name}: largest stable control period") as bar:
            res = periods.find_max_period(sc, *(args.period_bounds or periods.DEFAULT_BOUNDS), progress=bar)
        if args.json:
            print(json.dumps(res, indent=2, default=json_default))
        elif res["max_stable_period"] is None:
            print(f"{sc.name}: unstable already at the lower bound {num(res['min_unstable_period'], 's')} "
                  f"(integrator {res['integrator']}, horizon {num(res['duration'], 's')}); lower --period-bounds")
        elif res["min_unstable_period"] is None:
            print(f"{sc.name}: stable up to the upper bound {num(res['max_stable_period'], 's')} "
                  f"(integrator {res['integrator']}, horizon {num(res['duration'], 's')}); raise --period-bounds")
        else:
            print(f"{sc.name}: largest stable control period {num(res['max_stable_period'], 's')} "
                  f"(first unstable {num(res['min_unstable_period'], 's')}, {res['probes']} probes, "
                  f"integrator {res['integrator']}, horizon {num(res['duration'], 's')})")
        return 0 if res["max_stable_period"] is not None else 1
    with Progress(f"{sc.name} on {args.backend}") as bar:
        result = runner.run(sc, args.backend, out_dir=args.out,
                            progress=lambda f: bar(f, f"{f * sc.duration:.4g} of {sc.duration:g} s simulated"))
    if args.json:
        print(json.dumps(result.to_json(), indent=2, default=json_default))
    else:
        print(format_run(result))
    return exit_code(result.status)


def exit_code(status: Status) -> int:
    """The exit code of a run that ended with ``status``: 0 completed; 1 diverged, boundary or
    error; interrupted: the code of the signal that stopped it (130 SIGINT, 143 SIGTERM)."""
    if status == Status.INTERRUPTED:
        return signals.exit_code()
    return {Status.COMPLETED: 0, Status.DIVERGED: 1, Status.BOUNDARY: 1, Status.ERROR: 1}[status]


def format_run(r) -> str:
    """A run's result as ``harness run`` prints it: status line, notes, metrics."""
    m = r.metrics
    lines = [f"{r.scenario} on {r.backend}: {r.status} at t = {num(r.t_end, 's')}" + (f" ({r.message})" if r.message else ""),
             *(f"  note: {n}" for n in r.notes),
             f"  max |e|            {nums(m['max_abs_error'])}",
             f"  final |e| (10 %)   {nums(m['final_abs_error'])}"]
    if "constraint" in m:
        c = m["constraint"]
        first = c["first_violation"]
        lines += [f"  band violations    {nums(c['violations'])} (time {nums(c['violation_time'], unit='s')}; "
                  f"first {'none' if first is None else nums(first, unit='s')}), min margin {nums(c['min_margin'])}",
                  f"  settling time      "
                  f"{', '.join('not settled' if x is None else num(x, 's') for x in m['settling_time'])}"]
    else:
        lines.append("  band               none (the law has no performance band: no band metrics)")
    lines += [f"  peak |u|           {num(m['peak_abs_u'])}",
              f"  control energy     {num(m['control_energy'])}",
              f"  total variation u  {num(m['total_variation_u'])}",
              f"  wall time          {num(m['wall_time'], 's')} ({num(m['steps_per_second'])} {m['steps_kind']}/s)"
              + (f", compiling {num(m['compile_time'], 's')} more (once: cached for later runs)"
                 if m.get("compile_time", 0) >= 0.5 else ""),
              f"  final state        {mapping(r.final_state)}"]
    if r.log:
        lines.append(f"  log                {r.log}")
    return "\n".join(lines)


def cmd_validate(args) -> int:
    from el_harness import models
    from el_harness.sim.plant import load_plant
    from el_harness.validate import refcheck, validate_mjcf, validate_plant

    if args.mjcf and args.model is None:
        # No twin: MuJoCo against Pinocchio alone (exit 2 naming the extra when it is missing).
        with Progress("validate") as bar:
            bar(0.0, f"{args.mjcf}: engine and Pinocchio at {args.samples} states")
            report = validate_mjcf(args.mjcf, args.samples, args.seed)
        if args.json:
            out = {"passed": report.passed, "samples": args.samples, "seed": args.seed,
                   "versions": {**_versions(), "pinocchio": refcheck.pin_version()},
                   "reference": report.to_json()}
            print(json.dumps(out, indent=2, default=json_default))
        else:
            print(refcheck.format_text(report))
            print("ALL CHECKS PASSED" if report.passed else
                  "SOME CHECKS FAILED: " + ", ".join(report.failed()))
        return 0 if report.passed else 1
    model = args.model or "all"
    names = models.NAMES if model == "all" else (model,)
    if model != "all":
        models.get(model)  # unknown name -> InputError
    if args.mjcf and model == "all":
        raise InputError("--mjcf with --model all: name one twin (two_link_arm or mass_on_car), "
                         "or leave --model out to validate against Pinocchio alone")
    reports = []
    with Progress("validate") as bar:
        for k, name in enumerate(names):
            plant = load_plant(name, mjcf_path=args.mjcf)
            reports.append(validate_plant(plant, args.samples, args.seed, with_accuracy=not args.no_accuracy,
                                          progress=lambda f, stage: bar((k + f) / len(names), stage)))
    passed = all(r.passed for r in reports)
    if args.json:
        out = {"passed": passed, "samples": args.samples, "seed": args.seed,
               "versions": _versions(), "models": {r.plant.name: r.to_json() for r in reports}}
        print(json.dumps(out, indent=2, default=json_default))
    else:
        for r in reports:
            print(_format_report(r))
            if r.reference is not None:
                print(refcheck.format_text(r.reference))
            elif r.reference_note:
                print(f"  note: {r.reference_note}")
        print("ALL CHECKS PASSED" if passed else "SOME CHECKS FAILED")
    return 0 if passed else 1


def _versions() -> dict:
    import platform

    import mujoco
    import numpy
    import scipy

    from el_harness import __version__

    return {"harness": __version__, "mujoco": mujoco.__version__, "numpy": numpy.__version__,
            "scipy": scipy.__version__, "python": platform.python_version()}


def _format_report(r) -> str:
    lines = [f"{r.plant.name}: {r.plant.source}"]
    params = ", ".join(f"{k}={num(v)}" for k, v in vars(r.plant.params).items())
    lines.append(f"  analytic parameters read from the model: {params}")
    scales = next((c.extra["probe_scales"] for c in r.checks if "probe_scales" in c.extra), None)
    if scales is not None:  # how the sample ranges and probe forces were obtained
        for key in ("length", "omega", "samples", "force"):
            lines.append(f"  {key + ':':<9} {scales['derivation'][key]}")
    lines.append(f"  {'check':<17} {'max abs':>9} {'max rel':>9} {'tol':>9}  {'result':<6}  negative control")
    for c in r.checks:
        ctl = c.control
        verdict = "fails, as required" if ctl.failed else "PASSES: check cannot detect it"
        lines.append(f"  {c.name:<17} {num(c.max_abs_error):>9} {num(c.max_rel_error):>9} "
                     f"{num(c.tolerance):>9}  {'pass' if c.passed else 'FAIL':<6}  "
                     f"{ctl.description}: rel {num(ctl.max_rel_error)} ({verdict})")
        if getattr(c, "derivation", ""):
            lines.append(f"  {'':<17} {c.derivation}")
        if c.extra.get("note"):
            lines.append(f"  {'':<17} note: {c.extra['note']}")
    a = r.accuracy
    if a is not None:
        integs = list(a.errors)
        lines.append(f"  engine accuracy: max |q error| at {num(a.hold * 1e3, 'ms')} hold boundaries over "
                     f"{num(a.duration, 's')} vs DOP853 (rtol 1e-12, est. error {num(a.reference_error)})")
        lines.append("    " + f"{'dt [s]':>8}" + "".join(f"{i:>14}" for i in integs))
        for k, dt in enumerate(a.ladder):
            lines.append("    " + f"{num(dt):>8}" + "".join(f"{num(a.errors[i][k]['qpos_error']):>14}" for i in integs))
        orders = "".join(f"{num(a.orders[i]['order']):>14}" for i in integs)
        lines.append("    " + f"{'order':>8}" + orders)
        for note in a.notes:
            lines.append(f"  note: {note}")
        if a.energy_drift:
            drift = ", ".join(f"{i} {num(d['relative'])}" for i, d in a.energy_drift.items())
            lines.append(f"  energy drift, unforced undamped, dt=1e-3 s over 10 s (max |ΔE| / max kinetic): {drift}")
    return "\n".join(lines)


def _interrupted() -> int:
    code = signals.exit_code()
    print(f"harness: interrupted ({'SIGTERM' if code == 143 else 'SIGINT'})", file=sys.stderr)
    return code


class _CheckedStdout:
    """Standard output whose write errors (closed pipe, full device) are an ``OutputError``.

    Without it, ``harness list | true`` or ``> /dev/full`` ended in a traceback (exit 1, the
    code of a failed check), and an OSError from the output could not be told from one of the
    command's own files.
    """

    def __init__(self, inner):
        self._inner = inner

    def _checked(self, fn, *args):
        try:
            return fn(*args)
        except OSError as e:
            raise OutputError(f"cannot write to standard output: {e.strerror or e}") from None

    def write(self, text):
        return self._checked(self._inner.write, text)

    def flush(self):
        return self._checked(self._inner.flush)

    def __getattr__(self, name):
        return getattr(self._inner, name)


@contextlib.contextmanager
def _checked_stdout():
    inner = sys.stdout
    sys.stdout = _CheckedStdout(inner)
    try:
        yield
        sys.stdout.flush()
    except OutputError:
        # nothing more can reach it: later flushes (at exit) go to /dev/null instead of raising again
        with contextlib.suppress(OSError, ValueError, AttributeError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, inner.fileno())
            os.close(devnull)
        raise
    finally:
        sys.stdout = inner


_EXIT_HOOK: list = []


def _no_collection_at_exit() -> None:
    """The command's last exit hook: every object still alive is left out of the interpreter's
    final garbage collections (``gc.freeze``).

    Those collections walk every object of numba's type system, MuJoCo's bindings and the
    command's data, to free memory the process's end frees anyway: most of a command's exit
    (``bench/pool_exit_bench.py``). Everything the command writes is written and closed before
    it returns, and the standard streams are flushed after the exit hooks. What the skipped
    collections would have done is run the finalizers of objects caught in reference cycles,
    which Python does not promise at exit either.
    """
    import gc

    gc.freeze()


def main(argv=None) -> int:
    """Runs one command; SIGINT and SIGTERM are interrupts (``el_harness.signals``): 130 or 143."""
    if not _EXIT_HOOK:
        import atexit

        atexit.register(_no_collection_at_exit)  # first registered: the last to run
        _EXIT_HOOK.append(_no_collection_at_exit)
    signals.quiet_exit()
    with signals.command() as scope:
        parser = build_parser()
        args = parser.parse_args(argv)
        try:
            with _checked_stdout():
                # A signal whose KeyboardInterrupt someone swallowed has latched (signals.command):
                # every run started after it starts stopped and the command exits 130 / 143.
                return args.func(args)
        except KeyboardInterrupt:
            return _interrupted()
        except Exception as exc:
            # A KeyboardInterrupt raised inside an extension module's initialization comes out
            # as another exception (pybind11: ``ImportError: initialization failed``; a Ctrl-C
            # during harness run's lazy ``import mujoco``): still an interrupt.
            if scope.received:
                return _interrupted()
            if isinstance(exc, HarnessError):
                print(f"harness: error: {exc}", file=sys.stderr)
                return exc.exit_code
            raise


if __name__ == "__main__":
    sys.exit(main())
