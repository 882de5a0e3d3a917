"""Disturbances and uncertainty: seeded, composable functions of time, compiled to arrays.

Everything here is described in the scenario (``[disturbance]``) and logged with it:

- generalized forces D(t) of paper eq. (1), applied through ``qfrc_applied``: ``constant``
  (a bias), ``step`` (at ``t_step``), ``sinusoid`` / ``multisine`` (given ``omega`` [rad/s],
  ``phase``), ``noise`` (band-limited: a random-phase multisine of ``tones`` tones spread
  uniformly over (0, ``bandwidth``] rad/s, scaled to the given standard deviation);
- sensor noise on q and q̇ (``[disturbance.sensor_noise]``), band-limited the same way, so
  that the continuous-time backends see a smooth, reproducible signal;
- model mismatch (``[disturbance.mismatch]``): variant changes applied to the simulated
  plant only, the controller keeps the nominal analytic model;
- actuator limits ``u_max`` (saturation of every input).

All of it compiles to tone/step/bias arrays evaluated by ``el_harness.sim.closedloop`` at any t.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from el_harness import inputs
from el_harness.errors import InvalidParameter
from el_harness.inputs import short

KINDS = ("none", "constant", "step", "sinusoid", "multisine", "noise")
MAX_MAGNITUDE = 1e10  # beyond this MuJoCo resets the state; reject before any step
MAX_TONES = 10_000
"""Most tones per channel: each costs a sine per dof per step (32 is the default); more is a
typo that would only allocate memory and time."""


@dataclasses.dataclass(frozen=True)
class CompiledForces:
    bias: np.ndarray
    """(nv,) constant part [N or N m]."""
    steps: np.ndarray
    """(k, 3) rows [dof, t0, amplitude]."""
    tones: np.ndarray
    """(k, 4) rows [dof, amplitude, omega, phase]."""

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """D(t) for an array of times, shape (len(t), nv) (numpy, for tests and plots)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.tile(self.bias, (t.size, 1))
        for dof, t0, amp in self.steps:
            out[:, int(dof)] += np.where(t >= t0, amp, 0.0)
        for dof, amp, w, ph in self.tones:
            out[:, int(dof)] += amp * np.sin(w * t + ph)
        return out


def count(value, key: str, low: int, high: int) -> int:
    """An integer in [low, high] (not a bool or a float); InvalidParameter otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise InvalidParameter(f"{key} must be an integer in [{low}, {high}], got {short(value)}")
    return int(value)


def per_dof(value, n: int, key: str, *, allow_inf: bool = False) -> np.ndarray:
    """A number (every dof) or a list of ``n`` numbers, finite (``allow_inf``: or ±inf) and at
    most 1e10 in magnitude."""
    arr = inputs.real_array(value, key)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise InvalidParameter(f"{key} must be a number or a list of {n}, got {short(value)}")
    finite = np.isfinite(arr)
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(finite)) or np.any(np.abs(arr[finite]) > MAX_MAGNITUDE):
        raise InvalidParameter(f"{key} must be finite and at most 1e10 in magnitude, got {short(value)}")
    return arr


def band_limited(rng: np.random.Generator, channels: np.ndarray, std: np.ndarray, bandwidth: float,
                 n_tones: int) -> np.ndarray:
    """Random-phase multisine rows [channel, amplitude, omega, phase] with the given std per channel.

    Each channel gets ``n_tones`` tones at uniform random frequencies in (0, bandwidth] and
    equal amplitudes sqrt(2/n) · std, so the signal's standard deviation is ``std``.
    """
    rows = []
    for ch, s in zip(channels, std):
        if s == 0:
            continue
        w = rng.uniform(0.0, bandwidth, n_tones)
        w = np.where(w == 0.0, bandwidth, w)
        ph = rng.uniform(0.0, 2 * math.pi, n_tones)
        amp = math.sqrt(2.0 / n_tones) * s
        rows += [[ch, amp, wi, pi] for wi, pi in zip(w, ph)]
    return np.array(rows, dtype=float).reshape(-1, 4)


def compile_forces(components: list[dict], nv: int) -> CompiledForces:
    """Compiles disturbance components (already key-checked by the scenario) to arrays."""
    bias = np.zeros(nv)
    steps, tones = [], []
    for c in components:
        kind = c["kind"]
        if not isinstance(kind, str) or kind not in KINDS:
            raise InvalidParameter(f"disturbance kind must be one of {KINDS}, got {short(kind)}")
        amp = per_dof(c.get("amplitude", 0.0), nv, "disturbance.amplitude")
        bias += per_dof(c.get("bias", 0.0), nv, "disturbance.bias")
        if kind in ("none",):
            continue
        if kind == "constant":
            bias += amp
        elif kind == "step":
            t0 = inputs.real(c.get("t_step", 0.0), "disturbance.t_step")
            if not math.isfinite(t0) or t0 < 0:
                raise InvalidParameter(f"disturbance.t_step must be >= 0 and finite, got {t0!r}")
            steps += [[j, t0, a] for j, a in enumerate(amp) if a != 0]
        elif kind in ("sinusoid", "multisine"):
            omega = np.atleast_1d(inputs.real_array(c.get("omega", 1.0), "disturbance.omega"))
            phase = np.atleast_1d(inputs.real_array(c.get("phase", 0.0), "disturbance.phase"))
            if phase.size not in (1, omega.size):
                raise InvalidParameter(f"disturbance.phase must be one number or one per omega ({omega.size}), "
                                       f"got {short(c.get('phase'))}")
            phase = np.broadcast_to(phase, omega.shape)
            if not np.all(np.isfinite(omega)) or np.any(omega <= 0) or not np.all(np.isfinite(phase)):
                raise InvalidParameter(f"disturbance.omega must be positive and finite, got {c.get('omega')!r}")
            if kind == "sinusoid" and omega.size != 1:
                raise InvalidParameter("disturbance.omega of a sinusoid is one number; use kind = 'multisine'")
            for j, a in enumerate(amp):
                if a != 0:
                    tones += [[j, a / omega.size, w, p] for w, p in zip(omega, phase)]
        elif kind == "noise":
            bw = inputs.real(c.get("bandwidth", 20.0), "disturbance.bandwidth")
            n = count(c.get("tones", 32), "disturbance.tones", 1, MAX_TONES)
            if not (math.isfinite(bw) and bw > 0):
                raise InvalidParameter(f"disturbance noise needs bandwidth > 0 and tones >= 1, got {bw!r}, {n!r}")
            rng = np.random.default_rng(count(c.get("seed", 0), "disturbance.seed", 0, 2**63 - 1))
            tones += band_limited(rng, np.arange(nv), amp, bw, n).tolist()
    out = CompiledForces(bias, np.array(steps, dtype=float).reshape(-1, 3), np.array(tones, dtype=float).reshape(-1, 4))
    bound = np.abs(bias).copy()  # the largest |D_j(t)| any component sum can reach
    np.add.at(bound, out.steps[:, 0].astype(int), np.abs(out.steps[:, 2]))
    np.add.at(bound, out.tones[:, 0].astype(int), np.abs(out.tones[:, 1]))
    if np.any(bound > MAX_MAGNITUDE):
        raise InvalidParameter(f"the disturbance components add up to |D| <= {bound.max():.3g} on some dof, "
                               f"beyond 1e10 (MuJoCo would reset the state)")
    return out


def compile_sensor_noise(q_std, qvel_std, bandwidth: float, tones: int, seed: int, nv: int) -> np.ndarray:
    """Tone rows for the measured state [q (nv), q̇ (nv)] (arguments validated here)."""
    std = np.concatenate([per_dof(q_std, nv, "sensor_noise.q_std"), per_dof(qvel_std, nv, "sensor_noise.qvel_std")])
    if np.any(std < 0):
        raise InvalidParameter(f"sensor noise std must be >= 0, got {std.tolist()}")
    bandwidth = inputs.real(bandwidth, "sensor_noise.bandwidth")
    tones = count(tones, "sensor_noise.tones", 1, MAX_TONES)
    seed = count(seed, "sensor_noise.seed", 0, 2**63 - 1)
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise InvalidParameter(f"sensor_noise.bandwidth must be > 0, got {bandwidth!r}")
    return band_limited(np.random.default_rng(seed), np.arange(2 * nv), std, bandwidth, tones)
