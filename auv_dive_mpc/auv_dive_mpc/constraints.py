"""Inequality constraints M du <= gamma of eq. (52)-(55), for any Nu.

Row layout of the full set (fixed, so multipliers can be warm-started by index):

    [0, Nu)       input lower   -L du <= u(k-1) - u_min          (M1, N1 of eq. 54)
    [Nu, 2Nu)     input upper    L du <= u_max - u(k-1)
    [2Nu, 3Nu)    rate lower      -du <= du_max                  (M2, N2)
    [3Nu, 4Nu)    rate upper       du <= du_max
    then per bounded output (theta, then depth if bounded), Np rows each:
                  output lower  -Theta_o du <= y_free,o - y_min   (M3, N3)
                  output upper   Theta_o du <= y_max - y_free,o

L is the Nu x Nu lower-triangular matrix of ones (Lambda_2 of eq. 54 for Nu = 2),
times the move block b (a move repeated over b steps changes the input by b du_j;
the input is monotone within a block, so the block ends are the only input rows).
du_max is the per-prediction-step increment rate_max * Tp (E9: 5 deg/s at
Tp = 10 ms is 0.05 deg per step).

Two reductions, both exact:
* rows whose Theta row is zero (theta(k+1), z(k+1) do not depend on du,
  because B has zero z and theta rows) are dropped: they would make
  Hildreth divide by h_ii = 0 (E11).  If such a row is violated by the free
  response, no input can help; its violation is reported separately;
* rows implied by the rate box alone (sum_j |a_j| du_max <= b) are dropped:
  the rate rows stay, so the feasible set is unchanged.

One reduction that applies only to a QP with no solution: a row the rate box
cannot reach (b < -sum_j |a_j| du_max - FEAS_TOL: even the best move violates
it) makes the QP infeasible, and Hildreth's multipliers then grow for its whole
iteration budget (measured: kf-wave near the surface, 70 of 2,000 Case 2 steps,
1,000 sweeps and up to 110 ms each).  Such rows are dropped as the empty rows
are, with their least violation, -(b + sum_j |a_j| du_max), reported in
``unreachable``; the QP keeps the rows some move can satisfy.  A feasible QP has
no such row, so its rows are exactly those above.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .hildreth import ZERO_ROW

#: Post-solve feasibility tolerance on M du <= gamma (rad or m); a row counts as unreachable
#: only when even the best move in the rate box violates it by more than this.
FEAS_TOL = 1e-7


@dataclass(frozen=True)
class Constraints:
    M: np.ndarray            # kept rows
    gamma: np.ndarray
    index: np.ndarray        # position of each kept row in the full layout
    n_full: int
    unreachable: float       # largest least-violation among dropped rows no move can satisfy (0 if none)


class ConstraintBuilder:
    """Builds the reduced (M, gamma) each step; caches what does not change."""

    def __init__(self, Np: int, Nu: int, du_max: float, u_min: float, u_max: float,
                 output_bounds: list[tuple[int, float, float]], block: int = 1):
        """``output_bounds``: (output index 0=z 1=theta, y_min, y_max) per bounded output."""
        self.Np, self.Nu, self.block = Np, Nu, int(block)
        self.du_max = float(du_max)
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.output_bounds = list(output_bounds)
        L = self.block * np.tril(np.ones((Nu, Nu)))
        I = np.eye(Nu)
        self.M_box = np.vstack([-L, L, -I, I])                        # (4 Nu, Nu)
        self.box_l1 = np.concatenate([np.arange(1, Nu + 1), np.arange(1, Nu + 1)]) * self.du_max * self.block
        self.n_box = 4 * Nu
        self.n_full = self.n_box + 2 * Np * len(self.output_bounds)
        self.rate_gamma = np.full(2 * Nu, self.du_max)

    def build(self, Theta: np.ndarray, free: np.ndarray, u_prev: float) -> Constraints:
        Nu, Np = self.Nu, self.Np
        # input rows: drop the ones implied by the rate box (exact)
        g_in = np.concatenate([np.full(Nu, u_prev - self.u_min), np.full(Nu, self.u_max - u_prev)])
        keep_in = np.flatnonzero(self.box_l1 > g_in)
        Ms = [self.M_box[keep_in], self.M_box[2 * Nu:]]
        gs = [g_in[keep_in], self.rate_gamma]
        idx = [keep_in, np.arange(2 * Nu, 4 * Nu)]
        unreachable = 0.0
        base = self.n_box
        for (o, ymin, ymax) in self.output_bounds:
            T = Theta[o::2]                                   # (Np, Nu)
            yf = free[o::2]
            l1 = np.abs(T).sum(axis=1)
            empty = l1 <= ZERO_ROW
            reach = l1 * self.du_max
            g_lo = yf - ymin
            g_hi = ymax - yf
            if empty.any():
                v = max(float(np.max(-g_lo[empty], initial=0.0)), float(np.max(-g_hi[empty], initial=0.0)))
                unreachable = max(unreachable, v)
            # rows no move in the rate box satisfies (an infeasible QP, module docstring)
            out_lo = ~empty & (g_lo < -reach - FEAS_TOL)
            out_hi = ~empty & (g_hi < -reach - FEAS_TOL)
            if out_lo.any() or out_hi.any():
                v = max(float(np.max(-(g_lo + reach)[out_lo], initial=0.0)),
                        float(np.max(-(g_hi + reach)[out_hi], initial=0.0)))
                unreachable = max(unreachable, v)
                k_lo = np.flatnonzero(~empty & ~out_lo & (reach > g_lo))
                k_hi = np.flatnonzero(~empty & ~out_hi & (reach > g_hi))
            else:
                k_lo = np.flatnonzero(~empty & (reach > g_lo))
                k_hi = np.flatnonzero(~empty & (reach > g_hi))
            if k_lo.size:
                Ms.append(-T[k_lo]); gs.append(g_lo[k_lo]); idx.append(base + k_lo)
            if k_hi.size:
                Ms.append(T[k_hi]); gs.append(g_hi[k_hi]); idx.append(base + Np + k_hi)
            base += 2 * Np
        return Constraints(np.concatenate(Ms, axis=0), np.concatenate(gs), np.concatenate(idx),
                           self.n_full, unreachable)

    def full(self, Theta: np.ndarray, free: np.ndarray, u_prev: float) -> tuple[np.ndarray, np.ndarray]:
        """The unreduced (M, gamma) of eq. (53)-(55), for checks."""
        Nu = self.Nu
        Ms = [self.M_box]
        gs = [np.concatenate([np.full(Nu, u_prev - self.u_min), np.full(Nu, self.u_max - u_prev),
                              self.rate_gamma])]
        for (o, ymin, ymax) in self.output_bounds:
            T = Theta[o::2]
            yf = free[o::2]
            Ms += [-T, T]
            gs += [yf - ymin, ymax - yf]
        return np.concatenate(Ms, axis=0), np.concatenate(gs)

    def box_clip(self, du: np.ndarray, u_prev: float) -> np.ndarray:
        """A point of the input-and-rate set near du (always feasible when
        u_min <= u(k-1) <= u_max): clip each move to the rate box, then to the
        input bounds given the earlier moves.  The safe fallback."""
        out = np.empty(self.Nu)
        u = float(u_prev)
        b = self.block
        for j in range(self.Nu):
            d = float(du[j]) if np.isfinite(du[j]) else 0.0
            d = min(max(d, -self.du_max), self.du_max)
            d = min(max(d, (self.u_min - u) / b), (self.u_max - u) / b)
            out[j] = d
            u += b * d
        return out


def unreachable_only(XT: np.ndarray, t: list, lo: float, hi: float, du_max: float) -> float | None:
    """The fast path's check (``MpcNmol._fast``): its box-QP minimiser gives one bounded
    output the values ``t`` (y(k+1..k+Np)), some outside [lo, hi].  ``XT``: that output's
    columns of the banded prediction (rows Theta_0, free response, Theta_1..).  When every
    violated row is one no move in the rate box satisfies, ``ConstraintBuilder.build`` drops
    exactly those rows and the rest hold at this minimiser, so it is the full path's
    minimiser too: returns those rows' largest least-violation (the full path's
    ``unreachable``).  None: a violated row some move satisfies (the full path decides).
    Why: kf-wave + forecast's 6 s prediction crosses the printed +-90 deg pitch rows on a
    few per cent of a wave run's steps, and the full path costs about 1.7 ms a step."""
    free = XT[1].tolist()
    T = [XT[0].tolist()] + [XT[j].tolist() for j in range(2, XT.shape[0])]
    worst = 0.0
    for i, y in enumerate(t):
        if lo <= y <= hi:
            continue
        l1 = 0.0
        for row in T:
            l1 += abs(row[i])
        g = (hi - free[i]) if y > hi else (free[i] - lo)
        if l1 <= ZERO_ROW:
            v = -g
        else:
            reach = l1 * du_max
            if not g < -reach - FEAS_TOL:
                return None
            v = -(g + reach)
        if not v > 0.0:
            return None
        worst = max(worst, v)
    return worst
