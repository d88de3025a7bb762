"""Pedestrian kinematics along the crossing direction (+y), sampled on a fine time grid.

A walking speed profile has a small gait oscillation; stopping is a raised-cosine
deceleration to rest, starting a raised-cosine acceleration from rest. Positions are the
integral of the speed profile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Gait:
    """Walking speed (m/s) with a gait oscillation ``speed * (1 + amp * sin(2 pi f t + phase))``."""

    speed: float
    amp: float = 0.05
    freq: float = 1.8
    phase: float = 0.0

    def walking_speed(self, t: np.ndarray) -> np.ndarray:
        return self.speed * (1.0 + self.amp * np.sin(2.0 * np.pi * self.freq * t + self.phase))


def ramp(t: np.ndarray, t0: float, duration: float) -> np.ndarray:
    """Raised-cosine ramp from 0 (t <= t0) to 1 (t >= t0 + duration)."""
    s = np.clip((np.asarray(t, float) - t0) / duration, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * s))


def integrate(t: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Cumulative trapezoidal integral of ``speed`` over the grid ``t`` (starting at 0)."""
    out = np.zeros_like(speed, dtype=float)
    out[1:] = np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))
    return out


def walking(t: np.ndarray, gait: Gait) -> np.ndarray:
    """Speed profile of a pedestrian walking throughout."""
    return gait.walking_speed(t)


def stopping(t: np.ndarray, gait: Gait, t_decel: float, duration: float) -> np.ndarray:
    """Walking, then decelerating from ``t_decel`` to rest at ``t_decel + duration``."""
    return gait.walking_speed(t) * (1.0 - ramp(t, t_decel, duration))


def starting(t: np.ndarray, gait: Gait, t_start: float, duration: float) -> np.ndarray:
    """Standing, then accelerating from rest at ``t_start`` to walking at ``t_start + duration``."""
    return gait.walking_speed(t) * ramp(t, t_start, duration)
