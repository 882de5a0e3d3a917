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

All of it compiles to tone/step/bias arrays evaluated by ``harness.closedloop`` at any t.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from harness.errors import InvalidParameter

KINDS = ("none", "constant", "step", "sinusoid", "multisine", "noise")
MAX_MAGNITUDE = 1e10  # beyond this MuJoCo resets the state; reject before any step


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


def _per_dof(value, n: int, key: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise InvalidParameter(f"{key} must be a number or a list of {n}, got {value!r}")
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > MAX_MAGNITUDE):
        raise InvalidParameter(f"{key} must be finite and at most 1e10 in magnitude, got {value!r}")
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
        if kind not in KINDS:
            raise InvalidParameter(f"disturbance kind must be one of {KINDS}, got {kind!r}")
        amp = _per_dof(c.get("amplitude", 0.0), nv, "disturbance.amplitude")
        bias += _per_dof(c.get("bias", 0.0), nv, "disturbance.bias")
        if kind in ("none",):
            continue
        if kind == "constant":
            bias += amp
        elif kind == "step":
            t0 = float(c.get("t_step", 0.0))
            if not math.isfinite(t0) or t0 < 0:
                raise InvalidParameter(f"disturbance.t_step must be >= 0 and finite, got {t0!r}")
            steps += [[j, t0, a] for j, a in enumerate(amp) if a != 0]
        elif kind in ("sinusoid", "multisine"):
            omega = np.atleast_1d(np.asarray(c.get("omega", 1.0), dtype=float))
            phase = np.broadcast_to(np.asarray(c.get("phase", 0.0), dtype=float), omega.shape)
            if not np.all(np.isfinite(omega)) or np.any(omega <= 0) or not np.all(np.isfinite(phase)):
                raise InvalidParameter(f"disturbance.omega must be positive and finite, got {c.get('omega')!r}")
            if kind == "sinusoid" and omega.size != 1:
                raise InvalidParameter("disturbance.omega of a sinusoid is one number; use kind = 'multisine'")
            for j, a in enumerate(amp):
                if a != 0:
                    tones += [[j, a / omega.size, w, p] for w, p in zip(omega, phase)]
        elif kind == "noise":
            bw = float(c.get("bandwidth", 20.0))
            n = int(c.get("tones", 32))
            if not (math.isfinite(bw) and bw > 0) or n < 1:
                raise InvalidParameter(f"disturbance noise needs bandwidth > 0 and tones >= 1, got {bw!r}, {n!r}")
            rng = np.random.default_rng(int(c.get("seed", 0)))
            tones += band_limited(rng, np.arange(nv), amp, bw, n).tolist()
    return CompiledForces(bias, np.array(steps, dtype=float).reshape(-1, 3),
                          np.array(tones, dtype=float).reshape(-1, 4))


def compile_sensor_noise(q_std, qvel_std, bandwidth: float, tones: int, seed: int, nv: int) -> np.ndarray:
    """Tone rows for the measured state [q (nv), q̇ (nv)]."""
    std = np.concatenate([_per_dof(q_std, nv, "sensor_noise.q_std"), _per_dof(qvel_std, nv, "sensor_noise.qvel_std")])
    if np.any(std < 0):
        raise InvalidParameter(f"sensor noise std must be >= 0, got {std.tolist()}")
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise InvalidParameter(f"sensor_noise.bandwidth must be > 0, got {bandwidth!r}")
    return band_limited(np.random.default_rng(seed), np.arange(2 * nv), std, bandwidth, tones)
