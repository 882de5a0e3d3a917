"""Column layout of the per-sample records every backend produces (one row per log sample).

The engine loop writes rows into a preallocated float64 buffer from compiled code; the ODE
backends fill the same columns from their dense output; the logger maps groups of columns
onto MCAP channels. One layout, so the three backends' results compare column by column.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Layout:
    nv: int
    ny: int
    nu: int
    nz: int
    signals: dict
    """Law signal name -> width, in the kernel's order (``law.signals(ny)``)."""
    states: dict
    """Controller state name -> width (``law.state_names(ny)``)."""

    @property
    def nsig(self) -> int:
        return sum(self.signals.values())

    def columns(self) -> dict[str, slice]:
        """Name -> slice of a row."""
        widths = [("t", 1), ("q", self.nv), ("qvel", self.nv), ("yd", self.ny), ("yd_dot", self.ny),
                  ("yd_ddot", self.ny), ("y", self.ny), ("y_dot", self.ny), ("e", self.ny),
                  ("e_dot", self.ny), ("rho", 1), ("margin", self.ny), ("u", self.nu),
                  ("disturbance", self.nv), ("z", self.nz), ("sig", self.nsig), ("law_margin", 1),
                  ("residual", self.nv)]
        out, k = {}, 0
        for name, w in widths:
            out[name] = slice(k, k + w)
            k += w
        # The extremes of every sampled column over the samples since the previous row: a
        # block of minima and one of maxima, each mirroring columns q .. law_margin (the
        # residual needs the engine's q̈, which only a logged row evaluates).
        n = out["residual"].start - 1
        for prefix, base in (("min", k), ("max", k + n)):
            for name, w in widths[1:-1]:
                c = out[name]
                out[f"{prefix}_{name}"] = slice(base + c.start - 1, base + c.stop - 1)
        return out

    @property
    def n_extremes(self) -> int:
        """Width of each extremes block (columns q .. law_margin)."""
        return self.columns()["residual"].start - 1

    @property
    def width(self) -> int:
        return max(c.stop for c in self.columns().values())

    # MCAP channels: topic -> {field: (column name, sub-slice or None)}
    def channels(self) -> dict[str, dict[str, tuple]]:
        internals = {}
        k = 0
        for name, w in self.states.items():
            internals[name] = ("z", slice(k, k + w))
            k += w
        k = 0
        for name, w in self.signals.items():
            if name == "band":
                k += w
                continue
            internals[name] = ("sig", slice(k, k + w))
            k += w
        tracking = {"y": ("y", None), "e": ("e", None), "e_dot": ("e_dot", None)}
        if "band" in self.signals:  # a law without a band logs no ρ or margin (their columns stay NaN)
            tracking.update(rho=("rho", None), margin=("margin", None))
        channels = {
            "/state": {"q": ("q", None), "qvel": ("qvel", None)},
            "/reference": {"yd": ("yd", None), "yd_dot": ("yd_dot", None), "yd_ddot": ("yd_ddot", None)},
            "/tracking": tracking,
            "/control": {"u": ("u", None), "disturbance": ("disturbance", None)},
            "/internals": internals,
        }
        # Beside each field, its extremes since the previous message (log format 3): one
        # Foxglove path per bound plots the envelope a decimated channel would hide.
        for fields in channels.values():
            for f, (c, sub) in list(fields.items()):
                fields[f"min_{f}"] = (f"min_{c}", sub)
                fields[f"max_{f}"] = (f"max_{c}", sub)
        return channels
