"""MPC-NMOL controller (section 4 of the paper, eq. 40-69).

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

The shared controller API is in ``base`` and the entry point
``make_controller(kind, model, tuning, **overrides)`` in the package.  Pure numpy (no rclpy).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .base import FEAS_TOL, ControllerBase, StepResult
from .hildreth import QPResult, hildreth, solve_exact
from .linearise import linearise_fast
from .prediction import prediction_matrices
from .tuning import MpcConfig



@dataclass(frozen=True)
class QPInstance:
    """The QP of one step (for cross-checks): min 1/2 u'Eu + u'F s.t. M u <= gamma."""

    E: np.ndarray
    F: np.ndarray
    M: np.ndarray
    gamma: np.ndarray
    u_prev: float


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
        return StepResult(delta=delta, iterations=res.iterations, converged=res.converged,
                          active_constraints=res.active,
                          max_violation=max(res.max_violation, cons.unreachable), fallback=fallback,
                          solve_time_us=(time.perf_counter_ns() - t0) / 1e3, status=status, du=du)
