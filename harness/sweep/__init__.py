"""Parameter sweeps: a TOML grid of scenario overrides, run on a local pool or a Dask cluster,
collected into a resumable results table.

    from el_harness.sweep import load, run_sweep
    summary = run_sweep(load("docs/examples/sweep_arm_nfctsm.toml"), Path("logs/sweep"))

Modules: ``spec`` (the sweep file), ``execute`` (planning, pools, resume), ``table``
(results.jsonl / results.csv), ``plots``.
"""

from el_harness._exports import lazy

__getattr__, __dir__, __all__ = lazy(__name__, {
    "SweepSpec": "spec", "load": "spec", "run_sweep": "execute",
})
