"""NMPC baseline: the nonlinear model (5) in the prediction (the paper's peer).

Same horizon, move blocking, prediction step, cost (56) and constraints (52)
as MPC-NMOL; the prediction is eq. (5) itself (the design model resampled to
the prediction step Tp, no linearisation), as a multiple-shooting NLP solved
by CasADi + IPOPT (``nmpc_casadi``), warm-started with the previous primal-dual
solution shifted by one control step.  A failed solve (not converged, or a
result outside the constraints) falls back to IPOPT's iterate clipped to the
input and rate box (the previous plan if the iterate is not finite), is counted
in ``n_fallback``, and the next solve starts cold.
"""
from __future__ import annotations

import time

import numpy as np

from .base import FEAS_TOL, ControllerBase, StepResult
from .nmpc_casadi import MultipleShootingNlp
from .tuning import MpcConfig


class Nmpc(ControllerBase):
    """Nonlinear MPC with the same problem as MpcNmol, solved by IPOPT."""

    kind = "nmpc"

    def __init__(self, model, config: MpcConfig, max_iter: int = 100, max_cpu_time: float = 1.0,
                 tol: float = 1e-8):
        super().__init__(model, config)
        pm = self.pmodel
        self.nlp = MultipleShootingNlp(pm.A, pm.B, pm.g_coeffs, config.Np, config.Nu, config.move_block,
                                       self.du_max, self.u_min, self.u_max, self.qvec, config.r,
                                       self.output_bounds, ramp=self.ramp, max_iter=max_iter,
                                       max_cpu_time=max_cpu_time, tol=tol)
        self.reset()

    def reset(self, u_prev: float = 0.0) -> None:
        super().reset(u_prev)
        self.n_fallback = 0
        self.last_solution = None
        nlp = getattr(self, "nlp", None)
        if nlp is not None:
            nlp.reset()

    def _step(self, x: np.ndarray, ref: np.ndarray, t0: int) -> StepResult:
        cfg = self.config
        c = self._disturbance(x) if cfg.disturbance_ff else None
        up = self.u_prev
        sol = self.nlp.solve(x, ref, up, c)
        self.last_solution = sol
        du = sol.du
        fallback = None
        if not sol.success or sol.max_violation > FEAS_TOL:
            # the iterate within the input and rate box (the previous plan, or hold, if not finite)
            prev = np.zeros(cfg.Nu) if self.du_prev is None else np.asarray(self.du_prev, float)
            du = self.cons.box_clip(du if np.all(np.isfinite(du)) else prev, up)
            fallback = "nmpc-not-converged" if not sol.success else "nmpc-infeasible-result"
            self.n_fallback += 1
        status = "optimal" if sol.success else ("ipopt: " + sol.status)[:60]
        if sol.unreachable > FEAS_TOL:
            status += "+unreachable-output-bound"
        delta = self._apply(float(du[0]))
        self.u_prev = delta
        self.x_prev = x
        self.du_prev = du
        return StepResult(delta=delta, iterations=sol.iterations, converged=sol.success,
                          active_constraints=sol.active,
                          max_violation=max(sol.max_violation, sol.unreachable), fallback=fallback,
                          solve_time_us=(time.perf_counter_ns() - t0) / 1e3, status=status, du=du)
