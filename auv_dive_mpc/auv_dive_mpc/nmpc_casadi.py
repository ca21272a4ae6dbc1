"""The NMPC problem as a multiple-shooting NLP, solved by CasADi + IPOPT.

Decision vector w = [v (Nu), X_1 .. X_Np (4 each)], v = du / du_max (scaled
to [-1, 1], the rate box of eq. 54, M2/N2).  With u_i the input over step i,

    u_i = u(k-1) + sum_j du_j Tu[i, j]      (move blocking: each du_j is a
                                            per-step increment held over b steps)
    X_{i+1} = A X_i + g(X_i) + B u_i + c    (eq. 5 at the prediction step Tp,
                                            g of eq. 42; X_0 = x^(k); c = the
                                            optional feed-forward of eq. 46)
    J = sum_i q_i (y_i - y_ref)^2 + r sum_j du_j^2              (eq. 56)

subject to the input rows u_min <= u(k-1) + b sum_{l<=j} du_l <= u_max (eq. 54,
M1/N1, at the block ends: the input is monotone within a block), and the
output bounds theta_min <= theta_i <= theta_max (optional z bounds) for
i = 2..Np as simple bounds on the states.  theta_1, z_1 do not depend on the
input (B has zero z, theta rows), so their bounds are not constraints of the
NLP (the condensed MPC drops the same empty rows, E11); their violation is
reported as ``unreachable``.

The NLP is built once (SX, exact Hessian); x^(k), y_ref, u(k-1) and c are
parameters; the input-row limits are per-call lbg/ubg.  Two IPOPT instances
share it: a cold one (defaults) and a warm one (warm_start_init_point with
small pushes and a small initial barrier), fed the previous primal-dual
solution shifted by one control step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

try:
    import casadi as ca
except ImportError as exc:  # pragma: no cover - dependency pinned in requirements.txt
    raise ImportError("the NMPC baseline needs casadi (pip install -r requirements.txt)") from exc

#: IPOPT options shared by the cold and warm instances.
IPOPT_BASE = {
    "print_level": 0,
    "sb": "yes",                       # no banner
    "tol": 1e-8,
    "acceptable_tol": 1e-6,
    "acceptable_iter": 5,
    "constr_viol_tol": 1e-9,
    "linear_solver": "mumps",
}
#: Extra options of the warm-started instance.
IPOPT_WARM = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-6,
    "warm_start_bound_frac": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "warm_start_slack_bound_frac": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "mu_init": 1e-4,
}


@dataclass(frozen=True, slots=True)
class NlpSolution:
    du: np.ndarray           # (Nu,) increments per prediction step
    X: np.ndarray            # (Np + 1, 4) predicted states, X[0] = x^(k)
    u: np.ndarray            # (Np,) predicted inputs
    cost: float
    iterations: int
    status: str              # IPOPT return status
    success: bool            # Solve_Succeeded or Solved_To_Acceptable_Level
    warm: bool               # started from the previous solution
    max_violation: float     # largest violation of the NLP's constraints (rad, m)
    active: int              # bounds and input rows within 1e-7 of their limit
    unreachable: float       # violation of the step-1 output bounds (no input reaches them)


class MultipleShootingNlp:
    """Build once, solve each step with a warm start (see the module docstring)."""

    def __init__(self, A, B, G, Np: int, Nu: int, block: int, du_max: float, u_min: float,
                 u_max: float, qvec, r: float, output_bounds, ramp: float = 1.0,
                 max_iter: int = 100, max_cpu_time: float = 1.0, tol: float = 1e-8):
        """``output_bounds``: (output index 0 = z, 1 = theta, y_min, y_max) per bounded output;
        ``ramp`` = Ts/Tp, the fraction of a prediction step between two solves."""
        A = np.asarray(A, float)
        B = np.asarray(B, float).reshape(4)
        G = np.asarray(G, float)
        self.Np, self.Nu, self.block = int(Np), int(Nu), int(block)
        self.du_max, self.u_min, self.u_max = float(du_max), float(u_min), float(u_max)
        self.ramp = float(ramp)
        self.output_bounds = list(output_bounds)
        Np, Nu, b = self.Np, self.Nu, self.block
        i = np.arange(Np)[:, None]
        j = np.arange(Nu)[None, :]
        self.Tu = np.clip(i - j * b + 1, 0, b).astype(float)       # u_i = u(k-1) + Tu[i] @ du
        self.L = b * np.tril(np.ones((Nu, Nu)))                    # block-end inputs: u(k-1) + L du
        self.nw = Nu + 4 * Np

        # ---- symbolic NLP ------------------------------------------------
        w = ca.SX.sym("w", self.nw)
        p = ca.SX.sym("p", 11)                     # x0 (4), y_ref (2), u(k-1), c (4)
        v = w[:Nu]
        du = self.du_max * v
        x = p[0:4]
        yref = p[4:6]
        up = p[6]
        c = p[7:11]
        Am = ca.DM(A)
        Bm = ca.DM(B)
        J = float(r) * ca.sumsqr(du)
        res = []
        for k in range(Np):
            uk = up + ca.dot(ca.DM(self.Tu[k]), du)
            g0 = G[0, 0] * x[0] * ca.fabs(x[0]) + G[0, 1] * x[1] * ca.fabs(x[1]) + G[0, 2] * x[0] * x[1]
            g1 = G[1, 0] * x[0] * ca.fabs(x[0]) + G[1, 1] * x[1] * ca.fabs(x[1]) + G[1, 2] * x[0] * x[1]
            f = ca.mtimes(Am, x) + Bm * uk + c + ca.vertcat(g0, g1, 0, 0)
            xn = w[Nu + 4 * k: Nu + 4 * k + 4]
            res.append(xn - f)
            e = xn[2:4] - yref
            J = J + qvec[2 * k] * e[0] ** 2 + qvec[2 * k + 1] * e[1] ** 2
            x = xn
        g_in = ca.mtimes(ca.DM(self.L), du)
        gexpr = ca.vertcat(*res, g_in)
        self.ng = 4 * Np + Nu
        nlp = {"x": w, "p": p, "f": J, "g": gexpr}
        base = dict(IPOPT_BASE, tol=float(tol), max_iter=int(max_iter), max_cpu_time=float(max_cpu_time))
        common = {"print_time": False, "error_on_fail": False}
        self._cold = ca.nlpsol("nmpc_cold", "ipopt", nlp, {**common, "ipopt": base})
        self._warm = ca.nlpsol("nmpc_warm", "ipopt", nlp, {**common, "ipopt": {**base, **IPOPT_WARM}})

        # ---- bounds --------------------------------------------------------
        lbx = np.full(self.nw, -np.inf)
        ubx = np.full(self.nw, np.inf)
        lbx[:Nu], ubx[:Nu] = -1.0, 1.0
        for (o, lo, hi) in self.output_bounds:
            for k in range(1, Np):                  # X_2 .. X_Np (X_1 is fixed by x^(k))
                lbx[Nu + 4 * k + 2 + o] = lo
                ubx[Nu + 4 * k + 2 + o] = hi
        self.lbx, self.ubx = lbx, ubx
        self.lbg = np.zeros(self.ng)
        self.ubg = np.zeros(self.ng)
        self._A, self._B, self._G = A, B, G
        self.reset()

    def reset(self) -> None:
        """Forget the previous solution (the next solve is cold)."""
        self._prev = None          # (w, lam_g, lam_x) of the last successful solve

    # ---- helpers -----------------------------------------------------------
    def rollout(self, x0, u_prev: float, du, c=None) -> tuple[np.ndarray, np.ndarray]:
        """States (Np + 1, 4) and inputs (Np,) of eq. (5) for the increments du."""
        u = u_prev + self.Tu @ np.asarray(du, float)
        X = np.empty((self.Np + 1, 4))
        X[0] = x0
        A, B, G = self._A, self._B, self._G
        cc = np.zeros(4) if c is None else np.asarray(c, float)
        for k in range(self.Np):
            x1, x2 = X[k, 0], X[k, 1]
            bas = np.array([x1 * abs(x1), x2 * abs(x2), x1 * x2])
            X[k + 1] = A @ X[k] + B * u[k] + cc
            X[k + 1, :2] += G @ bas
        return X, u

    def _shift(self, a: np.ndarray, first: np.ndarray | None = None) -> np.ndarray:
        """Stage-wise (Np, m) values moved forward by ``ramp`` steps (linear
        interpolation, the last one extrapolated); ``first`` is stage 0."""
        s = self.ramp
        if s <= 0.0:
            return a
        full = a if first is None else np.vstack([first, a])
        n = full.shape[0]
        t = np.arange(n - a.shape[0], n) + s     # positions of the new stages in the old grid
        i0 = np.minimum(np.floor(t).astype(int), n - 2)
        f = (t - i0)[:, None]
        return (1.0 - f) * full[i0] + f * full[i0 + 1]

    def _warm_guess(self, x0, u_prev, c):
        Nu, Np = self.Nu, self.Np
        w, lam_g, lam_x = self._prev
        v = w[:Nu].copy()
        if self.block == 1 and self.ramp == 1.0:
            v = np.concatenate([v[1:], [0.0]])
        X = w[Nu:].reshape(Np, 4)
        w0 = np.concatenate([np.clip(v, -1.0, 1.0), self._shift(X, x0).ravel()])
        lg = lam_g.copy()
        lg[:4 * Np] = self._shift(lam_g[:4 * Np].reshape(Np, 4)).ravel()
        lx = lam_x.copy()
        lx[Nu:] = self._shift(lam_x[Nu:].reshape(Np, 4)).ravel()
        # a shifted multiplier on a bound that is no longer finite would be meaningless
        lx[~np.isfinite(self.lbx) & ~np.isfinite(self.ubx)] = 0.0
        return w0, lg, lx

    def _cold_guess(self, x0, u_prev, c):
        X, _ = self.rollout(x0, u_prev, np.zeros(self.Nu), c)
        w0 = np.concatenate([np.zeros(self.Nu), X[1:].ravel()])
        return w0, np.zeros(self.ng), np.zeros(self.nw)

    def _check(self, w, gval, lbg, ubg, tol: float = 1e-7) -> tuple[float, int]:
        """(largest violation in rad / m, number of constraints within tol of a limit)."""
        Nu, ne = self.Nu, 4 * self.Np
        scale = np.ones(self.nw)
        scale[:Nu] = self.du_max                  # v is du / du_max
        lo = (self.lbx - w) * scale
        hi = (w - self.ubx) * scale
        glo = lbg[ne:] - gval[ne:]
        ghi = gval[ne:] - ubg[ne:]
        viol = max(float(np.max(np.abs(gval[:ne]), initial=0.0)),
                   float(np.max(np.maximum(glo, ghi), initial=0.0)),
                   float(np.max(np.maximum(lo, hi), initial=0.0)))
        active = int(np.count_nonzero((lo > -tol) | (hi > -tol)) + np.count_nonzero((glo > -tol) | (ghi > -tol)))
        return viol, active

    # ---- the solve -----------------------------------------------------------
    def solve(self, x0, yref, u_prev: float, c=None, warm: bool = True) -> NlpSolution:
        """Solve the NLP at x^(k) = x0 for y_ref = [z_ref, theta_ref] and u(k-1)."""
        Nu, Np = self.Nu, self.Np
        x0 = np.asarray(x0, float)
        cc = np.zeros(4) if c is None else np.asarray(c, float)
        use_warm = warm and self._prev is not None
        w0, lam_g0, lam_x0 = (self._warm_guess if use_warm else self._cold_guess)(x0, u_prev, cc)
        p = np.concatenate([x0, np.asarray(yref, float), [u_prev], cc])
        lbg, ubg = self.lbg, self.ubg
        lbg[4 * Np:] = self.u_min - u_prev
        ubg[4 * Np:] = self.u_max - u_prev
        solver = self._warm if use_warm else self._cold
        sol = solver(x0=w0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=lbg, ubg=ubg,
                     lam_g0=lam_g0, lam_x0=lam_x0)
        st = solver.stats()
        status = str(st.get("return_status", "unknown"))
        iters = int(st.get("iter_count", 0))
        w = np.asarray(sol["x"]).reshape(-1)
        gval = np.asarray(sol["g"]).reshape(-1)
        ok = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and bool(np.all(np.isfinite(w)))
        X = np.vstack([x0, w[Nu:].reshape(Np, 4)])
        du = w[:Nu] * self.du_max
        viol, active = self._check(w, gval, lbg, ubg) if np.all(np.isfinite(w)) else (np.inf, 0)
        X1 = X[1]
        unreach = 0.0
        for (o, lo, hi) in self.output_bounds:
            unreach = max(unreach, lo - X1[2 + o], X1[2 + o] - hi)
        if ok:
            self._prev = (w, np.asarray(sol["lam_g"]).reshape(-1), np.asarray(sol["lam_x"]).reshape(-1))
        else:
            self._prev = None          # next solve starts cold
        return NlpSolution(du=du, X=X, u=u_prev + self.Tu @ du, cost=float(sol["f"]), iterations=iters,
                           status=status, success=ok, warm=use_warm, max_violation=viol, active=active,
                           unreachable=float(unreach))
