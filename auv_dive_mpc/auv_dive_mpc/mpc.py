"""MPC-NMOL controller (section 4 of the paper, eq. 40-69) and the shared API.

Per sample k (steps (b)-(f) of section 4.4):
  1. linearise the design model (resampled to the prediction step Tp) at x^(k)
     (eq. 41-44, E13), printed or affine form (E4);
  2. optional disturbance feed-forward: the one-step model error of eq. (46) at
     Ts, scaled to a per-Tp increment and added to the constant term (E7);
  3. Psi, Gamma, Theta (eq. 50-51), cost E, F (eq. 56-58, E14), constraints
     (eq. 52-55, E9, E11);
  4. Hildreth (eq. 64-69, E12) warm-started with the previous multipliers, or
     DAQP; post-solve feasibility check, fallback = clip to the input/rate box;
  5. apply delta(k) = delta(k-1) + du_0 Ts/Tp (a ramp toward the first planned
     level; for Tp = Ts exactly eq. (49)), guarded to the input and rate limits.

``make_controller(kind, model, tuning, **overrides)`` is the entry point used by
the in-process runner and the ROS node.  Pure numpy (no rclpy).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from auv_dive_msgs_py.errors import BadInput

from .constraints import ConstraintBuilder
from .hildreth import QPResult, hildreth, solve_exact
from .linearise import linearise_fast
from .prediction import prediction_matrices
from .tuning import MpcConfig, resolve_tuning

#: Post-solve feasibility tolerance on M du <= gamma (rad or m).
FEAS_TOL = 1e-7
KINDS = ("mpc-nmol", "nmpc")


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


@dataclass(frozen=True)
class QPInstance:
    """The QP of one step (for cross-checks): min 1/2 u'Eu + u'F s.t. M u <= gamma."""

    E: np.ndarray
    F: np.ndarray
    M: np.ndarray
    gamma: np.ndarray
    u_prev: float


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
        bounds = [(1, config.theta_min_rad, config.theta_max_rad)]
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
        self.disturbance = None    # a disturbance.DisturbanceHook (attach_load_model)
        self.reset()

    def attach_load_model(self, load) -> None:
        """Use the observer's load estimate (``set_disturbance``) as configured by
        ``offset_free`` / ``disturbance_forecast`` (disturbance.py)."""
        from .disturbance import DisturbanceHook

        c = self.config
        self.disturbance = DisturbanceHook(self.model, self.pmodel, load, c.Np, bias=c.offset_free,
                                           forecast=c.disturbance_forecast)

    def set_disturbance(self, d) -> None:
        """The load states d^(k) for the next step (None: no estimate this sample)."""
        if self.disturbance is not None:
            self.disturbance.set(d)

    def reset(self) -> None:
        """Forget the past: u(k-1) = 0 (E14), cold multipliers, no disturbance estimate."""
        self.u_prev = 0.0
        self.x_prev = None
        self.lam_full = np.zeros(self.cons.n_full)
        self.du_prev = None

    # ---- helpers ---------------------------------------------------------
    def _check_ref(self, ref) -> np.ndarray:
        r = np.asarray(ref, dtype=float).reshape(-1)
        if r.shape != (2,) or not np.all(np.isfinite(r)):
            raise BadInput(f"reference must be two finite numbers [z_ref, theta_ref], got {ref!r}")
        c = self.config
        if not (c.theta_min_rad <= r[1] <= c.theta_max_rad):
            raise BadInput(f"theta_ref {r[1]:.6g} rad outside the pitch bounds [{c.theta_min_rad:.6g}, {c.theta_max_rad:.6g}]")
        if (c.z_min is not None and r[0] < c.z_min) or (c.z_max is not None and r[0] > c.z_max):
            raise BadInput(f"z_ref {r[0]:.6g} m outside the depth bounds [{c.z_min}, {c.z_max}]")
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
        ref = self._check_ref(ref)
        x = np.asarray(xhat, dtype=float).reshape(-1)
        if x.shape != (4,) or not np.all(np.isfinite(x)):
            self.x_prev = None
            return self._hold(t0, "nonfinite-state")
        return self._step(x, ref, t0)

    def _hold(self, t0: int, reason: str) -> StepResult:
        d = self._apply(0.0)
        self.u_prev = d
        return StepResult(d, 0, False, 0, 0.0, reason, (time.perf_counter_ns() - t0) / 1e3,
                          reason, None)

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


class MpcNmol(ControllerBase):
    """MPC with nonlinear-model online linearisation (section 4)."""

    kind = "mpc-nmol"

    def __init__(self, model, config: MpcConfig):
        super().__init__(model, config)
        pm = self.pmodel
        self._A = np.array(pm.A)
        self._B = np.array(pm.B)
        self._C = np.array(pm.C)
        self._G = np.array(pm.g_coeffs)
        self._Abar = np.empty((4, 4))
        self._c = np.zeros(4)
        self._rI = config.r * np.eye(config.Nu)
        self.last_qp: QPInstance | None = None

    def build_qp(self, xhat: np.ndarray, ref: np.ndarray):
        """(QPInstance, constraints, prediction, free response) at x^(k)."""
        cfg = self.config
        linearise_fast(self._A, self._G, xhat, cfg.linearisation, self._Abar, self._c)
        c = self._c
        if cfg.disturbance_ff:
            w = self._disturbance(xhat)
            if w is not None:
                c = c + w
        use_c = cfg.linearisation == "affine" or cfg.disturbance_ff
        v = None
        hook = self.disturbance
        if hook is not None and hook.active:      # the load estimate (disturbance.py)
            cb = hook.bias_term()
            if cb is not None:
                c = (c if use_c else np.zeros(4)) + cb
                use_c = True
            v = hook.output_response(self._Abar, self._C)
            ref = hook.reference(ref)
        pred = prediction_matrices(self._Abar, self._B, self._C, cfg.Np, cfg.Nu, c if use_c else None,
                                  cfg.move_block, v)
        free = pred.Psi @ xhat + pred.Gamma * self.u_prev + pred.offset
        e = free - np.tile(ref, cfg.Np)
        QT = self.qvec[:, None] * pred.Theta
        E = 2.0 * (pred.Theta.T @ QT + self._rI)                 # eq. (58)
        F = 2.0 * (QT.T @ e)
        cons = self.cons.build(pred.Theta, free, self.u_prev)
        return QPInstance(E, F, cons.M, cons.gamma, self.u_prev), cons, pred, free

    def _solve(self, qp: QPInstance, cons) -> QPResult:
        cfg = self.config
        if cfg.qp_solver == "daqp":
            return solve_exact(qp.E, qp.F, qp.M, qp.gamma)
        res = hildreth(qp.E, qp.F, qp.M, qp.gamma, self.lam_full[cons.index],
                       cfg.hildreth_max_iter, cfg.hildreth_tol, polish=cfg.hildreth_polish)
        lam = self.lam_full
        lam[:] = 0.0
        if res.converged:              # multipliers of an infeasible QP grow without bound: no warm start
            lam[cons.index] = res.lam
        return res

    def _step(self, x: np.ndarray, ref: np.ndarray, t0: int) -> StepResult:
        qp, cons, _pred, _free = self.build_qp(x, ref)
        self.last_qp = qp
        if not (np.all(np.isfinite(qp.E)) and np.all(np.isfinite(qp.F))
                and np.all(np.isfinite(qp.M)) and np.all(np.isfinite(qp.gamma))):
            # overflow in the prediction (state far outside the model's range)
            return self._hold(t0, "nonfinite-qp")
        try:
            res = self._solve(qp, cons)
        except np.linalg.LinAlgError:
            return self._hold(t0, "singular-qp")
        du = res.u
        fallback = None
        if not res.converged or res.max_violation > FEAS_TOL or not np.all(np.isfinite(du)):
            du = self.cons.box_clip(du, self.u_prev)
            fallback = "qp-" + res.status if res.status != "optimal" else "qp-infeasible-result"
        status = res.status
        if cons.unreachable > FEAS_TOL:
            status += "+unreachable-output-bound"
        delta = self._apply(float(du[0]))
        self.u_prev = delta
        self.x_prev = x
        return StepResult(delta, res.iterations, res.converged, res.active,
                          max(res.max_violation, cons.unreachable), fallback,
                          (time.perf_counter_ns() - t0) / 1e3, status, du)


def make_controller(kind: str, model, tuning="default", **overrides):
    """A controller of ``kind`` ("mpc-nmol" | "nmpc") on the design ``model``.

    ``tuning`` is a name in ``TUNINGS`` ("default", "paper") or an MpcConfig;
    ``overrides`` replace fields of it (validated, BadInput on bad values).
    """
    cfg = resolve_tuning(tuning)
    if overrides:
        cfg = cfg.with_overrides(**overrides)
    if kind == "mpc-nmol":
        return MpcNmol(model, cfg)
    if kind == "nmpc":
        from .nmpc import Nmpc
        return Nmpc(model, cfg)
    raise BadInput(f"unknown controller {kind!r} (choose from {', '.join(KINDS)})")
