"""``--observer kf-wave``: a Kalman filter on the design model augmented with the load model.

State x_a = [w, q, d, z, theta] (``loadmodel.AugmentedModel``): the four states
of eq. (5) and the load states d (oscillators for Z_wave, M_wave identified
from the sea spectrum, and the offset-free bias; ``loadmodel``).  Same design
model (A, g, B of the preset) and the same measurements y = [z, theta] as the
NROO.  Steady-state gain (the plant is time invariant apart from g, whose
Jacobian vanishes at the origin, so the linearisation there is used):

    prior covariance P:  P = A P A' - A P C' (C P C' + R)^-1 C P A' + Q   (DARE)
    K = P C' (C P C' + R)^-1
    x_a^-(k) = A x_a(k-1) + g(x_a(k-1)) + B u(k-1)     (the nonlinear prediction)
    x_a(k)   = x_a^-(k) + K (y(k) - C x_a^-(k))

Stated covariances (per Ts = 10 ms step):
* Q on the load states: the oscillators' integrated noise (Van Loan) and the
  bias random walk (``loadmodel``);
* Q on w, q: (2e-4 m/s)^2 and (1e-4 rad/s)^2, the design model's one-step
  error seen on the remus plant (Euler vs RK4, E1), and on z, theta
  (1e-5 m)^2, (1e-5 rad)^2; a model without oscillators (the bias-only NROO)
  adds the design sea's load as white noise through D (sigma_Z, sigma_M of
  ``loadmodel.identify_oscillators``), so its bias does not chase the waves;
* R = diag(max(sigma_z, 1 mm)^2, max(sigma_theta, 0.01 deg)^2): the sensor
  noise of the scenario, floored at a depth-sensor and inclinometer resolution
  so that the noise-free case is not a dead-beat filter.
Start (as E15): w = q = 0, d = 0, [z, theta] = y(0).

Surface gate (issue 24): the design model is the submerged hull's, and at the surface
(a hull half out of the water, the free surface's suction and broaching) the filter
explains what that model misses with the load states: on Case 2 seed 23 its load
estimate swung between -370 and +500 N in the first 4 s (the true wave load within
+-125 N) and left the bias at +10 N, which held the vehicle 2 m too deep from 30 to
60 s.  The load states (oscillators and bias) are set to 0 each time the measured depth
passes ``SURFACE_GATE_M`` going down: what was learnt at the surface, which helps the
vehicle leave it (a heavy or weak-finned hull needs its bias there), is not carried
below it.  Holding them at 0 while above the gate instead kept a vehicle with fin lift
x 0.25 or -9 N with fin x 0.5 at the surface for the whole run (docs/controller_design.md).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_discrete_are

from auv_dive_msgs_py.vehicle.loadmodel import AugmentedModel, LoadModel

from .base import DIVERGENCE_SQ, ObserverBase

#: Floors of R (module doc).
SIGMA_Z_FLOOR = 1e-3
SIGMA_THETA_FLOOR = math.radians(0.01)
#: Process noise std per step on w, q, z, theta (module doc).
Q_BASE_STD = (2e-4, 1e-4, 1e-5, 1e-5)
#: The surface gate's depth, m (module doc): about three hull diameters (0.19 m) below the
#: mean surface, below the 0.88 m design sea's troughs (amplitude 0.44 m).
SURFACE_GATE_M = 1.0


def process_covariance(aug: AugmentedModel) -> np.ndarray:
    Q = np.zeros((aug.n, aug.n))
    Q[aug.ib, aug.ib] = np.square(Q_BASE_STD)
    Q[np.ix_(aug.idd, aug.idd)] = aug.load_model.Qd
    # a load the model does not carry (the waves, for a bias-only model) is white
    # process noise through D: Ts M1^-1 diag(sigma^2) M1^-T on w, q
    Dq = aug.base.D[:2, :2] @ np.diag(np.square(aug.load_model.unmodelled_std)) @ aug.base.D[:2, :2].T
    Q[np.ix_(aug.ib[:2], aug.ib[:2])] += Dq
    return Q


def measurement_covariance(sigma_z: float, sigma_theta: float) -> np.ndarray:
    return np.diag([max(float(sigma_z), SIGMA_Z_FLOOR) ** 2,
                    max(float(sigma_theta), SIGMA_THETA_FLOOR) ** 2])


def steady_state_gain(A, C, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """(K, P): filter gain and prior covariance of the DARE (module doc)."""
    P = solve_discrete_are(A.T, C.T, Q, R)
    P = 0.5 * (P + P.T)
    S = C @ P @ C.T + R
    K = np.linalg.solve(S, C @ P).T
    return K, P


class KfWave(ObserverBase):
    """Steady-state Kalman filter on the augmented design model (module doc)."""

    kind = "kf-wave"

    def __init__(self, base_model, load: LoadModel, sigma_z: float = 0.0, sigma_theta: float = 0.0):
        aug = AugmentedModel(base_model, load)
        self.aug = aug
        self.base_model = base_model
        self.load_model = aug.load_model
        self.Q = process_covariance(aug)
        self.R = measurement_covariance(sigma_z, sigma_theta)
        self.K, self.P = steady_state_gain(aug.A, aug.C, self.Q, self.R)
        super().__init__(aug)

    def reset(self, x0=None) -> None:
        if x0 is not None:
            x0 = np.asarray(x0, float).reshape(-1)
            if x0.shape[0] == 4:
                x0 = self.aug.join(x0, np.zeros(self.aug.nd))
        super().reset(x0)
        self._xa = np.zeros(self.aug.n)
        self._z_prev = None          # the last measured depth (the surface gate)

    @property
    def xhat(self) -> np.ndarray:
        return self._xa[self.aug.ib].copy()

    @property
    def d(self) -> np.ndarray:
        """Estimated load states (``LoadModel.names`` order)."""
        return self._xa[self.aug.idd].copy()

    def load_estimate(self) -> np.ndarray:
        return self.load_model.load(self.d)

    def update(self, y_k, u_prev=None) -> np.ndarray:
        y, u, faults = self._read(y_k, u_prev)
        aug = self.aug
        if not self._started:
            if y is None:
                self.last_fault = "nonfinite_y_at_start"
                self.n_faults += 1
                return self.xhat
            xa = np.zeros(aug.n) if self._x0 is None else self._x0.copy()
            xa[-2:] = y
            self._started = True
        else:
            xa = self._predict(self._xa, u)
            if y is not None:
                xa = xa + self.K @ (y - xa[-2:])
                zp = self._z_prev
                if zp is not None and zp < SURFACE_GATE_M <= y[0]:
                    xa[aug.idd] = 0.0          # the surface gate (module doc)
        if y is not None:
            self._z_prev = float(y[0])
        if not float(xa @ xa) < DIVERGENCE_SQ:
            faults.append("diverged_reset")
            xa = np.zeros(aug.n)
            xa[-2:] = y if y is not None else self._xa[-2:]
        self._xa = xa
        self._xhat = xa[aug.ib].copy()
        self.last_fault = ",".join(faults) if faults else None
        self.n_faults += bool(faults)
        return self._xhat.copy()

