"""``harness validate``: every dynamics check and the accuracy study for one or more plants."""

from __future__ import annotations

import dataclasses

from el_harness.validate import accuracy, crosscheck, identities
from el_harness.sim import capi
from el_harness.validate.checks import CheckResult
from el_harness.sim.plant import Plant


@dataclasses.dataclass(frozen=True)
class ModelReport:
    plant: Plant
    checks: list[CheckResult]
    accuracy: accuracy.AccuracyResult | None

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def to_json(self) -> dict:
        return {
            "source": self.plant.source,
            "params": dataclasses.asdict(self.plant.params),
            "passed": self.passed,
            "checks": {c.name: c.to_json() for c in self.checks},
            "accuracy": self.accuracy.to_json() if self.accuracy else None,
        }


def validate_plant(plant: Plant, samples: int, seed: int, *, with_accuracy: bool = True) -> ModelReport:
    """Runs the engine comparisons, the identities and (optionally) the accuracy study."""
    capi.require_jit("harness validate")
    with capi.engine_timers_off():
        qpos, qvel, qacc = crosscheck.sample_states(plant, samples, seed)
        s = crosscheck.engine_samples(plant, qpos, qvel, qacc)
        checks = crosscheck.compare(plant, s)
        checks += [identities.check_spd(plant, s), identities.check_skew(plant, s),
                   identities.check_power(plant, seed)]
        acc = accuracy.study(plant, seed) if with_accuracy else None
    return ModelReport(plant, checks, acc)
