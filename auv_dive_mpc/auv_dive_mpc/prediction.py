"""Condensed output prediction of the linearised model, eq. (48)-(51).

With the incremental input of eq. (49), u(k+i) = u(k-1) + sum_{j<=min(i,Nu-1)} du_j
(the input is held after the Nu-th move: move blocking beyond Nu), the stacked
outputs y = [y(k+1); ...; y(k+Np)] (y = [z, theta], so 2 Np rows) are

    y = Psi x^(k) + Gamma u(k-1) + Theta du + Phi_c c                 (eq. 50)

with Psi = [C Abar; ...; C Abar^Np], Gamma_i = sum_{l<i} C Abar^l B, column j of
Theta = Gamma shifted down by j blocks (eq. 51), and Phi_c c the free response
to the constant per-step term c (the affine term of the Taylor form, E4, plus
an optional disturbance feed-forward, eq. 46/E7; zero in the printed form).

The powers C Abar^l are built by doubling (log2 Np batched matrix products)
rather than a Python loop of Np products.  ``BandPrediction`` (the controller's
per-step path) gets the same Theta and free response from one banded
triangular solve (LAPACK dtbtrs).  Pure numpy/scipy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dtbtrs


@dataclass(frozen=True)
class Prediction:
    """Matrices of eq. (50)-(51) for one linearisation point."""

    Psi: np.ndarray     # (2 Np, 4)
    Gamma: np.ndarray   # (2 Np,)
    Theta: np.ndarray   # (2 Np, Nu)
    offset: np.ndarray  # (2 Np,): Phi_c c

    def predict(self, x0: np.ndarray, u_prev: float, du: np.ndarray) -> np.ndarray:
        """Stacked outputs of eq. (50)."""
        return self.Psi @ x0 + self.Gamma * u_prev + self.Theta @ du + self.offset


def output_powers(Abar: np.ndarray, C: np.ndarray, n: int) -> np.ndarray:
    """[C, C Abar, ..., C Abar^(n-1)] as an (n, p, 4) array, by doubling."""
    p, nx = C.shape
    P = np.empty((n, p, nx))
    P[0] = C
    filled = 1
    Apow = Abar
    while filled < n:
        m = min(filled, n - filled)
        # C Abar^(filled + l) = (C Abar^l) Abar^filled for l < m
        np.matmul(P[:m], Apow, out=P[filled:filled + m])
        filled += m
        if filled < n:                # here m == filled / 2: square the power
            Apow = Apow @ Apow
    return P


def prediction_matrices(Abar: np.ndarray, B: np.ndarray, C: np.ndarray, Np: int, Nu: int,
                        c: np.ndarray | None = None, block: int = 1,
                        known: np.ndarray | None = None) -> Prediction:
    """Psi, Gamma, Theta of eq. (51) and the free response to c, for any Np >= Nu block.

    ``block`` = 1 is eq. (51): decision j is the input increment at prediction
    step j.  ``block`` = b > 1 (rate blocking): decision j is a per-step
    increment repeated over steps j b .. (j+1) b - 1, i.e. the input ramps over
    each block and is held after the Nu-th block, so Nu decisions can use the
    whole rate limit over Nu b steps.  Column j of Theta is then the sum of the
    eq. (51) columns of its block.
    """
    P = output_powers(Abar, C, Np + 1)          # C Abar^l, l = 0..Np
    p = C.shape[0]
    Psi = P[1:].reshape(Np * p, -1)
    Gam = np.cumsum(P[:Np] @ B, axis=0)         # (Np, p): sum_{l<i} C Abar^l B
    Gamma = Gam.reshape(Np * p)
    Theta = np.zeros((Np * p, Nu))
    if block == 1:
        for j in range(Nu):
            Theta[p * j:, j] = Gamma[:p * (Np - j)]
    else:
        # cumG[m] = sum_{l<m} Gam[l]; a move repeated over steps s0..s1-1 gives
        # output block i (0-based) the sum of Gam[i-s] = cumG[i-s0+1] - cumG[i-s1+1].
        cumG = np.zeros((Np + 1, p))
        np.cumsum(Gam, axis=0, out=cumG[1:])
        i = np.arange(Np)
        for j in range(Nu):
            s0, s1 = j * block, (j + 1) * block
            hi = np.clip(i - s0 + 1, 0, Np)
            lo = np.clip(i - s1 + 1, 0, Np)
            Theta[:, j] = (cumG[hi] - cumG[lo]).reshape(Np * p)
    if c is None:
        offset = np.zeros(Np * p)
    else:
        offset = np.cumsum(P[:Np] @ c, axis=0).reshape(Np * p)
    if known is not None:   # output response to a known input sequence (disturbance.py)
        offset = offset + known
    return Prediction(Psi=Psi, Gamma=Gamma, Theta=Theta, offset=offset)


def ramp_matrix(Np: int, Nu: int, block: int = 1) -> np.ndarray:
    """S (Nu Np, Np) with Theta_j = S_j h, h = [C B; C Abar B; ...; C Abar^(Np-1) B] the
    Markov parameters: the blocked ramp of eq. (49)/(51) as one fixed 0/1/2/... matrix.

    Output block i of column j of Theta is sum_{s0 <= s < s1} Gam[i - s] with
    Gam[m] = sum_{l <= m} h[l] (``prediction_matrices``), i.e. h[l] counted
    once per s in [s0, s1) with s <= i - l: an integer count, built once.
    """
    S = np.zeros((Nu, Np, Np))
    i = np.arange(Np)[:, None]
    l = np.arange(Np)[None, :]
    for j in range(Nu):
        s0, s1 = j * block, (j + 1) * block
        # number of s in [s0, min(s1, i - l + 1))
        S[j] = np.clip(np.minimum(s1, i - l + 1) - s0, 0, None)
    return S.reshape(Nu * Np, Np)


def simulate_linear(Abar: np.ndarray, B: np.ndarray, C: np.ndarray, x0: np.ndarray,
                    u_prev: float, du: np.ndarray, Np: int, c: np.ndarray | None = None,
                    block: int = 1) -> np.ndarray:
    """Direct step-by-step simulation of x+ = Abar x + B u + c with the blocked
    incremental input of eq. (49); the reference for the prediction tests."""
    x = np.array(x0, float)
    u = float(u_prev)
    cc = np.zeros(len(x)) if c is None else c
    out = []
    for i in range(Np):
        if i // block < len(du):
            u = u + float(du[i // block])
        x = Abar @ x + B * u + cc
        out.append(C @ x)
    return np.concatenate(out)


class BandPrediction:
    """Theta and the free response of eq. (50)-(51) from one banded triangular solve
    (the per-step hot path of ``MpcNmol``; ``prediction_matrices`` is the reference).

    The stacked states X = [x(0); x(1); ...; x(Np)] of x(i+1) = Abar x(i) + r(i)
    solve T X = R with T = I - (shift (x) Abar): unit lower block-bidiagonal, band
    width 2 nx - 1.  Forward substitution on T is the recursion itself, so one
    LAPACK call (dtbtrs) gives, column by column of R,

    * column j < Nu: column j of Theta (eq. 51) as state responses, x(0) = 0 and
      r(i) = B s_j(i), s_j(i) = clip(i - j b + 1, 0, b) the blocked ramp of
      eq. (49) (b = move block: the input change after step i of decision j);
    * column Nu: the free response, x(0) = x^ and r(i) = B u(k-1) + c.

    No powers of Abar, no Markov parameters, no ramp matrix; C Abar^l x and
    the ramp sums appear only as what the recursion produces.  The output rows
    are picked by C, which must select state rows (``selection``).

    Buffers are kept (a step writes only what changes): the band storage ``ab``
    of T, where ``set_block`` rewrites the top-left 2x2 of Abar (the only part
    the linearisation changes, eq. 43: g acts on w, q through w, q), and ``Xb``
    = [R | output masks], overwritten in place by the solve.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray, Np: int, Nu: int, block: int = 1):
        nx = A.shape[0]
        self.nx, self.Np, self.Nu = nx, int(Np), int(Nu)
        self.rows = self.selection(C)
        if self.rows is None:
            raise ValueError("BandPrediction needs C to select state rows")
        n = nx * (Np + 1)
        self.n = n
        # lower band storage: ab[i - j, j] = T[i, j]; the diagonal (1) is implied (diag='U')
        self.ab = np.zeros((2 * nx, n), order="F")
        self.ab[0] = 1.0
        abv = self.ab[:, :nx * Np].reshape(2 * nx, Np, nx)   # view: abv[nx + r - s, l, s] = T[nx(l+1) + r, nx l + s]
        for r in range(nx):
            for s in range(nx):
                abv[nx + r - s, :, s] = -A[r, s]
        self._blk = (abv[nx, :, 0], abv[nx - 1, :, 1], abv[nx + 1, :, 0], abv[nx, :, 1])
        # right-hand sides of the Theta columns (fixed: B does not depend on x^)
        i = np.arange(Np)
        self.R0 = np.zeros((n, Nu), order="F")
        for j in range(Nu):
            s = np.clip(i - j * block + 1, 0, block).astype(float)
            self.R0[nx:, j] = (s[:, None] * np.asarray(B, float)[None, :]).reshape(-1)
        p = len(self.rows)
        # Xb = [Theta columns | free | one mask column per output]; the masks sum the
        # weighted responses per output (the reference's share of F, eq. 58)
        self.Xb = np.zeros((n, Nu + 1 + p), order="F")
        for o, r in enumerate(self.rows):
            self.Xb[nx + r::nx, Nu + 1 + o] = 1.0
        self.X = self.Xb[:, :Nu + 1]                  # F-contiguous: solved in place
        self._X_addr = self.X.ctypes.data
        self.XT = self.Xb.T[:Nu + 1]                  # (Nu + 1, n) rows: Theta_0.., free
        self.x0 = self.Xb[:nx, Nu]
        self.forcing = self.Xb[nx:, Nu].reshape(Np, nx)

    @staticmethod
    def selection(C: np.ndarray):
        """The state rows C picks (C = rows of the identity), else None."""
        C = np.asarray(C, float)
        rows = []
        for row in C:
            nz = np.flatnonzero(row)
            if len(nz) != 1 or row[nz[0]] != 1.0:
                return None
            rows.append(int(nz[0]))
        return tuple(rows)

    def set_block(self, a00: float, a01: float, a10: float, a11: float) -> None:
        """Abar[:2, :2] = [[a00, a01], [a10, a11]] in every block of T (the rest of Abar is A)."""
        b00, b01, b10, b11 = self._blk
        b00.fill(-a00)
        b01.fill(-a01)
        b10.fill(-a10)
        b11.fill(-a11)

    def solve(self, x0, forcing) -> np.ndarray:
        """Fill R (x(0) = ``x0``, r(i) = ``forcing`` for every i) and solve in place;
        returns Xb (the state responses, then the masks)."""
        Xb = self.Xb
        Xb[:, :self.Nu] = self.R0
        self.x0[:] = x0
        self.forcing[:] = forcing
        out, info = dtbtrs(self.ab, self.X, uplo="L", diag="U", overwrite_b=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"dtbtrs info {info}")
        if out.ctypes.data != self._X_addr:     # f2py copied after all: keep Xb the result
            self.X[:] = out
        return Xb

