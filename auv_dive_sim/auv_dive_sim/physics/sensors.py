"""Depth and pitch sensors: y = C x + v, v ~ N(0, diag(sigma_z^2, sigma_theta^2)) (eq. 3, 5).

Noise is off by default (the paper's measurements are noise-free).  The noise
stream comes from its own numpy Generator, so it is reproducible from the seed
and independent of the wave realisation.
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from auv_dive_msgs_py.errors import BadInput
from auv_dive_msgs_py.model import C

__all__ = ["Sensors"]


def _sigma(name, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise BadInput(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0:
        raise BadInput(f"{name} must be finite and >= 0, got {value!r}")
    return v


class Sensors:
    """Depth (m) and pitch (rad) measurement with optional white Gaussian noise."""

    def __init__(self, sigma_z: float = 0.0, sigma_theta: float = 0.0, seed: int = 0):
        self.sigma = np.array([_sigma("sigma_z", sigma_z), _sigma("sigma_theta", sigma_theta)])
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise BadInput(f"seed must be an integer >= 0, got {seed!r}")
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Restart the noise stream from the seed."""
        self._rng = np.random.default_rng(self.seed)

    @property
    def covariance(self) -> np.ndarray:
        """Measurement noise covariance (2x2, SI units)."""
        return np.diag(self.sigma**2)

    def measure(self, x) -> np.ndarray:
        """y = [z, theta] + noise for the true state x = [w, q, z, theta]."""
        y = C @ np.asarray(x, float)
        if np.any(self.sigma > 0):
            y = y + self.sigma * self._rng.standard_normal(2)
        return y
