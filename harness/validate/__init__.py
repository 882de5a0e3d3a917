"""``harness validate``: every dynamics check and the accuracy study for one or more plants."""

from __future__ import annotations

import dataclasses

from el_harness.errors import ModelError
from el_harness.validate import accuracy, crosscheck, identities, reference, refcheck
from el_harness.sim import capi
from el_harness.validate.checks import CheckResult
from el_harness.sim.plant import Plant


@dataclasses.dataclass(frozen=True)
class ModelReport:
    plant: Plant
    checks: list[CheckResult]
    accuracy: accuracy.AccuracyResult | None
    reference: "refcheck.ReferenceReport | None" = None
    """engine–Pinocchio and twin–Pinocchio pairs (None when Pinocchio is not installed)."""
    reference_note: str | None = None
    """Why the Pinocchio pairs are missing (the extra that installs them)."""

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks) and (self.reference is None or self.reference.passed)

    def to_json(self) -> dict:
        return {
            "source": self.plant.source,
            "params": dataclasses.asdict(self.plant.params),
            "passed": self.passed,
            "checks": {c.name: c.to_json() for c in self.checks},
            "accuracy": self.accuracy.to_json() if self.accuracy else None,
            "reference": self.reference.to_json() if self.reference else None,
            "reference_note": self.reference_note,
        }


def validate_plant(plant: Plant, samples: int, seed: int, *, with_accuracy: bool = True,
                   with_reference: bool = True, progress=None) -> ModelReport:
    """Runs the engine comparisons, the identities and (optionally) the accuracy study; with
    Pinocchio installed (and ``with_reference``), also engine–Pinocchio and twin–Pinocchio:
    three-way, each pair reported. ``progress(fraction, stage)``, if given, as stages start
    (fractions by the stages' rough share of a validation with the accuracy study)."""
    say = progress or (lambda fraction, stage: None)
    share = {"engine": 0.0, "compare": 0.15, "identities": 0.25, "reference": 0.45, "accuracy": 0.55}
    if not with_accuracy:
        share = {k: v / 0.55 for k, v in share.items()}
    capi.require_jit("harness validate")
    with capi.engine_timers_off():
        say(share["engine"], f"{plant.name}: engine at {samples} states")
        qpos, qvel, qacc = crosscheck.sample_states(plant, samples, seed)
        s = crosscheck.engine_samples(plant, qpos, qvel, qacc)
        say(share["compare"], f"{plant.name}: twin against engine")
        checks = crosscheck.compare(plant, s)
        say(share["identities"], f"{plant.name}: identities (SPD, skew, power balance)")
        checks += [identities.check_spd(plant, s), identities.check_skew(plant, s),
                   identities.check_power(plant, seed)]
        ref_report, note = None, None
        if with_reference:
            say(share["reference"], f"{plant.name}: Pinocchio")
            if reference.available():
                ref_report = refcheck.validate_model(plant.model, samples, seed, source=plant.source)
                ref = reference.build(plant.model)
                twin, twin_notes = refcheck.twin_checks(plant, ref, qpos, qvel, qacc)
                ref_report.pairs[refcheck.PAIR_TWIN] = twin
                ref_report.notes.extend(twin_notes)
            else:
                note = (f"engine-pinocchio and twin-pinocchio not run: Pinocchio is not installed "
                        f"({reference.INSTALL_HINT})")
        if with_accuracy:
            say(share["accuracy"], f"{plant.name}: integrator accuracy study")
        acc = accuracy.study(plant, seed) if with_accuracy else None
    say(1.0, f"{plant.name}: done")
    return ModelReport(plant, checks, acc, ref_report, note)


def validate_mjcf(path, samples: int, seed: int) -> "refcheck.ReferenceReport":
    """``harness validate --mjcf FILE`` without a twin: MuJoCo against Pinocchio.

    Raises:
      ModelError: the file does not compile, or has no degrees of freedom (exit 2).
      MissingReference: Pinocchio is not installed (exit 2, names the extra).
    """
    from el_harness.models import base

    model = base.compile_path(path)
    if model.nv == 0:
        raise ModelError(f"{path} has no degrees of freedom: nothing to validate")
    reference.import_pinocchio()
    with capi.engine_timers_off():
        return refcheck.validate_model(model, samples, seed, source=str(path))
