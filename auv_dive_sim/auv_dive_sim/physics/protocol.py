"""What `simulate` needs of a vehicle: the Plant protocol (the built-in plants satisfy it).

A plant is the true vehicle of the closed loop: the runner measures its state,
the project's observer and controller act on it.  Units are SI and radians,
the frame NED (z down, theta nose up), the state x = [w, q, z, theta] of eq. (1).

``step(delta_cmd)`` advances the plant over one sample period Ts of the
scenario (eq. 5): the commanded elevator angle goes through the actuator
(limits of the vehicle's own choosing; the built-in plants use 30 deg and
5 deg/s), ``delta`` is the angle actually applied over that step and
``last_wave`` the [Z, M] wave force and moment it applied (zeros without
waves).  ``simulate`` does not call ``reset``: x at the call is x(0).
"""
from __future__ import annotations

from typing import Optional, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Plant(Protocol):
    """The vehicle model `auv_dive_sim.simulate(scenario, plant=...)` closes the loop around."""

    @property
    def x(self) -> np.ndarray:
        """True state [w (m/s), q (rad/s), z (m, down), theta (rad)] at the current sample."""

    @property
    def delta(self) -> float:
        """Elevator angle (rad) applied over the last step."""

    @property
    def last_wave(self) -> np.ndarray:
        """[Z (N), M (N m)] of the waves over the last step; zeros if none."""

    def reset(self, x0: Optional[np.ndarray] = None) -> np.ndarray:
        """Back to x0 (or the plant's initial state), elevator at rest; returns x."""

    def step(self, delta_cmd: float) -> np.ndarray:
        """Apply the command over one Ts; returns the new x."""
