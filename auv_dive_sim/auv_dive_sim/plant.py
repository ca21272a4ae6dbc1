"""The simulated vehicle: the true state the observer and controller never see.

Two presets (``make_plant``):

* ``paper``: eq. (5) exactly, x(k+1) = A x + g(x) + B delta + D w, with the
  design model's A, B, g (``get_model("paper", Ts)``) and w(k) = the Morison
  wave loads at (t_k, x_k).  ``disturbance="physical"`` (default) uses the
  model's D (rows 3-4 zero, erratum E2); ``"printed"`` uses the printed D of
  eq. (70), whose rows 3-4 feed the wave force straight into depth and the
  wave moment straight into pitch, i.e. they add z_dot += 0.02 Z_wave and
  theta_dot += 0.12 M_wave, with no physical counterpart in eq. (1).
  Measured (default sea, seed 0, paper plant held at 5 m by the discrete LQR
  of SPEC E8, Q = diag(0, 0, 0.1, 1), R = 10; statistics over t = 30..90 s):
  without a rate limit the depth error is RMS 0.072 m (max 0.15 m) with the
  physical D and 0.20 m (max 0.44 m) with the printed D, pitch RMS 1.19 vs
  1.23 deg: the printed rows 3-4 triple the wave-induced depth error.  With
  the printed 5 deg/s rate limit the slewing elevator dominates and both give
  ~0.46 m depth RMS and ~9 deg pitch RMS.  The rows have no counterpart in
  eq. (1) (waves act on z and theta only through w and q), hence the
  physical default.
* ``remus``: the continuous nonlinear model of eq. (1)-(2) from
  ``RemusCoefficients``, integrated by fixed-step RK4 (``substeps`` steps per
  Ts; wave loads evaluated at every RK4 stage):

      M1[:2,:2] [w_dot, q_dot] = [n11 w + n12 q + Z_w|w| w|w| + Z_HS + Z_delta delta + Z_wave,
                                 n21 w + n22 q + M_q|q| q|q| - m zg w q + M_HS + M_delta delta + M_wave]
      z_dot = w cos(theta) - U sin(theta),   theta_dot = q

  with n_ij from eq. (4) taken literally (``RemusCoefficients.N``, the same
  linear terms as the ``remus`` design model), the fin force
  ``RemusCoefficients.fin_force(U) * delta``, and the hydrostatics of eq. (2)
  without the small-angle approximation:
  Z_HS = (W - B) cos(theta), M_HS = -(zg W - zb B) sin(theta) - (xg W - xb B) cos(theta).
  The kinematics are eq. (1) without the small-angle approximation; at small
  theta they are eq. (1) (z_dot = w - U theta) and M_HS is n24 theta of eq. (4).
  W and B default to a neutrally buoyant vehicle (B = W = coefficients' W):
  the design model assumes g(0) = 0 (Assumption 3) and has no (W - B) term;
  pass B=308.0 for Prestero's 9 N positive buoyancy.

Elevator actuator (both presets, SPEC s1 limits, E9): at each step the
applied angle moves toward the command by at most ``max_rate_rad_s * Ts`` and
is clipped to +-``max_angle_rad``; it is then held over the whole step (zero
order hold).  A non-finite command (NaN, inf) holds the previous angle and
increments ``faults``.

The plant is deterministic: the only randomness is the wave realisation,
fixed by its seed.
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from auv_dive_msgs_py.errors import BadInput
from auv_dive_msgs_py.model import PRESETS, RemusCoefficients, check_positive, get_model

from .waves import SeaState, WaveField

__all__ = ["make_plant", "PaperPlant", "RemusPlant", "DEFAULT_MAX_ANGLE", "DEFAULT_MAX_RATE"]

#: Elevator limits of the paper (s5.2): |delta| <= 30 deg, |d delta/dt| <= 5 deg/s.
DEFAULT_MAX_ANGLE = math.radians(30.0)
DEFAULT_MAX_RATE = math.radians(5.0)


def _state(name: str, x) -> np.ndarray:
    try:
        a = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise BadInput(f"{name} must be 4 numbers [w, q, z, theta], got {x!r}") from None
    if a.size != 4 or not np.all(np.isfinite(a)):
        raise BadInput(f"{name} must be 4 finite numbers [w, q, z, theta], got {x!r}")
    return a


class _Plant:
    """Common bookkeeping: time, state, actuator, last wave load."""

    preset = ""

    def __init__(self, Ts, waves, x0, max_angle_rad, max_rate_rad_s):
        self.Ts = check_positive("Ts", Ts)
        self.max_angle = check_positive("max_angle_rad", max_angle_rad)
        self.max_rate = check_positive("max_rate_rad_s", max_rate_rad_s)
        self._dmax = self.max_rate * self.Ts
        self.waves = waves
        self._x0 = np.zeros(4) if x0 is None else _state("x0", x0)
        self.reset()

    # --- public API -----------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """True state [w, q, z, theta] (a copy)."""
        return self._x.copy()

    @property
    def delta(self) -> float:
        """Elevator angle applied over the last step (rad)."""
        return self._delta

    @property
    def last_wave(self) -> np.ndarray:
        """[Z_wave, M_wave] at the start of the last step (a copy)."""
        return self._wave.copy()

    def reset(self, x0=None) -> np.ndarray:
        """Back to t = 0, elevator 0, no faults; state x0 (default: the one given at construction)."""
        if x0 is not None:
            self._x0 = _state("x0", x0)
        self._x = self._x0.copy()
        self.t = 0.0
        self.k = 0
        self._delta = 0.0
        self.faults = 0
        self._wave = np.zeros(2)
        return self.x

    def actuate(self, delta_cmd) -> float:
        """Applied elevator angle for a command: rate limit, then angle limit; non-finite -> hold."""
        try:
            cmd = float(delta_cmd)
        except (TypeError, ValueError):
            cmd = math.nan
        if not math.isfinite(cmd):
            self.faults += 1
            return self._delta
        step = min(max(cmd - self._delta, -self._dmax), self._dmax)
        return min(max(self._delta + step, -self.max_angle), self.max_angle)

    def step(self, delta_cmd) -> np.ndarray:
        """Advance one Ts holding the (limited) command; returns the new true state."""
        self._delta = self.actuate(delta_cmd)
        self._x, self._wave = self._advance(self._x, self.t, self._delta)
        self.k += 1
        self.t = self.k * self.Ts  # no drift from repeated addition
        return self.x

    def _wave_loads(self, t, x) -> np.ndarray:
        return np.zeros(2) if self.waves is None else self.waves.loads(t, x)

    def _advance(self, x, t, delta):  # pragma: no cover - abstract
        raise NotImplementedError


class PaperPlant(_Plant):
    """Eq. (5) with the printed matrices (see the module docstring)."""

    preset = "paper"

    def __init__(self, Ts=0.01, waves=None, x0=None, max_angle_rad=DEFAULT_MAX_ANGLE,
                 max_rate_rad_s=DEFAULT_MAX_RATE, disturbance="physical"):
        if disturbance not in ("physical", "printed"):
            raise BadInput(f"unknown disturbance {disturbance!r} (choose from physical, printed)")
        self.design_model = get_model("paper", Ts)
        self.disturbance = disturbance
        self._D = self.design_model.D if disturbance == "physical" else self.design_model.D_printed
        super().__init__(Ts, waves, x0, max_angle_rad, max_rate_rad_s)

    def _advance(self, x, t, delta):
        w = self._wave_loads(t, x)
        if self.disturbance == "physical":
            return self.design_model.step(x, delta, w), w
        return self.design_model.step(x, delta) + self._D @ w, w


class RemusPlant(_Plant):
    """Continuous nonlinear eq. (1)-(2), RK4 (see the module docstring)."""

    preset = "remus"

    def __init__(self, Ts=0.01, waves=None, x0=None, max_angle_rad=DEFAULT_MAX_ANGLE,
                 max_rate_rad_s=DEFAULT_MAX_RATE, W=None, B=None, substeps=1,
                 coeffs: RemusCoefficients | None = None, U=None, wave_hold=True):
        c = coeffs or RemusCoefficients()
        self.wave_hold = bool(wave_hold)
        self.coeffs = c
        self.design_model = get_model("remus", Ts)
        self.U = self.design_model.U if U is None else check_positive("U", U)
        self.W = c.W if W is None else check_positive("W", W)
        self.B = self.W if B is None else check_positive("B", B)
        if isinstance(substeps, bool) or not isinstance(substeps, numbers.Integral) or substeps < 1:
            raise BadInput(f"substeps must be an integer >= 1, got {substeps!r}")
        self.substeps = int(substeps)

        U = self.U
        N = c.N(U)
        self._n11, self._n12 = N[0, 0], N[0, 1]
        self._n21, self._n22 = N[1, 0], N[1, 1]
        self._Minv = np.linalg.inv(c.M1()[:2, :2])
        self._Zd, self._Md = c.fin_force(U)
        self._Zww, self._Mqq = c.Z_ww, c.M_qq
        self._mzg = c.m * c.zg
        self._WB = self.W - self.B
        self._Ms = -(c.zg * self.W - c.zb * self.B)   # coefficient of sin(theta)
        self._Mc = -(c.xg * self.W - c.xb * self.B)   # coefficient of cos(theta)
        super().__init__(Ts, waves, x0, max_angle_rad, max_rate_rad_s)

    def rhs(self, t: float, x: np.ndarray, delta: float, wave=None) -> tuple[np.ndarray, np.ndarray]:
        """(x_dot, [Z_wave, M_wave]) of eq. (1)-(2) at (t, x) for a held elevator delta.

        ``wave``: the loads to use; None evaluates them at (t, x).
        """
        w, q, _, th = x
        st, ct = math.sin(th), math.cos(th)
        if wave is None:
            wave = self._wave_loads(t, x)
        Fz = (self._n11 * w + self._n12 * q + self._Zww * w * abs(w)
              + self._WB * ct + self._Zd * delta + wave[0])
        Fm = (self._n21 * w + self._n22 * q + self._Mqq * q * abs(q) - self._mzg * w * q
              + self._Ms * st + self._Mc * ct + self._Md * delta + wave[1])
        Mi = self._Minv
        return np.array([Mi[0, 0] * Fz + Mi[0, 1] * Fm,
                         Mi[1, 0] * Fz + Mi[1, 1] * Fm,
                         w * ct - self.U * st,
                         q]), wave

    def _advance(self, x, t, delta):
        h = self.Ts / self.substeps
        wave0 = None
        for i in range(self.substeps):
            ti = t + i * h
            # wave_hold: the load of (t_i, x_i) is held over the RK4 step, as the
            # sampled w(k) of eq. (5); otherwise it is re-evaluated at every stage.
            held = self._wave_loads(ti, x) if self.wave_hold else None
            k1, wv = self.rhs(ti, x, delta, held)
            if wave0 is None:
                wave0 = wv
            k2, _ = self.rhs(ti + h / 2, x + h / 2 * k1, delta, held)
            k3, _ = self.rhs(ti + h / 2, x + h / 2 * k2, delta, held)
            k4, _ = self.rhs(ti + h, x + h * k3, delta, held)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x, wave0


def make_plant(preset: str, *, Ts: float = 0.01, waves=None, x0=None, W=None, B=None,
               max_angle_rad: float = DEFAULT_MAX_ANGLE, max_rate_rad_s: float = DEFAULT_MAX_RATE,
               substeps: int = 1, disturbance: str = "physical", wave_hold: bool = True,
               coeffs: RemusCoefficients | None = None):
    """The plant of a preset (``paper`` | ``remus``), see the module docstring.

    ``wave_hold`` (remus): hold the wave load of (t_k, x_k) over each RK4 step,
    as the sampled disturbance w(k) of eq. (5), so /auv/wave_wrench is exactly
    the load applied; False re-evaluates it at every RK4 stage (4x the cost;
    measured difference on the 60 s Case 2 run: see README).

    ``waves``: None (calm sea), a ``WaveField``, or a ``SeaState`` (then the
    field is built for the preset's surge speed and the REMUS hull).
    ``W``, ``B``, ``substeps``, ``coeffs`` (a perturbed RemusCoefficients: the
    plant only, the design model keeps the nominal ones) apply to ``remus``;
    ``disturbance`` to ``paper``.
    ``substeps`` = RK4 steps per Ts.  Default 1 (10 ms RK4 steps): measured
    on the remus plant held at 5 m under the default sea for 60 s, 10
    substeps change no state component by more than 1.1e-9.
    """
    if preset not in PRESETS:
        raise BadInput(f"unknown preset {preset!r} (choose from {', '.join(PRESETS)})")
    Ts = check_positive("Ts", Ts)
    if isinstance(waves, SeaState):
        waves = WaveField(waves, U=get_model(preset, Ts).U)
    elif waves is not None and not isinstance(waves, WaveField):
        raise BadInput(f"waves must be None, a SeaState or a WaveField, got {waves!r}")
    if preset == "paper":
        if W is not None or B is not None or coeffs is not None:
            raise BadInput(f"W, B and coeffs apply to the remus plant only, got W={W!r}, B={B!r} for preset 'paper'")
        return PaperPlant(Ts, waves, x0, max_angle_rad, max_rate_rad_s, disturbance=disturbance)
    if disturbance != "physical":
        raise BadInput(f"disturbance {disturbance!r} applies to the paper plant only")
    return RemusPlant(Ts, waves, x0, max_angle_rad, max_rate_rad_s, W=W, B=B, substeps=substeps,
                      wave_hold=wave_hold, coeffs=coeffs)
