"""Standard figures of a run, drawn from its log alone (``harness replay --plot``).

Every function takes the channel arrays of a read log (``LogData.channels``: topic ->
field -> array) so a figure is always traceable to the file it came from; the units come from
the MJCF the log has attached (``model.xml``, ``units``).

Errors are drawn as |e_i| on a log axis: a controller that holds an error at 1e-5 under a band
of 1 shows both, where a linear axis showed a flat line on zero. The band ρ(t) (a law may have
none: then its log has no ``/tracking.rho``) and a funnel's ψ(t) are drawn beside it.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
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


JOINT_UNITS = {int(mujoco.mjtJoint.mjJNT_HINGE): ("rad", "N m"), int(mujoco.mjtJoint.mjJNT_SLIDE): ("m", "N")}
"""Joint type -> (unit of its coordinate, unit of a force on it)."""


def units(mjcf_xml: str | bytes | None, ny: int, nu: int) -> tuple[list, list]:
    """(units of the outputs y (ny,), units of the inputs u (nu,)) from the plant's MJCF; None where
    unknown.

    Input a drives the joint of actuator a (the harness's plants are driven by motors with gear 1
    on a hinge or slide: a torque in N m or a force in N). Output i is paired with input i: the
    output dynamics ÿ = f + B_y u have a square B_y, and output i is the coordinate that actuator
    i's joint moves (the arm: y = q; the car: y = x + s cos α along the car's slide x); so y_i
    takes that joint's unit. Without that pairing (ny ≠ nu, a transmission that is not a joint,
    a ball or free joint, an MJCF that does not compile) the unit stays unknown, not guessed.
    """
    none = ([None] * ny, [None] * nu)
    if mjcf_xml is None:
        return none
    try:
        model = mujoco.MjModel.from_xml_string(mjcf_xml.decode() if isinstance(mjcf_xml, bytes) else mjcf_xml)
    except Exception:  # noqa: BLE001 - the figures are drawn without units
        return none
    per_input = []
    for a in range(nu):
        if a >= model.nu or model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            per_input.append((None, None))
            continue
        per_input.append(JOINT_UNITS.get(int(model.jnt_type[model.actuator_trnid[a, 0]]), (None, None)))
    u_units = [f for _, f in per_input]
    y_units = [c for c, _ in per_input] if ny == nu == model.nu else [None] * ny
    return y_units, u_units


def _label(name: str, unit) -> str:
    return f"{name} [{unit}]" if unit else name


def error_figure(channels: dict, title: str, y_units: list):
    """|e_i| per output on a log axis, with ρ(t) where the log has a band and ψ(t) where it has a
    funnel (exact zeros, which a log axis cannot show, are gaps)."""
    tr = channels["/tracking"]
    t, e = tr["t"], np.abs(tr["e"])
    rho = tr["rho"][:, 0] if "rho" in tr else None
    psi = channels["/internals"]["psi"][:, 0] if "psi" in channels.get("/internals", {}) else None
    fig, axes = plt.subplots(e.shape[1], 1, figsize=(7, 2.6 * e.shape[1]), squeeze=False)
    # The largest |e| between two rows (log format 3: the extremes since the previous row).
    peak = (np.maximum(np.abs(tr["min_e"]), np.abs(tr["max_e"])) if "min_e" in tr and "max_e" in tr else None)
    for i in range(e.shape[1]):
        ax = axes[i, 0]
        if peak is not None:
            ax.fill_between(t, np.where(e[:, i] > 0, e[:, i], np.nan), np.where(peak[:, i] > 0, peak[:, i], np.nan),
                            color="C0", alpha=0.25, lw=0, label="max |e| between rows")
        ax.semilogy(t, np.where(e[:, i] > 0, e[:, i], np.nan), lw=1.2, label=f"|e{i + 1}|")
        if rho is not None:
            ax.semilogy(t, rho, "k--", lw=0.8, label="ρ(t) (band)")
        if psi is not None:
            ax.semilogy(t, psi, "r:", lw=0.8, label="ψ(t) (funnel)")
        ax.set_ylabel(_label(f"|e{i + 1}|", y_units[i]))
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    band = " and constraint band" if rho is not None else " (the law has no band)"
    axes[0, 0].set_title(f"{title}: tracking error{band}")
    return fig


def control_figure(channels: dict, title: str, u_units: list):
    """Each input u_i (symlog: a start spike of 1e5 and a steady input of 1 both readable), with
    its envelope between rows where the log has one: a spike shorter than a log period shows."""
    ctl = channels["/control"]
    u = ctl["u"]
    fig, axes = plt.subplots(u.shape[1], 1, figsize=(7, 2.4 * u.shape[1]), squeeze=False)
    for i in range(u.shape[1]):
        if "min_u" in ctl and "max_u" in ctl:  # the envelope between rows (log format 3)
            axes[i, 0].fill_between(ctl["t"], ctl["min_u"][:, i], ctl["max_u"][:, i], color="C0", alpha=0.25, lw=0,
                                    label="min–max between rows")
            axes[i, 0].legend(loc="upper right", fontsize=8)
        axes[i, 0].plot(ctl["t"], u[:, i], lw=1.0)
        axes[i, 0].set_ylabel(_label(f"u{i + 1}", u_units[i]))
        axes[i, 0].set_yscale("symlog", linthresh=10.0)
        axes[i, 0].grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(f"{title}: control input (symlog)")
    return fig


def states_figure(channels: dict, title: str):
    """The law's ξ and θ̂ (None when it has neither)."""
    internals = channels.get("/internals", {})
    states = [k for k in ("xi", "theta_hat") if k in internals]
    if not states:
        return None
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
    return fig


def standard_figures(channels: dict, title: str, out_dir: Path, mjcf_xml: str | bytes | None = None) -> list[Path]:
    """``errors.png``, ``control.png`` and ``states.png`` (when the law has ξ or θ̂) in ``out_dir``,
    in the units of the plant in ``mjcf_xml`` (``units``; without it, none).

    Raises:
        LogError: ``channels`` lacks one of ``NEEDED`` (nothing is drawn).
    """
    check_channels(channels)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    y_units, u_units = units(mjcf_xml, channels["/tracking"]["e"].shape[1], channels["/control"]["u"].shape[1])
    paths = [_save(error_figure(channels, title, y_units), out_dir / "errors.png"),
             _save(control_figure(channels, title, u_units), out_dir / "control.png")]
    states = states_figure(channels, title)
    if states is not None:
        paths.append(_save(states, out_dir / "states.png"))
    return paths
