"""Small filters the control laws are built from: a low-pass, two bounded integrators, a slew limiter and a
direction-reversal detector.

Pure: the state lives in the object, the step's duration ``dt_s`` (s) is an argument, no clock. Vectors are
horizontal NED numpy arrays of shape (2,); ``reset()`` forgets the memory.
"""

from __future__ import annotations

import numpy as np


class LowPass:
    """First-order low-pass y <- y + a (x - y), a = dt / (tau + dt); the first input passes unchanged.
    ``tau_s`` > 0: time constant, s."""

    def __init__(self, tau_s: float) -> None:
        if not tau_s > 0.0:
            raise ValueError(f"low-pass time constant must be > 0 s, got {tau_s!r}")
        self.tau_s = tau_s
        self.value: np.ndarray | None = None

    def reset(self) -> None:
        self.value = None

    def step(self, x: np.ndarray, dt_s: float) -> np.ndarray:
        """The filtered value after input ``x`` held for ``dt_s`` (s; <= 0: no change)."""
        if self.value is None:
            self.value = x
        else:
            a = dt_s / (self.tau_s + dt_s) if dt_s > 0 else 0.0
            self.value = self.value + a * (x - self.value)
        return self.value


class VectorIntegrator:
    """I <- I + e dt, with the contribution |gain I| (m/s) clamped to ``limit`` by scaling I (the direction kept).
    gain: (m/s) per (m s); limit: m/s."""

    def __init__(self, gain: float, limit: float) -> None:
        self.gain = gain
        self.limit = limit
        self.value = np.zeros(2)

    def reset(self) -> None:
        self.value[:] = 0.0

    def output(self) -> np.ndarray:
        """gain * I, m/s."""
        return self.gain * self.value

    def add(self, e: np.ndarray, dt_s: float) -> None:
        self.value += e * dt_s
        iv = self.gain * self.value
        n = float(np.hypot(iv[0], iv[1]))
        if n > self.limit and self.gain > 0:
            self.value *= self.limit / n


class ScalarIntegrator:
    """I <- I + e dt, I clamped to +-limit / gain, so |gain I| <= limit (m/s). gain > 0: (m/s) per (m s)."""

    def __init__(self, gain: float, limit: float) -> None:
        if not gain > 0.0:
            raise ValueError(f"integrator gain must be > 0, got {gain!r}")
        self.gain = gain
        self.limit = limit
        self.value = 0.0

    def reset(self) -> None:
        self.value = 0.0

    def output(self) -> float:
        """gain * I, m/s."""
        return self.gain * self.value

    def add(self, e: float, dt_s: float) -> None:
        self.value += e * dt_s
        bound = self.limit / self.gain
        self.value = min(max(self.value, -bound), bound)


class SlewLimiter:
    """|v - v_prev| <= max_rate * dt (the change's direction kept); the bound times ``brake_factor`` when the
    speed decreases (slowing down is allowed harder than speeding up). max_rate: m/s^2."""

    def __init__(self, max_rate: float, brake_factor: float = 1.0) -> None:
        self.max_rate = max_rate
        self.brake_factor = brake_factor
        self.previous: np.ndarray | None = None

    def reset(self) -> None:
        self.previous = None

    def step(self, v: np.ndarray, dt_s: float) -> np.ndarray:
        """``v`` limited against the previous output (none before the first, or for dt <= 0); remembered."""
        prev = self.previous
        if prev is not None and dt_s > 0:
            dv = v - prev
            lim = self.max_rate * dt_s
            if float(np.hypot(v[0], v[1])) < float(np.hypot(prev[0], prev[1])):
                lim *= self.brake_factor
            n = float(np.hypot(dv[0], dv[1]))
            if n > lim:
                v = prev + dv * (lim / n)
        self.previous = v.copy()
        return v


class ReversalDetector:
    """True when a velocity's direction turned by more than 90 deg since the last one faster than ``min_speed_m_s``
    (slower velocities have no trustworthy direction and are not remembered)."""

    def __init__(self, min_speed_m_s: float) -> None:
        self.min_speed_m_s = min_speed_m_s
        self.direction: np.ndarray | None = None

    def reset(self) -> None:
        self.direction = None

    def step(self, v: np.ndarray, speed_m_s: float | None = None) -> bool:
        """``speed_m_s``: |v| when the caller has it already."""
        speed = float(np.hypot(v[0], v[1])) if speed_m_s is None else speed_m_s
        if not speed > self.min_speed_m_s:
            return False
        d_now = v / speed
        reversed_ = self.direction is not None and float(d_now @ self.direction) < 0.0
        self.direction = d_now
        return reversed_
