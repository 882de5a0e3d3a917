"""Guarding MuJoCo calls: its warnings become errors instead of silent resets.

MuJoCo prints a warning once and resets the state (time back to 0) when qpos, qvel or qacc
hold NaN, Inf or values beyond 1e10; nothing is raised. Every harness path that runs the
engine snapshots the warning counters before and compares after (in blocks, not per step).
"""

from __future__ import annotations

import mujoco
import numpy as np

from el_harness.errors import EngineError

WARNING_NAMES = tuple(mujoco.mjtWarning(i).name.removeprefix("mjWARN_") for i in range(mujoco.mjtWarning.mjNWARNING.value))


def warning_counts(data: mujoco.MjData) -> np.ndarray:
    """Copy of MuJoCo's warning counters, one per mjtWarning."""
    return np.array(data.warning.number, dtype=np.int64)


def new_warnings(data: mujoco.MjData, before: np.ndarray) -> list[str]:
    """Names of the warnings raised since ``before`` (with MuJoCo's info field)."""
    now = data.warning.number
    out = []
    for i in np.nonzero(now - before)[0]:
        out.append(f"{WARNING_NAMES[i]} (info {int(data.warning.lastinfo[i])})")
    return out


def raise_on_warnings(data: mujoco.MjData, before: np.ndarray, where: str) -> None:
    """Raises EngineError when MuJoCo warned since ``before``."""
    names = new_warnings(data, before)
    if names:
        raise EngineError(f"MuJoCo warning {', '.join(names)} during {where}: the engine reset "
                          f"its state, results after this point would be invalid")
