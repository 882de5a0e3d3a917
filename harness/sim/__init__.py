"""Simulation: scenarios, plants (MJCF + analytic twin), the runner and its three backends.

    from el_harness.sim import load, run
    result = run(load("arm-nfctsm", duration=2.0), "engine")   # a RunResult; its log under logs/

Modules: ``scenario`` (TOML scenarios, resolved and checked), ``plant`` (compiled MJCF with
its twin), ``runner`` (one run, logged), ``engine_backend`` / ``ode_backend`` /
``batch_backend`` (MuJoCo stepping, a continuous-time reference, many runs in lockstep),
``closedloop`` (the compiled controller and plant terms all backends share), ``disturbances``,
``periods``, ``engine`` (engine warnings and resets), ``capi`` (MuJoCo's C entry points),
``views`` (borrowed array views for compiled code).
"""

from el_harness import _compiling
from el_harness._exports import lazy

_compiling.install()  # a line on stderr while numba compiles a loop

__getattr__, __dir__, __all__ = lazy(__name__, {
    "Scenario": "scenario", "load": "scenario", "resolve": "scenario",
    "Plant": "plant", "load_plant": "plant",
    "RunResult": "runner", "run": "runner",
})
