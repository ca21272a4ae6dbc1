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

from .base import FEAS_TOL, ControllerBase, StepResult, result
from .constraints import unreachable_only
from auv_dive_msgs_py.vehicle.model import g_jacobian_rows, g_rows

from .hildreth import QPResult, _positive, hildreth, hildreth2, pair_vertices, solve_exact, solve_qp2
from .linearise import linearise_fast
from .prediction import BandPrediction, prediction_matrices
from .tuning import MpcConfig

#: Slack of Hildreth's unconstrained check, step (d) (hildreth's default feas_tol).
_UNC_TOL = 1e-12

#: Condition number of E above which Hildreth's dual sweeps stall: such a step goes to the
#: exact solve (``_exact``) without them.  Measured on 30 s runs (seed 0): the NROO's E never
#: above 811 (Cases 1-3), so the goldens and the bench are unchanged; kf-wave near the surface
#: up to 4.8e9, where 1,000 sweeps (up to 110 ms) left the QP unsolved.
HILDRETH_COND_MAX = 1e6
#: Status suffix of a step whose output rows conflict with each other (``_box_only``).
INFEASIBLE_OUTPUTS = "+infeasible-output-bounds"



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
        if config.exact_fallback and config.qp_solver == "hildreth":
            import daqp  # noqa: F401  (0.2 s at first import: at start-up, not in a step)
        self.last_cons = None    # the reduced constraints of the last full-path step
        # fast path (issue 16): fixed parts of eq. (50)-(55), built once
        Np, Nu, p = config.Np, config.Nu, self._C.shape[0]
        self._p = p
        self._band = None
        if BandPrediction.selection(self._C) is not None and self._A.shape == (4, 4):
            band = self._band = BandPrediction(self._A, self._B, self._C, Np, Nu, config.move_block)
            nx = band.nx
            # eq. (56) weights on the output rows of x(1..Np), 0 on the other states and x(0)
            self._qfull = np.zeros(band.n)
            for o, row in enumerate(band.rows):
                self._qfull[nx + row::nx] = self.qvec[o::p]
            # eq. (58)'s products land in fixed buffers (no temporaries)
            self._XTq = np.empty_like(band.XT)
            self._Z = np.empty((Nu + 1, band.Xb.shape[1]))
            # The output rows of eq. (55) at the minimiser: every state of x(0..Np) in one product
            # w XT into a fixed buffer (XT's rows are contiguous: no copy for BLAS, no temporary),
            # then per bounded output (the output's entries of that buffer, y_min, y_max)
            self._w = np.ones(Nu + 1)
            self._x_all = np.empty(band.n)
            # (+ that output's columns of XT, for ``constraints.unreachable_only``)
            self._fast_bounds = [(self._x_all[nx + band.rows[o]::nx], ymin, ymax,
                                  slice(nx + band.rows[o], None, nx))
                                 for (o, ymin, ymax) in self.output_bounds]
        self._A2 = self._A[:2, :2].ravel().tolist()
        self._Gl = self._G.tolist()
        self._theta_rows = [0] + list(range(2, Nu + 1))          # Theta_j's row in BandPrediction.XT
        self._Bl = self._B.tolist()
        self._affine = config.linearisation == "affine"
        self._box_l1 = self.cons.box_l1.tolist()
        self._rate_gamma = [self.du_max] * (2 * Nu)
        self._box_rows = {}          # kept input rows (tuple) -> (rows as pairs, M, index)
        # u(k-1) at least this far inside both input bounds: no input row is kept (``_box``)
        self._box_l1_max = max(self._box_l1)
        self._box_none = None
        if config.guidance_on:       # the depth loop around the MPC's pitch (guidance.py)
            from .guidance import DepthGuidance

            self.guidance = DepthGuidance(self.Ts, config.guidance_kz, config.guidance_kzd,
                                          config.guidance_tau, config.guidance_theta_max_rad,
                                          config.guidance_ki, config.guidance_depth_band)
        # F^ scales B in the prediction; the estimation side sends it (set_fin_gain)
        self.fin_on = bool(config.fin_estimate)

    @property
    def last_qp(self) -> QPInstance | None:
        """The QP of the last solved step (for cross-checks)."""
        if self._last is None or isinstance(self._last, QPInstance):
            return self._last
        E, F, M, gamma, u_prev = self._last          # the fast path keeps floats
        self._last = QPInstance(np.array(E, float), np.array(F, float), M, np.array(gamma, float), u_prev)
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
        B = self._B * self.fin_gain if self.fin_on else self._B      # F^ B (set_fin_gain)
        pred = prediction_matrices(self._Abar, B, self._C, cfg.Np, cfg.Nu, c if use_c else None,
                                  cfg.move_block, v)
        free = pred.Psi @ xhat + pred.Gamma * self.u_prev + pred.offset
        e = free - np.tile(ref, cfg.Np)
        QT = self.qvec[:, None] * pred.Theta
        E = 2.0 * (pred.Theta.T @ QT + self._rI)                 # eq. (58)
        F = 2.0 * (QT.T @ e)
        cons = self.cons.build(pred.Theta, free, self.u_prev)
        return QPInstance(E, F, cons.M, cons.gamma, self.u_prev), cons, pred, free

    def _solve(self, qp: QPInstance, cons) -> QPResult:
        """The full QP (eq. 57-58) by Hildreth (eq. 64-69), the paper's solver, with
        ``exact_fallback``: a QP with output rows is first solved exactly (``_exact``) to learn
        whether it has a solution (none, confirmed by ``_no_solution``: Hildreth would spend its
        whole budget on it; the output rows are left out together, ``_box_only``); a QP
        Hildreth cannot decide (E's condition number above ``HILDRETH_COND_MAX``, or no
        convergence within ``hildreth_max_iter``) takes the exact answer (status
        ``optimal-exact``); the box fallback only if that fails too.  A QP Hildreth solves is Hildreth's."""
        cfg = self.config
        if cfg.qp_solver == "daqp":
            return solve_exact(qp.E, qp.F, qp.M, qp.gamma)
        lam = self.lam_full
        ex = None
        if cfg.exact_fallback and cons.index.size and cons.index[-1] >= self.cons.n_box:
            ex = self._exact(qp.E, qp.F, qp.M, qp.gamma)
            if ex.status == "infeasible" and _no_solution(qp.M, qp.gamma):
                lam[:] = 0.0
                out = self._box_only(qp, cons, 0)
                if out is not None:
                    return out
        if _cond(qp.E) <= HILDRETH_COND_MAX:
            res = hildreth(qp.E, qp.F, qp.M, qp.gamma, lam[cons.index],
                           cfg.hildreth_max_iter, cfg.hildreth_tol, polish=cfg.hildreth_polish)
        else:
            res = None
        lam[:] = 0.0
        if res is not None and res.converged:
            lam[cons.index] = res.lam
            return res
        # multipliers of an unsolved QP are no warm start (an infeasible one's grow without bound)
        if not cfg.exact_fallback:
            return res if res is not None else hildreth(qp.E, qp.F, qp.M, qp.gamma, None,
                                                        cfg.hildreth_max_iter, cfg.hildreth_tol,
                                                        polish=cfg.hildreth_polish)
        sweeps = 0 if res is None else res.iterations
        if ex is None:
            ex = self._exact(qp.E, qp.F, qp.M, qp.gamma)
        if ex.converged and ex.max_violation <= FEAS_TOL:
            return QPResult(ex.u, ex.lam, sweeps + ex.iterations, True, ex.max_violation, ex.active,
                            "optimal-exact")
        if ex.status == "infeasible" and _no_solution(qp.M, qp.gamma):
            out = self._box_only(qp, cons, sweeps)
            if out is not None:
                return out
        if res is not None:
            return res
        # the exact answer violates its rows (DAQP can call that "optimal" at bad conditioning)
        return QPResult(ex.u, ex.lam, ex.iterations, False, ex.max_violation, ex.active,
                        "exact-" + ("inaccurate" if ex.status == "optimal" else ex.status))

    def _exact(self, E, F, M, gamma) -> QPResult:
        """The exact solve of the fallbacks: the KKT candidates for Nu = 2 (``solve_qp2``, no
        iteration), DAQP Jacobi-scaled otherwise."""
        if E.shape[0] == 2:
            return solve_qp2(E, F, M, gamma)
        return solve_exact(E, F, M, gamma, scaled=True)

    def _box_only(self, qp: QPInstance, cons, sweeps: int) -> QPResult | None:
        """Output rows each some move satisfies but not together: left out together, as the
        unreachable ones are (ConstraintBuilder); the exact minimiser over the input/rate box,
        ``_step`` reports the output rows' violation at it.  None if that fails."""
        box = cons.index < self.cons.n_box
        bx = self._exact(qp.E, qp.F, qp.M[box], qp.gamma[box])
        if not (bx.converged and bx.max_violation <= FEAS_TOL):
            return None
        lam_b = np.zeros(len(cons.index))
        lam_b[box] = bx.lam
        return QPResult(bx.u, lam_b, sweeps + bx.iterations, True, bx.max_violation, bx.active,
                        "optimal-exact" + INFEASIBLE_OUTPUTS)

    def _box(self, u_prev: float):
        """(key, rows of M as pairs, M, index, gamma) of the input rows not implied by the rate
        box (eq. 54, the same test as ``ConstraintBuilder.build``) and the rate rows."""
        Nu = self.config.Nu
        lo, hi = u_prev - self.u_min, self.u_max - u_prev
        if lo >= self._box_l1_max and hi >= self._box_l1_max:   # the usual case: rate rows only
            rows = self._box_none
            if rows is None:
                rows = self._box_none = self._box_rows_of(())
            return rows, rows[0], rows[1], rows[2], self._rate_gamma
        l1 = self._box_l1
        keep = tuple(i for i in range(2 * Nu) if l1[i] > (lo if i < Nu else hi))
        rows = self._box_rows_of(keep)
        gamma = [lo if i < Nu else hi for i in keep] + self._rate_gamma
        return rows, rows[0], rows[1], rows[2], gamma

    def _box_rows_of(self, keep: tuple):
        """(rows of M as pairs, M, index) of the kept input rows ``keep`` and the rate rows (cached)."""
        rows = self._box_rows.get(keep)
        if rows is None:
            Nu = self.config.Nu
            idx = np.concatenate([np.array(keep, dtype=np.intp), np.arange(2 * Nu, 4 * Nu)])
            M = np.ascontiguousarray(self.cons.M_box[idx])
            rows = self._box_rows[keep] = (M.tolist(), M, idx)
        return rows

    def _fast(self, xhat: np.ndarray, ref: np.ndarray) -> StepResult | None:
        """The step's QP solved with the input and rate rows only, accepted when its
        minimiser satisfies every output row of eq. (55) (then it is the minimiser of
        the full QP: the relaxed QP is strictly convex and its solution is feasible
        for the smaller set).  None: an output row is violated, the relaxed solve
        did not converge or something is not finite; the caller then takes the full
        path (``build_qp``), which decides the step exactly as before.

        Same maths as ``build_qp`` with fewer numpy calls (per-call overhead, not
        flops, is the cost at this size): the linearisation (eq. 41-44), the load
        terms and the 2x2 Hildreth (eq. 64-69) in Python floats; Theta and the
        free response (eq. 50-51) from one banded solve (``BandPrediction``); E and
        F (eq. 58) from one weighted product of its columns."""
        band = self._band
        if band is None:
            return None
        cfg = self.config
        Nu = cfg.Nu
        up = self.u_prev
        xl = xhat.tolist()
        x1, x2 = xl[0], xl[1]
        G = self._Gl
        j00, j01, j10, j11 = g_jacobian_rows(G, x1, x2)          # eq. (43)-(44)
        a00, a01, a10, a11 = self._A2
        band.set_block(a00 + j00, a01 + j01, a10 + j10, a11 + j11)
        if self._affine:                                         # E4: c = g(x^) - dg/dx x^
            g0, g1 = g_rows(G, x1, x2)
            c = [g0 - (j00 * x1 + j01 * x2), g1 - (j10 * x1 + j11 * x2), 0.0, 0.0]
        else:
            c = [0.0, 0.0, 0.0, 0.0]
        if cfg.disturbance_ff:
            w = self._disturbance(xhat)
            if w is not None:
                c = [ci + wi for ci, wi in zip(c, w.tolist())]
        rz, rth = ref.tolist()
        seq = cb = None
        hook = self.disturbance
        if hook is not None and hook.active:      # the load estimate (disturbance.py)
            cb, th = hook.fast_terms()
            if cb is not None:
                rth = th + rth
            if hook.use_forecast:                # v(i) into the same banded solve
                seq = hook.forcing_sequence(band.order)
        fh = self.fin_gain                                       # F^ B (set_fin_gain)
        gu = up * fh
        B0, B1, B2, B3 = self._Bl                                # (4 states: _band needs them)
        c0, c1, c2, c3 = c
        if cb is None:                                           # B u(k-1) + c every step
            r = [B0 * gu + c0, B1 * gu + c1, B2 * gu + c2, B3 * gu + c3]
        else:                                                    # c + D_p b^
            d0, d1, d2, d3 = cb
            r = [B0 * gu + (c0 + d0), B1 * gu + (c1 + d1), B2 * gu + (c2 + d2), B3 * gu + (c3 + d3)]
        Xb = band.solve(xl, r, fh, seq)
        # rows [Theta_0, y_free, Theta_1..]' Q [Theta_0, y_free, Theta_1.. | output masks]
        XTq = self._XTq
        np.multiply(band.XT, self._qfull, out=XTq)
        Z = np.dot(XTq, Xb, out=self._Z).tolist()
        rr = cfg.r
        if Nu == 2 and self._p == 2:                             # eq. (58) written out
            Z0, Z1, Z2 = Z
            E = [[2.0 * (Z0[0] + rr), 2.0 * Z0[2]], [2.0 * Z2[0], 2.0 * (Z2[2] + rr)]]
            F = [2.0 * (Z0[1] - (rz * Z0[3] + rth * Z0[4])), 2.0 * (Z2[1] - (rz * Z2[3] + rth * Z2[4]))]
            if not math.isfinite(E[0][0] + E[0][1] + E[1][0] + E[1][1] + F[0] + F[1]):
                return None
        else:
            refs = (rz, rth)
            ti = self._theta_rows
            E = [[2.0 * (Z[j][k] + (rr if j == k else 0.0)) for k in ti] for j in ti]
            F = [2.0 * (Z[j][1] - sum(ro * Z[j][Nu + 1 + o] for o, ro in enumerate(refs))) for j in ti]
            if not math.isfinite(sum(map(sum, E)) + sum(F)):
                return None
        key, Ml, M, idx, gamma = self._box(up)
        pending = self._lam_rows
        # warm start: the last fast step's multipliers as they are when it kept the same rows
        lam0 = pending[2] if pending is not None and pending[0] is key else self.lam_full[idx].tolist()
        if Nu == 2 and cfg.qp_solver == "hildreth":
            sol = self._solve_box2(E, F, Ml, gamma, lam0)
        else:
            sol = self._solve_box_n(E, F, M, gamma, lam0)
        if sol is None:
            return None
        du, lam, it, viol, status, active = sol
        if not (viol <= FEAS_TOL and math.isfinite(sum(du))):
            return None
        # predicted outputs at the minimiser: the output rows of eq. (55) must hold
        w = self._w                                              # rows of XT: Theta_0, free, Theta_1..
        w[0] = du[0]
        for j in range(1, Nu):
            w[1 + j] = du[j]
        np.dot(w, band.XT, out=self._x_all)                     # x(0..Np) at the minimiser
        unreachable = 0.0
        for y_o, lo, hi, cols in self._fast_bounds:
            # y_o(k+1..k+Np); the extremes in Python (cheaper here than two numpy reductions; no
            # NaN to miss: a non-finite entry of XT makes Z, hence E or F, non-finite, as 0 * inf
            # and 0 * nan are nan, and that step returned above)
            t = y_o.tolist()
            if not (max(t) <= hi and min(t) >= lo):
                # rows no move satisfies are the full path's to drop: the same minimiser
                v = unreachable_only(band.XT[:, cols], t, lo, hi, self.du_max)
                if v is None:
                    return None
                unreachable = max(unreachable, v)
                self.last_cons = None          # this step's QP is last_qp, box rows only
        # lam_full = 0 but these rows (formed when read, see ControllerBase.lam_full)
        self._lam_rows = (key, idx, [0.0] * len(idx) if lam is None else lam)
        self._last = (E, F, M, gamma, up)
        delta = self._apply(du[0])
        self.u_prev = delta
        self.x_prev = xhat
        if unreachable > FEAS_TOL:
            status += "+unreachable-output-bound"
            viol = max(viol, unreachable)
        return delta, it, active, viol, status, du

    def _solve_box2(self, E, F, M, gamma, lam0):
        """(du, lambda, sweeps, violation, status, active rows) of the box QP for Nu = 2 (hildreth2, E^-1 in
        closed form, step (d) in floats; unsolved in the cap: solve_qp2), or None (E not positive definite)."""
        cfg = self.config
        (e00, e01), (e10, e11) = E
        det = e00 * e11 - e01 * e10
        if not (det > 0.0 and math.isfinite(det)):
            return None
        if not _cond2(e00, e01, e10, e11) <= HILDRETH_COND_MAX:   # -> the full path (exact solve)
            return None
        i00, i01, i10, i11 = e11 / det, -e01 / det, -e10 / det, e00 / det
        f0, f1 = F
        eta0 = -(i00 * f0 + i01 * f1)
        eta1 = -(i10 * f0 + i11 * f1)
        for (m0, m1), g in zip(M, gamma):
            if not (m0 * eta0 + m1 * eta1 <= g + _UNC_TOL):
                break
        else:                                                    # step (d)
            return [eta0, eta1], None, 0, 0.0, "unconstrained", 0
        u0, u1, lam, it, conv, viol = hildreth2((i00, i01, i10, i11), (eta0, eta1), M, gamma, lam0,
                                                cfg.hildreth_max_iter, cfg.hildreth_tol, cfg.hildreth_polish)
        if conv:
            return [u0, u1], lam, it, viol, "optimal", sum(map(_positive, lam))
        # exact here, not the full path's rebuild and second sweeps (seed 74: p99 1.02 -> 0.60 ms)
        ex = solve_qp2(*map(np.array, (E, F, M, gamma))) if cfg.exact_fallback else None
        if ex is None or not (ex.converged and ex.max_violation <= FEAS_TOL):
            return None
        return ex.u.tolist(), ex.lam.tolist(), it, ex.max_violation, "optimal-exact", int(np.sum(ex.lam > 0))

    def _solve_box_n(self, E, F, M, gamma, lam0):
        """The same for Nu != 2: ``hildreth`` (or DAQP) on numpy arrays."""
        cfg = self.config
        E, F, g = np.array(E), np.array(F), np.array(gamma)
        if cfg.qp_solver == "daqp":
            res = solve_exact(E, F, M, g)
        else:
            try:
                Einv = np.linalg.inv(E)
            except np.linalg.LinAlgError:
                return None
            res = hildreth(E, F, M, g, np.array(lam0), cfg.hildreth_max_iter, cfg.hildreth_tol,
                           Einv=Einv, polish=cfg.hildreth_polish)
        if not res.converged:
            return None
        return res.u.tolist(), res.lam.tolist(), res.iterations, res.max_violation, res.status, res.active

    def _step(self, x: np.ndarray, ref: np.ndarray, t0: int) -> StepResult:
        if not self.reference:
            out = self._fast(x, ref)
            if out is not None:
                delta, it, active, viol, status, du = out
                # du is a new list: asarray makes the new array (cheaper than np.array here)
                return result(delta, it, True, active, viol, None,
                              (time.perf_counter_ns() - t0) / 1e3, status, np.asarray(du))
        qp, cons, _pred, _free = self.build_qp(x, ref)
        self.last_qp, self.last_cons = qp, cons
        if not (np.all(np.isfinite(qp.E)) and np.all(np.isfinite(qp.F))
                and np.all(np.isfinite(qp.M)) and np.all(np.isfinite(qp.gamma))):
            # overflow in the prediction (state far outside the model's range)
            return self._hold(t0, "nonfinite-qp")
        try:
            res = self._solve(qp, cons)
        except np.linalg.LinAlgError:
            return self._hold(t0, "singular-qp")
        unreachable = cons.unreachable
        if res.status.endswith(INFEASIBLE_OUTPUTS):     # output rows _solve left out (_box_only)
            unreachable = max(unreachable, float(np.max(qp.M @ res.u - qp.gamma, initial=0.0)))
        return self._finish(x, res, unreachable, t0)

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


def _cond2(e00: float, e01: float, e10: float, e11: float) -> float:
    """Condition number of the symmetric part of [[e00, e01], [e10, e11]] from its eigenvalues
    in closed form (inf unless positive definite)."""
    h = 0.5 * (e00 + e11)
    # hypot, not a sum of squares: a diverging loop (the printed tuning on the remus plant)
    # gives entries near 1e200, whose squares overflow
    rt = math.hypot(0.5 * (e00 - e11), 0.5 * (e01 + e10))
    return (h + rt) / (h - rt) if h - rt > 0.0 else math.inf


def _cond(E: np.ndarray) -> float:
    """Condition number of the symmetric part of E (inf unless positive definite); 2 x 2 (Nu = 2)
    by ``_cond2``, as the fast path does: eigvalsh costs ~10 us a full-path step."""
    if E.shape == (2, 2):
        return _cond2(float(E[0, 0]), float(E[0, 1]), float(E[1, 0]), float(E[1, 1]))
    ev = np.linalg.eigvalsh(0.5 * (E + E.T))
    return float(ev[-1] / ev[0]) if ev[0] > 0.0 else math.inf


def _no_solution(M: np.ndarray, gamma: np.ndarray, tol: float = FEAS_TOL) -> bool:
    """True when no u satisfies M u <= gamma + tol (to confirm an "infeasible" verdict).

    Two variables (Nu = 2, the default) with the rate rows present: the set is a bounded
    polygon, nonempty iff some intersection of two rows' lines satisfies every row, so the
    pairs are enumerated (exact, a few tens of us).  Otherwise an LP (HiGHS)."""
    m, n = M.shape
    if n == 2 and m >= 2:
        P = pair_vertices(M, gamma).T                       # (2, pairs)
        if P.size == 0:
            return True
        slack = M @ P - gamma[:, None]                      # (rows, pairs)
        scale = 1.0 + np.abs(gamma)[:, None]
        return not bool(np.any(np.all(slack <= tol * scale, axis=0)))
    from scipy.optimize import linprog

    r = linprog(np.zeros(n), A_ub=M, b_ub=gamma, bounds=[(None, None)] * n, method="highs")
    return r.status == 2
