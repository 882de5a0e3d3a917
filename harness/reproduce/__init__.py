"""The paper's simulations, reproduced: the run plan, the claims with their rules, the report.

    from el_harness.reproduce import reproduce
    summary = reproduce(Path("logs/reproduce"), quick=True)

Modules: ``plan`` (the runs and their evaluation), ``claims`` (each claim's metric and rule,
fixed before any run), ``report`` (report.md / report.html and the figures).
"""

from el_harness._exports import lazy

__getattr__, __dir__, __all__ = lazy(__name__, {"reproduce": "plan"})
