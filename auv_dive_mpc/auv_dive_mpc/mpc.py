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

import math
import time
from dataclasses import dataclass

import numpy as np

from .base import FEAS_TOL, ControllerBase, StepResult
from .hildreth import QPResult, hildreth, hildreth2, solve_exact
from .linearise import linearise_fast
from .prediction import output_powers, prediction_matrices, ramp_matrix
from .tuning import MpcConfig

#: Slack of Hildreth's unconstrained check, step (d) (hildreth's default feas_tol).
_UNC_TOL = 1e-12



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

    def __init__(self, model, config: MpcConfig, reference: bool = False):
        """``reference=True``: every step through ``build_qp`` and the full constraint
        builder (the pre-issue-16 path, kept for the equality tests)."""
        super().__init__(model, config)
        pm = self.pmodel
        self._A = np.array(pm.A)
        self._B = np.array(pm.B)
        self._C = np.array(pm.C)
        self._G = np.array(pm.g_coeffs)
        self._Abar = np.empty((4, 4))
        self._c = np.zeros(4)
        self._rI = config.r * np.eye(config.Nu)
        self.reference = bool(reference)
        self._last = None
        # fast path (issue 16): fixed parts of eq. (50)-(55), built once
        Np, Nu, p = config.Np, config.Nu, self._C.shape[0]
        self._p = p
        self._S = ramp_matrix(Np, Nu, config.move_block)          # Theta = S h (eq. 51)
        self._V = np.zeros((4, 3))                                # columns [x^, B, c]
        self._V[:, 1] = self._B
        self._qv = self.qvec.reshape(Np, p)
        lo = np.full(p, -np.inf)
        hi = np.full(p, np.inf)
        for (o, ymin, ymax) in self.output_bounds:
            lo[o], hi[o] = ymin, ymax
        self._ylo, self._yhi = lo, hi
        self._box_l1 = self.cons.box_l1.tolist()
        self._box_rows = {}          # kept input rows (tuple) -> (M, index)

    @property
    def last_qp(self) -> QPInstance | None:
        """The QP of the last solved step (for cross-checks)."""
        if self._last is None or isinstance(self._last, QPInstance):
            return self._last
        self._last = QPInstance(*self._last)
        return self._last

    @last_qp.setter
    def last_qp(self, qp) -> None:
        self._last = qp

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

    def _box(self, u_prev: float):
        """(M, gamma, index) of the input rows not implied by the rate box, and the rate rows."""
        Nu = self.config.Nu
        g_in = [u_prev - self.u_min] * Nu + [self.u_max - u_prev] * Nu
        keep = tuple(i for i in range(2 * Nu) if self._box_l1[i] > g_in[i])
        rows = self._box_rows.get(keep)
        if rows is None:
            idx = np.concatenate([np.array(keep, dtype=np.intp), np.arange(2 * Nu, 4 * Nu)])
            rows = self._box_rows[keep] = (np.ascontiguousarray(self.cons.M_box[idx]), idx)
        gamma = np.array([g_in[i] for i in keep] + [self.du_max] * (2 * Nu))
        return rows[0], gamma, rows[1]

    def _fast(self, xhat: np.ndarray, ref: np.ndarray) -> QPResult | None:
        """The step's QP solved with the input and rate rows only, accepted when its
        minimiser satisfies every output row of eq. (55) (then it is the minimiser of
        the full QP: the relaxed QP is strictly convex and its solution is feasible
        for the smaller set).  None: an output row is violated, the relaxed solve
        did not converge or something is not finite; the caller then takes the full
        path (``build_qp``), which decides the step exactly as before.

        Same maths as ``build_qp``: C Abar^l by doubling, one product with
        [x^, B, c] gives Psi x^, the Markov parameters h and the offset terms;
        Theta = S h with the fixed ramp matrix S (``prediction.ramp_matrix``)."""
        cfg = self.config
        Np, Nu, p = cfg.Np, cfg.Nu, self._p
        Abar, c = self._Abar, self._c
        linearise_fast(self._A, self._G, xhat, cfg.linearisation, Abar, c)
        use_c = cfg.linearisation == "affine"
        if cfg.disturbance_ff:
            w = self._disturbance(xhat)
            if w is not None:
                c = c + w
            use_c = True
        v = None
        hook = self.disturbance
        if hook is not None and hook.active:
            cb = hook.bias_term()
            if cb is not None:
                c = (c if use_c else np.zeros(4)) + cb
                use_c = True
            v = hook.output_response(Abar, self._C)
            ref = hook.reference(ref)
        V = self._V
        V[:, 0] = xhat
        V[:, 2] = c if use_c else 0.0
        W = output_powers(Abar, self._C, Np + 1) @ V             # (Np+1, p, 3)
        h = W[:Np, :, 1]                                         # C Abar^l B
        yf = W[1:, :, 0] + np.cumsum(h * self.u_prev + W[:Np, :, 2], axis=0)   # free response
        if v is not None:
            yf = yf + v.reshape(Np, p)
        Tf = self._S @ h                                         # (Nu Np, p)
        Tf = Tf.reshape(Nu, Np * p)                              # row j: column j of Theta
        QT = Tf * self.qvec
        E = 2.0 * (Tf @ QT.T + self._rI)                         # eq. (58)
        F = 2.0 * (QT @ (yf - ref).reshape(Np * p))
        if not math.isfinite(float(E.sum() + F.sum())):
            return None
        M, gamma, idx = self._box(self.u_prev)
        res = self._solve_box(E, F, M, gamma, idx)
        if res is None or not res.converged or res.max_violation > FEAS_TOL:
            return None
        y = yf.reshape(Np * p) + res.u @ Tf                      # predicted outputs at the minimiser
        y = y.reshape(Np, p)
        if not ((y >= self._ylo).all() and (y <= self._yhi).all()):
            return None
        lam = self.lam_full
        lam[:] = 0.0
        lam[idx] = res.lam
        self._last = (E, F, M, gamma, self.u_prev)
        return res

    def _solve_box(self, E, F, M, gamma, idx) -> QPResult | None:
        """Hildreth on the box QP; E^-1 in closed form for Nu = 2, step (d) in floats."""
        cfg = self.config
        if cfg.qp_solver == "daqp":
            return solve_exact(E, F, M, gamma)
        if cfg.Nu == 2:
            e00, e01, e10, e11 = E.ravel().tolist()
            det = e00 * e11 - e01 * e10
            if not (det > 0.0 and math.isfinite(det)):
                return None
            i00, i01, i10, i11 = e11 / det, -e01 / det, -e10 / det, e00 / det
            f0, f1 = F.tolist()
            eta0 = -(i00 * f0 + i01 * f1)
            eta1 = -(i10 * f0 + i11 * f1)
            for (m0, m1), g in zip(M.tolist(), gamma.tolist()):
                if not (m0 * eta0 + m1 * eta1 <= g + _UNC_TOL):
                    break
            else:                                                # step (d)
                return QPResult(np.array([eta0, eta1]), np.zeros(len(gamma)), 0, True, 0.0, 0,
                                "unconstrained")
            Ml, gl = M.tolist(), gamma.tolist()
            u0, u1, lam, it, conv, viol = hildreth2(
                (i00, i01, i10, i11), (eta0, eta1), Ml, gl, self.lam_full[idx].tolist(),
                cfg.hildreth_max_iter, cfg.hildreth_tol, cfg.hildreth_polish)
            lam_a = np.array(lam)
            return QPResult(np.array([u0, u1]), lam_a, it, conv, viol,
                            sum(1 for x in lam if x > 0.0), "optimal" if conv else "max-iter")
        else:
            Einv = np.linalg.inv(E)
        return hildreth(E, F, M, gamma, self.lam_full[idx], cfg.hildreth_max_iter, cfg.hildreth_tol,
                        Einv=Einv, polish=cfg.hildreth_polish)

    def _step(self, x: np.ndarray, ref: np.ndarray, t0: int) -> StepResult:
        if not self.reference:
            res = self._fast(x, ref)
            if res is not None:
                return self._finish(x, res, 0.0, t0)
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
        return self._finish(x, res, cons.unreachable, t0)

    def _finish(self, x, res: QPResult, unreachable: float, t0: int) -> StepResult:
        du = res.u
        fallback = None
        if not res.converged or res.max_violation > FEAS_TOL or not np.all(np.isfinite(du)):
            du = self.cons.box_clip(du, self.u_prev)
            fallback = "qp-" + res.status if res.status != "optimal" else "qp-infeasible-result"
        status = res.status
        if unreachable > FEAS_TOL:
            status += "+unreachable-output-bound"
        delta = self._apply(float(du[0]))
        self.u_prev = delta
        self.x_prev = x
        return StepResult(delta=delta, iterations=res.iterations, converged=res.converged,
                          active_constraints=res.active,
                          max_violation=max(res.max_violation, unreachable), fallback=fallback,
                          solve_time_us=(time.perf_counter_ns() - t0) / 1e3, status=status, du=du)
