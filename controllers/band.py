"""The prescribed band every law is audited against (and the NFCTSM law is built on).

All laws carry the paper's ρ(t) parameters so that a comparison audits every controller
against the same constraint |e_i(t)| < ρ(t); only the NFCTSM law uses ρ in its control
action, and only it is singular on the band (the funnel laws have their own funnel ψ).
"""

from __future__ import annotations

import dataclasses

from el_harness.controllers.base import check_range, positive


@dataclasses.dataclass(frozen=True, kw_only=True)
class BandParams:
    rho0: float = 1.0
    """ρ(0) − ρ_T of paper eq. (5) [output unit], > 0."""
    rho_T: float = 0.01
    """Steady-state bound ρ_T [output unit], > 0."""
    kappa: float = 0.5
    """Exponent κ ∈ (0, 1) of eq. (5)."""
    Tf: float = 1.0
    """Convergence time T_f of eq. (5) [s], > 0."""

    def _check_band(self):
        positive("rho0", self.rho0)
        positive("rho_T", self.rho_T)
        check_range("kappa", self.kappa, 0.0, 1.0)
        positive("Tf", self.Tf)

    def band_array(self):
        return [self.rho0, self.rho_T, self.kappa, self.Tf]
