"""NMPC baseline: the nonlinear model (5) in the prediction (the paper's peer).

Same horizon, move blocking, prediction step, cost (56) and constraints (52)
as MPC-NMOL; the prediction is the rollout of eq. (5) (``model.step`` at the
prediction step Tp, no linearisation), solved by scipy's SLSQP with exact
gradients from forward sensitivities S(i+1) = (A + dg/dx(x_i)) S(i) + B du_i/d du,
warm-started with the shifted previous solution.  Decisions are scaled by
du_max so that they live in [-1, 1].
"""
from __future__ import annotations

import time

import numpy as np
from scipy.optimize import minimize

from auv_dive_msgs_py.model import g_jacobian_rows, g_rows

from .base import FEAS_TOL, ControllerBase, StepResult
from .tuning import MpcConfig


class Nmpc(ControllerBase):
    """Nonlinear MPC with the same problem as MpcNmol, solved by SLSQP."""

    kind = "nmpc"

    def __init__(self, model, config: MpcConfig, maxiter: int = 100, ftol: float = 1e-10):
        super().__init__(model, config)
        pm = self.pmodel
        self._A = np.array(pm.A).tolist()
        self._B = np.array(pm.B).tolist()
        self._G = np.array(pm.g_coeffs).tolist()
        Np, Nu, b = config.Np, config.Nu, config.move_block
        i = np.arange(Np)[:, None]
        j = np.arange(Nu)[None, :]
        # u_i = u(k-1) + sum_j du_j * Tu[i, j]   (per-step increments repeated over blocks)
        self.Tu = np.clip(i - j * b + 1, 0, b).astype(float)
        self._Tul = self.Tu.tolist()
        self.maxiter, self.ftol = maxiter, ftol
        self._bounds = [(-1.0, 1.0)] * Nu

    def rollout(self, x0, u_prev: float, du: np.ndarray, c=None):
        """Outputs (2 Np,) and their Jacobian (2 Np, Nu) of the nonlinear rollout."""
        A, B, G = self._A, self._B, self._G
        Np, Nu = self.config.Np, self.config.Nu
        x = [float(v) for v in x0]
        S = [[0.0] * Nu for _ in range(4)]
        dul = [float(v) for v in du]
        cc = [0.0] * 4 if c is None else [float(v) for v in c]
        Y = np.empty(2 * Np)
        dY = np.empty((2 * Np, Nu))
        rn = range(Nu)
        for i in range(Np):
            Ti = self._Tul[i]
            u = u_prev + sum(dul[j] * Ti[j] for j in rn)
            x1, x2 = x[0], x[1]
            g0, g1 = g_rows(G, x1, x2)
            j00, j01, j10, j11 = g_jacobian_rows(G, x1, x2)
            xn = [A[r][0] * x[0] + A[r][1] * x[1] + A[r][2] * x[2] + A[r][3] * x[3] + B[r] * u + cc[r]
                  for r in range(4)]
            xn[0] += g0
            xn[1] += g1
            Sn = [[A[r][0] * S[0][k] + A[r][1] * S[1][k] + A[r][2] * S[2][k] + A[r][3] * S[3][k]
                   + B[r] * Ti[k] for k in rn] for r in range(4)]
            for k in rn:
                s0, s1 = S[0][k], S[1][k]
                Sn[0][k] += j00 * s0 + j01 * s1
                Sn[1][k] += j10 * s0 + j11 * s1
            x, S = xn, Sn
            Y[2 * i] = x[2]
            Y[2 * i + 1] = x[3]
            dY[2 * i] = S[2]
            dY[2 * i + 1] = S[3]
        return Y, dY

    def _step(self, x: np.ndarray, ref: np.ndarray, t0: int) -> StepResult:
        cfg = self.config
        c = self._disturbance(x) if cfg.disturbance_ff else None
        up = self.u_prev
        s = self.du_max
        yref = np.tile(ref, cfg.Np)
        q = self.qvec
        r = cfg.r
        cache = {}

        def ev(v):
            key = v.tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = self.rollout(x, up, v * s, c)
            return cache[key]

        def fun(v):
            Y, dY = ev(v)
            e = Y - yref
            du = v * s
            J = float(e @ (q * e) + r * du @ du)
            g = (2.0 * (dY.T @ (q * e)) + 2.0 * r * du) * s
            return J, g

        # linear input rows (eq. 54, M1/N1) and nonlinear output rows, as g(v) >= 0
        Mb = self.cons.M_box[: 2 * cfg.Nu]
        gb = np.concatenate([np.full(cfg.Nu, up - self.u_min), np.full(cfg.Nu, self.u_max - up)])
        bounds_out = self.output_bounds

        def cons_f(v):
            Y, _ = ev(v)
            parts = [gb - Mb @ (v * s)]
            for (o, lo, hi) in bounds_out:
                parts += [Y[o::2] - lo, hi - Y[o::2]]
            return np.concatenate(parts)

        def cons_j(v):
            _, dY = ev(v)
            parts = [-Mb * s]
            for (o, _lo, _hi) in bounds_out:
                parts += [dY[o::2] * s, -dY[o::2] * s]
            return np.concatenate(parts, axis=0)

        v0 = self._warm_start() / s
        v0 = np.clip(v0, -1.0, 1.0)
        try:
            sol = minimize(fun, v0, jac=True, method="SLSQP", bounds=self._bounds,
                           constraints=[{"type": "ineq", "fun": cons_f, "jac": cons_j}],
                           options={"maxiter": self.maxiter, "ftol": self.ftol})
            v = sol.x
            ok = bool(sol.success) and np.all(np.isfinite(v))
            nit = int(getattr(sol, "nit", 0))
            msg = str(sol.message)
        except (ValueError, np.linalg.LinAlgError) as exc:  # pragma: no cover - defensive
            v, ok, nit, msg = v0, False, 0, str(exc)
        if not np.all(np.isfinite(v)):
            v = v0
        g = cons_f(np.clip(v, -1, 1))
        viol = float(max(0.0, -np.min(g))) if g.size else 0.0
        active = int(np.count_nonzero(g < 1e-8)) + int(np.count_nonzero(np.abs(v) >= 1 - 1e-9))
        du = v * s
        fallback = None
        if not ok or viol > FEAS_TOL:
            du = self.cons.box_clip(du, up)
            fallback = "nmpc-not-converged" if not ok else "nmpc-infeasible-result"
        delta = self._apply(float(du[0]))
        self.u_prev = delta
        self.x_prev = x
        self.du_prev = du
        status = "optimal" if ok else ("slsqp: " + msg)[:60]
        return StepResult(delta=delta, iterations=nit, converged=ok, active_constraints=active,
                          max_violation=viol, fallback=fallback,
                          solve_time_us=(time.perf_counter_ns() - t0) / 1e3, status=status, du=du)

    def _warm_start(self) -> np.ndarray:
        """The previous plan shifted by one control step (E: receding horizon)."""
        Nu = self.config.Nu
        if self.du_prev is None:
            return np.zeros(Nu)
        d = np.array(self.du_prev, float)
        if self.config.move_block == 1 and self.ramp == 1.0:
            d = np.concatenate([d[1:], [0.0]])
        return self.cons.box_clip(d, self.u_prev)
