"""The API every controller shares (MPC-NMOL, NMPC): StepResult and ControllerBase.

``ControllerBase`` holds the configuration, u(k-1), the input/rate limits, the
reference check and the guards of ``step`` (a non-finite estimate holds the
command); a controller implements ``_step(x, ref, t0)``.  Public state a caller
may use: ``u_prev``, ``reset(u_prev=...)``, ``check_reference``,
``hold``, ``set_past``.  Pure numpy.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import numpy as np

from auv_dive_msgs_py.scenario.errors import BadInput

from .constraints import FEAS_TOL, ConstraintBuilder
from .tuning import MpcConfig

__all__ = ['ControllerBase', 'StepResult', 'FEAS_TOL', 'result']

# the native float64 dtype: an identity test is cheaper than dtype == np.float64 (another
# byte order fails it and takes the general conversion, which gives the same numbers)
_F64 = np.dtype(np.float64)



def _all_finite(values) -> bool:
    """Every float of a short list finite (cheaper than np.all(np.isfinite(.)) at this size)."""
    isf = math.isfinite
    for v in values:
        if not isf(v):
            return False
    return True


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one controller step returns (the runner and the node read this)."""

    delta: float                 # command for [t_k, t_k+1), rad
    iterations: int
    converged: bool
    active_constraints: int
    max_violation: float
    fallback: str | None
    solve_time_us: float
    status: str
    du: np.ndarray | None = None     # planned increments per prediction step


_new_result = object.__new__
# the slot descriptors of StepResult's fields, in field order: setting them directly skips the
# frozen dataclass's per-field object.__setattr__ (the controller's per-step result, ``result``)
_RESULT_SLOTS = tuple(StepResult.__dict__[f].__set__ for f in StepResult.__slots__)
assert StepResult.__slots__ == tuple(f.name for f in fields(StepResult))


def result(delta: float, iterations: int, converged: bool, active: int, max_violation: float,
           fallback, solve_time_us: float, status: str, du=None) -> StepResult:
    """``StepResult(...)`` of these fields (positional, in field order), built faster."""
    r = _new_result(StepResult)
    s0, s1, s2, s3, s4, s5, s6, s7, s8 = _RESULT_SLOTS
    s0(r, delta)
    s1(r, iterations)
    s2(r, converged)
    s3(r, active)
    s4(r, max_violation)
    s5(r, fallback)
    s6(r, solve_time_us)
    s7(r, status)
    s8(r, du)
    return r


class ControllerBase:
    """Shared bookkeeping: config, u(k-1), limits, reference checks, result."""

    kind = "base"

    def __init__(self, model, config: MpcConfig):
        self.config = config
        self.model = model
        self.Ts = float(model.Ts)
        self.Tp = float(config.prediction_step(self.Ts))
        if self.Tp < self.Ts * (1 - 1e-12):
            raise BadInput(f"Tp ({self.Tp}) must be >= the control period Ts ({self.Ts})")
        self.pmodel = model if abs(self.Tp - self.Ts) < 1e-15 else model.resampled(self.Tp)
        self.ramp = self.Ts / self.Tp
        self.u_min = -config.delta_max_rad
        self.u_max = config.delta_max_rad
        self.du_max = config.rate_max_rad_s * self.Tp      # per prediction step (E9)
        self.du_max_ctrl = config.rate_max_rad_s * self.Ts  # per control step
        bounds = [] if config.theta_min_rad is None else [(1, config.theta_min_rad, config.theta_max_rad)]
        if config.z_min is not None or config.z_max is not None:
            bounds.append((0, -1e6 if config.z_min is None else config.z_min,
                           1e6 if config.z_max is None else config.z_max))
        self.output_bounds = bounds
        Np = config.Np
        q = np.tile([config.q_depth, config.q_pitch], Np)
        q[-2:] *= config.terminal_weight
        self.qvec = q
        self.cons = ConstraintBuilder(Np, config.Nu, self.du_max, self.u_min, self.u_max, bounds,
                                      config.move_block)
        self._ref_ok = None        # (config, [z, theta]) of the last reference check_reference passed
        self.disturbance = None    # a disturbance.DisturbanceHook (attach_load_model)
        # F^ scales B in the prediction (MpcNmol with config.fin_estimate); the estimate is the
        # estimation side's (auv_dive_observer.fin_effectiveness), taken with set_fin_gain
        self.fin_on = False
        self.guidance = None       # a guidance.DepthGuidance (MpcNmol, config.guidance_on)
        self.reset()

    def attach_load_model(self, load) -> None:
        """Use the observer's load estimate (``set_disturbance``) as configured by
        ``offset_free`` / ``disturbance_forecast`` (disturbance.py)."""
        from .disturbance import DisturbanceHook

        c = self.config
        self.disturbance = DisturbanceHook(self.model, self.pmodel, load, c.Np, bias=c.offset_free,
                                           forecast=c.disturbance_forecast, bias_tau=c.bias_tau,
                                           zeta_scale=c.forecast_zeta_scale)

    def set_disturbance(self, d) -> None:
        """The load states d^(k) for the next step (None: no estimate this sample)."""
        if self.disturbance is not None:
            self.disturbance.set(d)

    def reset(self, u_prev: float = 0.0) -> None:
        """Forget the past: cold multipliers, no disturbance estimate, u(k-1) = ``u_prev``
        clipped to the input box (0 by default, E14; a controller restarted in a
        running loop passes the command the plant holds)."""
        u = float(u_prev)
        self.u_prev = min(max(u, self.u_min), self.u_max) if math.isfinite(u) else 0.0
        self.x_prev = None
        self.lam_full = np.zeros(self.cons.n_full)
        self.du_prev = None
        self._fin = 1.0
        if self.guidance is not None:
            self.guidance.reset()
        if self.disturbance is not None:
            self.disturbance.reset()

    @property
    def fin_gain(self) -> float:
        """F^: the prediction's input matrix is F^ B (eq. 50-51); 1 without the estimate,
        after a reset and until the estimation side sends one."""
        return self._fin

    def set_fin_gain(self, F) -> None:
        """F^ from the estimation side (auv_dive_observer.fin_effectiveness: the observer's,
        or the truth's, once per loop; ``RunLog.fin_gain`` in process, the
        ``contract.FIN_GAIN`` joint of /auv/disturbance_state in the graph).  This controller
        has no estimate of its own.  Ignored without the fin estimate (``config.fin_estimate``
        off); None (none sent: a bag from before F^ travelled) is F^ = 1; a value that is not
        a positive finite number keeps the last one."""
        if not self.fin_on:
            return
        if F is None:
            self._fin = 1.0
            return
        F = float(F)
        if math.isfinite(F) and F > 0.0:
            self._fin = F

    def forget_history(self) -> None:
        """The next estimate does not follow the last one (samples were missed): drop
        x^(k-1); u(k-1), the warm start and F^ stay."""
        self.x_prev = None
        if self.guidance is not None:
            self.guidance.forget_history()

    # The multipliers of the last solve, warm start of the next (eq. 64-69).  The fast path
    # of MpcNmol keeps those of its few rows as a list and forms the full vector only when
    # something reads it (``_lam_rows``: (key, row indices, multipliers) or None).
    @property
    def lam_full(self) -> np.ndarray:
        pending = self._lam_rows
        if pending is not None:
            lf = np.zeros(self.cons.n_full)
            lf[pending[1]] = pending[2]
            self._lam_full = lf
            self._lam_rows = None
        return self._lam_full

    @lam_full.setter
    def lam_full(self, value) -> None:
        self._lam_full = value
        self._lam_rows = None

    def set_past(self, u_prev: float, x_prev=None) -> None:
        """Replace u(k-1) and x^(k-1) without touching the warm start (replaying a record)."""
        self.u_prev = float(u_prev)
        self.x_prev = None if x_prev is None else np.asarray(x_prev, float)

    def hold(self, reason: str = "hold") -> StepResult:
        """delta(k) = delta(k-1) inside the input box, no solve (0 if u(k-1) is not finite).

        Forgets the disturbance estimate, which would span the held samples."""
        up = self.u_prev
        u = float(min(max(up, self.u_min), self.u_max)) if math.isfinite(up) else 0.0
        self.u_prev = u
        self.x_prev = None
        if self.guidance is not None:
            self.guidance.forget_history()
        return StepResult(delta=u, iterations=0, converged=False, active_constraints=0,
                          max_violation=0.0, fallback=reason, solve_time_us=0.0, status=reason)

    # ---- helpers ---------------------------------------------------------
    def check_reference(self, ref) -> np.ndarray:
        """[z_ref, theta_ref] as floats inside this tuning's output bounds, or BadInput."""
        if type(ref) is np.ndarray and ref.dtype is _F64 and ref.shape == (2,):
            r = ref                  # what asarray/reshape would return (the same numbers)
        else:
            r = np.asarray(ref, dtype=float).reshape(-1)
            if r.shape != (2,):
                raise BadInput(f"reference must be two finite numbers [z_ref, theta_ref], got {ref!r}")
        zt = r.tolist()
        ok = self._ref_ok
        if ok is not None and ok[1] == zt and ok[0] is self.config:
            return r                 # checked last time against these bounds (a fixed set point)
        z, th = zt
        # checks in floats: np.isfinite/np.all cost more than the rest of this check
        if not (math.isfinite(z) and math.isfinite(th)):
            raise BadInput(f"reference must be two finite numbers [z_ref, theta_ref], got {ref!r}")
        c = self.config
        if c.theta_min_rad is not None and not (c.theta_min_rad <= th <= c.theta_max_rad):
            raise BadInput(f"theta_ref {th:.6g} rad outside the pitch bounds [{c.theta_min_rad:.6g}, {c.theta_max_rad:.6g}]")
        if (c.z_min is not None and z < c.z_min) or (c.z_max is not None and z > c.z_max):
            raise BadInput(f"z_ref {z:.6g} m outside the depth bounds [{c.z_min}, {c.z_max}]")
        self._ref_ok = (c, zt)
        return r

    def _apply(self, du0: float) -> float:
        """delta(k) = delta(k-1) + du_0 Ts/Tp, guarded to the input and rate limits."""
        up = self.u_prev
        d = up + du0 * self.ramp
        lo = max(self.u_min, up - self.du_max_ctrl)
        hi = min(self.u_max, up + self.du_max_ctrl)
        if lo > hi:            # u(k-1) outside the bounds (config change): move toward them
            lo = hi = min(max(up, self.u_min), self.u_max)
        if not math.isfinite(d):
            d = up
        return min(max(d, lo), hi)

    def step(self, xhat, ref) -> StepResult:
        """u(k) for the estimate x^(k) and reference [z_ref, theta_ref] (section 4.4).

        Shared guards: the reference is checked against the output bounds, and a
        non-finite estimate holds the previous command (fallback "nonfinite-state").
        """
        t0 = time.perf_counter_ns()
        ref = self.check_reference(ref)
        if type(xhat) is np.ndarray and xhat.dtype is _F64 and xhat.ndim == 1:
            x = xhat                 # asarray/reshape would give a view of the same numbers
        else:
            x = np.asarray(xhat, dtype=float).reshape(-1)
        xl = x.tolist()
        if len(xl) != 4 or not _all_finite(xl):
            self.x_prev = None
            if self.guidance is not None:
                self.guidance.forget_history()
            return self._hold(t0, "nonfinite-state")
        g = self.guidance
        if g is not None:                  # the depth loop's pitch (guidance.py)
            zr, thr = ref.tolist()
            ref = np.array([zr, thr + g.theta_d(xl[2], zr)])
        return self._step(x, ref, t0)

    def _hold(self, t0: int, reason: str) -> StepResult:
        d = self._apply(0.0)
        self.u_prev = d
        return StepResult(delta=d, iterations=0, converged=False, active_constraints=0,
                          max_violation=0.0, fallback=reason,
                          solve_time_us=(time.perf_counter_ns() - t0) / 1e3, status=reason)

    def _disturbance(self, xhat: np.ndarray) -> np.ndarray | None:
        """Eq. (46): one-step model error at Ts, as a per-Tp increment (E7)."""
        if self.x_prev is None:
            return None
        m = self.model
        xp = self.x_prev
        if self.config.linearisation == "printed":
            pred = (m.A + m.g_jacobian(xp)) @ xp + m.B * self.u_prev
        else:
            pred = m.step(xp, self.u_prev)
        return (xhat - pred) * (self.Tp / self.Ts)
