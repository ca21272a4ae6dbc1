"""Hildreth's dual QP procedure, eq. (59)-(69), and an exact reference solver.

Primal:  min 1/2 u' E u + u' F   s.t.  M u <= gamma            (eq. 57)
Dual:    min_{lambda >= 0} 1/2 lambda' H lambda + lambda' K    (eq. 64-66)
         H = M E^-1 M',  K = gamma + M E^-1 F = gamma - M eta,  eta = -E^-1 F
Hildreth = Gauss-Seidel coordinate descent on the dual (eq. 67-68), then
u = eta - E^-1 M' lambda* (eq. 69).

Additions to the paper (errata E11, E12):
* step (d) of section 4.4: if eta satisfies M eta <= gamma, return it;
* rows with h_ii = 0 (zero rows of M) are skipped, never divided by (E11);
* an iteration cap and a relative stopping test
  ||lambda(k+1) - lambda(k)|| <= tol ||lambda(k+1)||; the result says whether it
  converged and reports the largest constraint violation max(M u - gamma, 0)
  (E12: dependent active constraints make Hildreth stall; Remark 8);
* warm start from given multipliers (the previous sample's);
* optional active-set polish (``polish=True``): whenever the support of
  lambda has been the same for two sweeps, eq. (62)-(63) are solved on that
  set (lambda_A = -H_AA^-1 K_A); if lambda_A >= 0 and M u <= gamma the KKT
  conditions hold and the exact minimiser is returned.  Otherwise Hildreth
  goes on.  Pure Hildreth (``polish=False``) is the printed method.
``solve_exact`` solves the same QP with DAQP (dual active set, exact up to
round-off) for cross-checks and as ``qp_solver="daqp"``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import compress

import numpy as np

#: Constraint rows with |row| below this are treated as empty (E11).
ZERO_ROW = 1e-14

# x > 0.0 as a C-level callable (map/compress over it run no Python frame; a comprehension
# costs a function call per use in Python 3.11)
_positive = (0.0).__lt__


@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve."""

    u: np.ndarray            # minimiser (or the best iterate when not converged)
    lam: np.ndarray          # multipliers, one per row of M
    iterations: int          # Hildreth sweeps (0: unconstrained optimum feasible)
    converged: bool
    max_violation: float     # max(M u - gamma, 0)
    active: int              # rows with lambda > 0
    status: str              # "unconstrained" | "optimal" | "max-iter" | "infeasible" | ...


def _violation(M: np.ndarray, gamma: np.ndarray, u: np.ndarray) -> float:
    if M.shape[0] == 0:
        return 0.0
    v = float(np.max(M @ u - gamma))
    return v if v > 0.0 else 0.0


def _polish(H, K, eta, P, M, gamma, support, feas_tol):
    """Eq. (62)-(63) on the rows ``support``; the multipliers if they satisfy KKT, else None."""
    A = np.fromiter(support, dtype=np.intp)
    HA = H[np.ix_(A, A)]
    try:
        lamA = np.linalg.solve(HA, -K[A])
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(lamA)) or np.min(lamA) < 0.0:
        return None
    # guard against near-singular H_AA (dependent active rows, E12)
    if np.linalg.norm(HA @ lamA + K[A]) > 1e-9 * (1.0 + np.linalg.norm(K[A])):
        return None
    u = eta - P[:, A] @ lamA
    if np.max(M @ u - gamma) > feas_tol:
        return None
    lam = np.zeros(len(K))
    lam[A] = lamA
    return lam


class _Polisher:
    """The optional active-set polish: eq. (62)-(63) tried once on each support of
    lambda that stayed the same for two sweeps (see the module docstring)."""

    def __init__(self, H, K, eta, P, M, gamma, feas_tol):
        self.args = (H, K, eta, P, M, gamma)
        self.feas_tol = feas_tol
        self.last = None
        self.tried = set()

    def __call__(self, support: tuple):
        """The exact multipliers if polishing on ``support`` satisfies KKT, else None."""
        if support and support == self.last and support not in self.tried:
            self.tried.add(support)
            lam = _polish(*self.args, support, self.feas_tol)
            if lam is not None:
                return lam
        self.last = support
        return None


def _sweeps_small(H, K, diag, lam: list, max_iter: int, tol2: float, polisher):
    """Gauss-Seidel sweeps of eq. (67)-(68) in plain Python floats (small duals: numpy's
    call overhead dominates).  Returns (lambda, sweeps, converged)."""
    Hl = H.tolist()
    Kl = K.tolist()
    rng = range(len(lam))
    it = 0
    for it in range(1, max_iter + 1):
        dsq = 0.0
        nsq = 0.0
        for i in rng:
            hii = diag[i]
            if hii <= ZERO_ROW:            # empty row: never divide by zero (E11)
                continue
            hi = Hl[i]
            s = Kl[i]
            for j in rng:
                s += hi[j] * lam[j]
            old = lam[i]
            new = old - s / hii            # eq. (68): uses lambda_j(k+1) for j < i
            if new < 0.0:
                new = 0.0                  # eq. (67)
            d = new - old
            dsq += d * d
            nsq += new * new
            lam[i] = new
        if dsq <= tol2 * nsq or (nsq == 0.0 and dsq == 0.0):
            return np.array(lam), it, True
        if not math.isfinite(nsq):
            break
        if polisher is not None:
            polished = polisher(tuple(i for i in rng if lam[i] > 0.0))
            if polished is not None:
                return polished, it, True
    return np.array(lam), it, False


def _sweeps_large(H, K, diag, lam: list, max_iter: int, tol2: float, polisher):
    """The same sweeps in numpy with a running dual gradient w = H lambda + K (large duals)."""
    lam_a = np.array(lam)
    w = H @ lam_a + K
    m = len(lam)
    it = 0
    for it in range(1, max_iter + 1):
        dsq = 0.0
        nsq = 0.0
        for i in range(m):
            hii = diag[i]
            if hii <= ZERO_ROW:
                continue
            old = lam_a[i]
            new = old - w[i] / hii
            if new < 0.0:
                new = 0.0
            d = new - old
            if d != 0.0:
                w += d * H[:, i]
                lam_a[i] = new
            dsq += d * d
            nsq += new * new
        if dsq <= tol2 * nsq or (nsq == 0.0 and dsq == 0.0):
            return lam_a, it, True
        if not math.isfinite(nsq):
            break
        if polisher is not None:
            polished = polisher(tuple(np.flatnonzero(lam_a > 0.0).tolist()))
            if polished is not None:
                return polished, it, True
    return lam_a, it, False


def hildreth(E: np.ndarray, F: np.ndarray, M: np.ndarray, gamma: np.ndarray,
             lam0: np.ndarray | None = None, max_iter: int = 500, tol: float = 1e-10,
             feas_tol: float = 1e-12, Einv: np.ndarray | None = None,
             polish: bool = False, polish_feas_tol: float = 1e-10) -> QPResult:
    """Hildreth's procedure (eq. 64-69) with the checks of E11/E12.

    ``feas_tol`` is the slack allowed in the unconstrained check of step (d);
    ``polish`` enables the active-set polish described in the module docstring.
    """
    if Einv is None:
        Einv = np.linalg.inv(E)
    eta = -(Einv @ F)
    m = M.shape[0]
    if m == 0:
        return QPResult(eta, np.zeros(0), 0, True, 0.0, 0, "unconstrained")
    Meta = M @ eta
    if np.all(Meta <= gamma + feas_tol):                     # step (d)
        return QPResult(eta, np.zeros(m), 0, True, 0.0, 0, "unconstrained")
    P = Einv @ M.T                                            # E^-1 M'
    H = M @ P
    K = gamma - Meta
    if lam0 is None or len(lam0) != m:
        lam = [0.0] * m
    else:
        lam = [x if x > 0.0 and math.isfinite(x) else 0.0 for x in np.asarray(lam0, float).tolist()]
    diag = np.diag(H).tolist()
    polisher = _Polisher(H, K, eta, P, M, gamma, polish_feas_tol) if polish else None
    sweeps = _sweeps_small if m <= 24 else _sweeps_large
    lam_a, it, converged = sweeps(H, K, diag, lam, max_iter, tol * tol, polisher)
    if not np.all(np.isfinite(lam_a)):
        lam_a = np.zeros(m)
        converged = False
    u = eta - P @ lam_a
    viol = _violation(M, gamma, u)
    active = int(np.count_nonzero(lam_a > 0.0))
    return QPResult(u, lam_a, it, converged, viol, active, "optimal" if converged else "max-iter")


def solve_exact(E: np.ndarray, F: np.ndarray, M: np.ndarray, gamma: np.ndarray,
                scaled: bool = False) -> QPResult:
    """The same QP solved by DAQP (exact active-set solver), no regularisation.

    ``scaled``: solve it in u = D v with D = diag(E)^-1/2 (Jacobi), so that an E whose
    condition number comes from the scale of its variables is well conditioned for DAQP
    (measured: cond 1.7e8 -> about 1; unscaled, DAQP returned "optimal" with a box row
    violated by 0.016).  Same minimiser in exact arithmetic."""
    if scaled:
        dE = np.diag(E)
        if np.all(dE > 0.0) and np.all(np.isfinite(dE)):
            D = 1.0 / np.sqrt(dE)
            r = solve_exact(E * np.outer(D, D), F * D, M * D, gamma)
            u = r.u * D
            return QPResult(u, r.lam, r.iterations, r.converged, _violation(M, gamma, u), r.active, r.status)
    import daqp

    n = E.shape[0]
    m = M.shape[0]
    if m == 0:
        u = -np.linalg.solve(E, F)
        return QPResult(u, np.zeros(0), 0, True, 0.0, 0, "unconstrained")
    H = np.ascontiguousarray(E, dtype=float)
    f = np.ascontiguousarray(F, dtype=float)
    A = np.ascontiguousarray(M, dtype=float)
    bu = np.ascontiguousarray(gamma, dtype=float)
    bl = np.full(m, -1e30)
    sense = np.zeros(m, dtype=np.int32)
    x, _fval, flag, info = daqp.solve(H, f, A, bu, bl, sense, eps_prox=0.0,
                                      primal_tol=1e-12, iter_limit=1000)
    x = np.asarray(x, float).reshape(n)
    lam = np.asarray(info.get("lam", np.zeros(m)), float).reshape(-1)[:m] if isinstance(info, dict) else np.zeros(m)
    ok = flag == 1 or flag == 2
    if not np.all(np.isfinite(x)):
        x = np.zeros(n)
        ok = False
    viol = _violation(M, gamma, x)
    status = "optimal" if ok else ("infeasible" if flag == -1 else f"daqp-exitflag-{flag}")
    return QPResult(x, lam, int(info.get("iterations", 0)) if isinstance(info, dict) else 0,
                    bool(ok), viol, int(np.count_nonzero(np.abs(lam) > 0)), status)


def pair_vertices(M: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """(pairs, 2): the intersection of the lines of every two rows of M u = gamma (two
    variables; parallel pairs and non-finite points left out)."""
    m = M.shape[0]
    if m < 2:
        return np.zeros((0, 2))
    a0, a1 = M[:, 0], M[:, 1]
    i, j = np.triu_indices(m, 1)
    d = a0[i] * a1[j] - a1[i] * a0[j]
    nz = d != 0.0
    i, j, d = i[nz], j[nz], d[nz]
    with np.errstate(over="ignore", invalid="ignore"):
        P = np.stack([(gamma[i] * a1[j] - a1[i] * gamma[j]) / d,
                      (a0[i] * gamma[j] - a0[j] * gamma[i]) / d], axis=1)
    return P[np.all(np.isfinite(P), axis=1)]


def solve_qp2(E: np.ndarray, F: np.ndarray, M: np.ndarray, gamma: np.ndarray,
              tol: float = 1e-9) -> QPResult:
    """min 1/2 u'Eu + F'u s.t. M u <= gamma for two variables (Nu = 2), exactly, by its KKT
    candidates: the unconstrained minimiser, the minimiser on each row's line and each
    pair's vertex; the feasible one (within tol (1 + |gamma|)) of least cost.  No iteration,
    so no conditioning stalls it (Hildreth and DAQP both failed on an E of condition 1e9,
    tests/test_mpc_infeasible.py).  Status "infeasible" when no candidate is feasible: the
    set is then empty (a nonempty bounded polygon has a vertex; an unbounded one contains
    the minimiser on a line or the unconstrained one)."""
    E = 0.5 * (E + E.T)
    F = np.asarray(F, float)
    m = M.shape[0]
    cands = []
    det = E[0, 0] * E[1, 1] - E[0, 1] * E[1, 0]
    if det > 0.0:
        cands.append(np.array([[-(E[1, 1] * F[0] - E[0, 1] * F[1]) / det,
                                -(E[0, 0] * F[1] - E[1, 0] * F[0]) / det]]))
    if m:
        a0, a1 = M[:, 0], M[:, 1]
        aa = a0 * a0 + a1 * a1
        ok = aa > 0.0
        p0 = np.stack([a0 * gamma, a1 * gamma], axis=1)[ok] / aa[ok, None]   # a point of a'u = g
        v = np.stack([-a1, a0], axis=1)[ok]                                  # along the line
        vEv = np.einsum("ij,jk,ik->i", v, E, v)
        good = vEv > 0.0
        sline = -np.einsum("ij,ij->i", v, p0 @ E + F) / np.where(good, vEv, 1.0)
        cands.append((p0 + sline[:, None] * v)[good])
        cands.append(pair_vertices(M, gamma))
    U = np.concatenate(cands, axis=0) if cands else np.zeros((0, 2))
    U = U[np.all(np.isfinite(U), axis=1)]
    if m and U.size:
        feas = np.all(U @ M.T - gamma <= tol * (1.0 + np.abs(gamma)), axis=1)
        U = U[feas]
    if U.shape[0] == 0:
        return QPResult(np.zeros(2), np.zeros(m), 0, False, math.inf, 0, "infeasible")
    J = 0.5 * np.einsum("ij,jk,ik->i", U, E, U) + U @ F
    u = U[int(np.argmin(J))]
    viol = _violation(M, gamma, u) if m else 0.0
    active = int(np.count_nonzero(np.abs(M @ u - gamma) <= tol * (1.0 + np.abs(gamma)))) if m else 0
    return QPResult(u, np.zeros(m), 0, True, viol, active, "optimal")


def hildreth2(Einv: tuple, eta: tuple, M: list, gamma: list, lam0: list, max_iter: int,
              tol: float, polish: bool, polish_feas_tol: float = 1e-10):
    """``hildreth`` for two decision variables and a few rows, in Python floats (the MPC
    box QP of Nu = 2: numpy's per-call overhead would dominate).  Same sweeps, stopping
    test, polish and result as ``hildreth`` given Einv (a 2x2 as a tuple of 4), eta =
    -E^-1 F, the rows of M (pairs), gamma and the warm start; the caller has done step (d).
    Returns (u0, u1, lam, iterations, converged, max_violation).

    The sweep of eq. (68) needs the dual gradient (H lambda + K)_i; with
    u = eta - P lambda (eq. 69, P = E^-1 M') it is gamma_i - M_i u, so the primal
    iterate is carried along (u -= P_i d after each change d of lambda_i) and a row
    costs O(1) instead of O(m): the same Gauss-Seidel iterates, without H."""
    i00, i01, i10, i11 = Einv
    e0, e1 = eta
    isf = math.isfinite
    m = len(M)
    P = []                                                          # columns of E^-1 M'
    rows = []
    lam = []
    u0, u1 = e0, e1
    for i, (a, b) in enumerate(M):
        p0 = i00 * a + i01 * b
        p1 = i10 * a + i11 * b
        P.append((p0, p1))
        hii = a * p0 + b * p1                                       # h_ii of eq. (66)
        if hii > ZERO_ROW:                                          # empty rows never divide (E11)
            rows.append((i, a, b, gamma[i], p0, p1, hii))
        li = lam0[i]
        if li > 0.0 and isf(li):
            lam.append(li)
            u0 -= p0 * li
            u1 -= p1 * li
        else:
            lam.append(0.0)
    tol2 = tol * tol
    last = None
    tried = set()
    converged = False
    polished = False
    it = 0
    for it in range(1, max_iter + 1):
        dsq = 0.0
        nsq = 0.0
        for i, a, b, g, p0, p1, hii in rows:
            old = lam[i]
            new = old - (g - a * u0 - b * u1) / hii                 # eq. (68)
            if new < 0.0:
                new = 0.0                                           # eq. (67)
            d = new - old
            if d != 0.0:
                u0 -= p0 * d
                u1 -= p1 * d
                lam[i] = new
                dsq += d * d
            nsq += new * new
        if dsq <= tol2 * nsq or (nsq == 0.0 and dsq == 0.0):
            converged = True
            break
        if not isf(nsq):
            break
        if polish:
            support = tuple(compress(range(m), map(_positive, lam)))   # rows with lambda > 0
            if support and support == last and support not in tried:
                tried.add(support)
                pl = _polish2(eta, P, M, gamma, support, polish_feas_tol)
                if pl is not None:
                    lam = pl
                    converged = polished = True
                    break
            last = support
    if not all(map(isf, lam)):
        lam = [0.0] * m
        converged = False
        polished = True
    if polished:            # eq. (69) afresh from the new multipliers
        u0, u1 = e0, e1
        for (p0, p1), li in zip(P, lam):
            if li != 0.0:
                u0 -= p0 * li
                u1 -= p1 * li
    viol = 0.0
    for (a, b), g in zip(M, gamma):
        v = a * u0 + b * u1 - g
        if v > viol:
            viol = v
    return u0, u1, lam, it, converged, viol


def _polish2(eta, P, M, gamma, support, feas_tol):
    """``_polish`` in floats for 2 variables (support of 1 or 2 rows in closed form);
    the entries of H = M P and K = gamma - M eta it needs are formed here."""
    e0, e1 = eta
    if len(support) > 2:        # > 2 rows on 2 variables: dependent; the numpy path decides
        Mn, Pn = np.array(M), np.array(P)
        H = Mn @ Pn.T
        K = np.array(gamma) - Mn @ np.array(eta)
        lam = _polish(H, K, np.array(eta), Pn.T, Mn, np.array(gamma), support, feas_tol)
        return None if lam is None else lam.tolist()
    if len(support) == 1:
        a = support[0]
        ma0, ma1 = M[a]
        pa0, pa1 = P[a]
        hh = ma0 * pa0 + ma1 * pa1
        if hh == 0.0:
            return None
        ka = gamma[a] - (ma0 * e0 + ma1 * e1)
        la = -ka / hh
        if not math.isfinite(la) or la < 0.0:
            return None
        if abs(hh * la + ka) > 1e-9 * (1.0 + abs(ka)):
            return None
        u0 = e0 - pa0 * la
        u1 = e1 - pa1 * la
        lamA = (la,)
    else:
        a, b = support
        ma0, ma1 = M[a]
        mb0, mb1 = M[b]
        pa0, pa1 = P[a]
        pb0, pb1 = P[b]
        h00 = ma0 * pa0 + ma1 * pa1
        h01 = ma0 * pb0 + ma1 * pb1
        h10 = mb0 * pa0 + mb1 * pa1
        h11 = mb0 * pb0 + mb1 * pb1
        det = h00 * h11 - h01 * h10
        if det == 0.0:
            return None
        ka = -(gamma[a] - (ma0 * e0 + ma1 * e1))
        kb = -(gamma[b] - (mb0 * e0 + mb1 * e1))
        la = (h11 * ka - h01 * kb) / det
        lb = (h00 * kb - h10 * ka) / det
        if not (math.isfinite(la) and math.isfinite(lb)) or la < 0.0 or lb < 0.0:
            return None
        if math.hypot(h00 * la + h01 * lb - ka, h10 * la + h11 * lb - kb) > 1e-9 * (1.0 + math.hypot(ka, kb)):
            return None
        u0 = e0 - (pa0 * la + pb0 * lb)
        u1 = e1 - (pa1 * la + pb1 * lb)
        lamA = (la, lb)
    for (m0, m1), g in zip(M, gamma):
        if m0 * u0 + m1 * u1 - g > feas_tol:
            return None
    lam = [0.0] * len(M)
    for i, li in zip(support, lamA):
        lam[i] = li
    return lam
