"""Standard figures of a run, drawn from its log alone (``harness replay --plot``).

Every function takes the channel arrays of a read log (``LogData.channels``: topic ->
field -> array) so a figure is always traceable to the file it came from.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from el_harness.errors import LogError  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


NEEDED = {"/tracking": ("e",), "/control": ("u",)}
"""The channels and fields every standard figure set draws from (ρ too, when the law has a band)."""


def check_channels(channels: dict) -> None:
    """Raises LogError naming what of ``NEEDED`` the channels lack."""
    missing = [f"{topic}.{f}" for topic, fields in NEEDED.items() for f in fields
               if f not in channels.get(topic, {})]
    if missing:
        raise LogError(f"cannot draw the standard figures: the log has no {', '.join(missing)}")


def standard_figures(channels: dict, title: str, out_dir: Path) -> list[Path]:
    """Errors with their constraint band, control inputs, ξ and θ̂ (when the law has them).

    Raises:
        LogError: ``channels`` lacks one of ``NEEDED`` (nothing is drawn).
    """
    check_channels(channels)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    tr = channels["/tracking"]
    t = tr["t"]
    e = tr["e"]
    rho = tr["rho"][:, 0] if "rho" in tr else None
    fig, axes = plt.subplots(e.shape[1], 1, figsize=(7, 2.6 * e.shape[1]), squeeze=False)
    for i in range(e.shape[1]):
        ax = axes[i, 0]
        ax.plot(t, e[:, i], lw=1.2, label=f"e{i + 1}")
        if rho is not None:
            ax.plot(t, rho, "k--", lw=0.8, label="±ρ(t)")
            ax.plot(t, -rho, "k--", lw=0.8)
        if "psi" in channels.get("/internals", {}):
            psi = channels["/internals"]["psi"][:, 0]
            ax.plot(t, psi, "r:", lw=0.8, label="±ψ(t) (funnel)")
            ax.plot(t, -psi, "r:", lw=0.8)
        ax.set_ylabel(f"e{i + 1} [rad or m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(f"{title}: tracking error and constraint band")
    paths.append(_save(fig, out_dir / "errors.png"))

    ctl = channels["/control"]
    u = ctl["u"]
    fig, axes = plt.subplots(u.shape[1], 1, figsize=(7, 2.4 * u.shape[1]), squeeze=False)
    for i in range(u.shape[1]):
        axes[i, 0].plot(ctl["t"], u[:, i], lw=1.0)
        axes[i, 0].set_ylabel(f"u{i + 1} [N m or N]")
        axes[i, 0].set_yscale("symlog", linthresh=10.0)
        axes[i, 0].grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(f"{title}: control input (symlog)")
    paths.append(_save(fig, out_dir / "control.png"))

    internals = channels.get("/internals", {})
    states = [k for k in ("xi", "theta_hat") if k in internals]
    if states:
        fig, axes = plt.subplots(len(states), 1, figsize=(7, 2.4 * len(states)), squeeze=False)
        for ax, k in zip(axes[:, 0], states):
            v = internals[k]
            for i in range(v.shape[1]):
                ax.plot(internals["t"], v[:, i], lw=1.0, label=f"{k}{i + 1}" if v.shape[1] > 1 else k)
            ax.set_ylabel({"xi": "ξ", "theta_hat": "θ̂"}[k])
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        axes[-1, 0].set_xlabel("t [s]")
        axes[0, 0].set_title(f"{title}: controller states")
        paths.append(_save(fig, out_dir / "states.png"))
    return paths
