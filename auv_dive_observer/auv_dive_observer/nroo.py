"""Nonlinear reduced-order observer, recursion (38)-(39) with erratum E3.

chi(k+1) = Phi chi(k) + (C_perp - G C) g(x^(k)) + (Phi G + A12 - G A22) y(k) + (B1 - G B2) u(k)
x^(k)    = T^-1 [chi(k) + G y(k); y(k)]                                        (39)

with Phi = A11 - G A21.  The paper prints the y(k) coefficient as Phi + (A12 - G A22)
(a G dropped when substituting chi = z1^ - G y into (37)); ``printed_eq38=True``
reproduces that form, which does not track the state (SPEC E3).  Start (E15):
z1^(0) = 0, so chi(0) = -G y(0) and x^(0) = T^-1 [0; y(0)].
"""
from __future__ import annotations

import math

import numpy as np

from auv_dive_msgs_py.errors import BadInput

from .transform import Partition, partition


class GTerm:
    """Scalar evaluation of the model's g (eq. 42) on the basis x1|x1|, x2|x2|, x1 x2.

    Only rows 1-2 of g are nonzero (DiscreteModel contract); returns (g1, g2).
    """

    __slots__ = ("c",)

    def __init__(self, g_coeffs: np.ndarray):
        c = np.asarray(g_coeffs, float)
        self.c = tuple(float(v) for v in c.ravel())

    def __call__(self, x1: float, x2: float) -> tuple[float, float]:
        c = self.c
        b0 = x1 * abs(x1)
        b1 = x2 * abs(x2)
        b2 = x1 * x2
        return (c[0] * b0 + c[1] * b1 + c[2] * b2, c[3] * b0 + c[4] * b1 + c[5] * b2)


#: |x^|^2 above this is treated as divergence (states are O(1) in SI units).
DIVERGENCE_SQ = 1e12
#: Larger |y| entries are rejected as corrupt (no depth in m or angle in rad comes near).
Y_ABS_MAX = 1e6


class _ObserverBase:
    """Shared bookkeeping: validation of y/u, fault flag, input hold."""

    kind = "base"

    def __init__(self, model):
        self.model = model
        self.n, self.p = model.A.shape[0], model.C.shape[0]
        self._g = GTerm(model.g_coeffs)
        self._A = np.array(model.A, float)
        self._B = np.array(model.B, float).reshape(self.n)
        self._C = np.array(model.C, float)
        self.last_fault: str | None = None
        self.reset()

    def reset(self, x0=None) -> None:
        """Forget the past; the next update() initialises from y(0).

        x0 (optional, for tests and warm starts): the initial state guess whose
        unmeasured part replaces z1^(0) = 0 (E15).
        """
        self._started = False
        self._xhat = np.zeros(self.n)
        self._u_hold = 0.0
        self.last_fault = None
        self.n_faults = 0        # samples with a fault since reset()
        self._x0 = None
        if x0 is not None:
            x0 = np.asarray(x0, float).reshape(-1)
            if x0.shape[0] != self.n or not np.all(np.isfinite(x0)):
                raise BadInput(f"initial state must be {self.n} finite numbers")
            self._x0 = x0

    @property
    def xhat(self) -> np.ndarray:
        return self._xhat.copy()

    def _predict(self, x: np.ndarray, u: float) -> np.ndarray:
        """Model prediction A x + g(x) + B u (eq. 5 without w)."""
        g1, g2 = self._g(x[0], x[1])
        xn = self._A @ x + self._B * u
        xn[0] += g1
        xn[1] += g2
        return xn

    def _read(self, y_k, u_prev):
        """(y as float array or None if non-finite, u as float with hold, fault list)."""
        faults = []
        y = np.asarray(y_k, dtype=float).reshape(-1)
        if y.shape[0] != self.p:
            raise BadInput(f"measurement must have {self.p} entries, got {y.shape[0]}")
        if not (math.isfinite(y[0]) and all(math.isfinite(v) for v in y[1:])):
            faults.append("nonfinite_y")
            y = None
        elif float(np.max(np.abs(y))) > Y_ABS_MAX:
            # Finite but far beyond any depth or angle: a corrupt sample whose products
            # (G y, the quadratic drag) would overflow; reject it like a NaN.
            faults.append("out_of_range_y")
            y = None
        try:
            u = float(u_prev) if u_prev is not None else self._u_hold
        except (TypeError, ValueError):
            u = float("nan")
        if not math.isfinite(u):
            # The applied command is unknown: assume the actuator held the last good one.
            faults.append("nonfinite_u")
            u = self._u_hold
        self._u_hold = u
        return y, u, faults


class NROO(_ObserverBase):
    """NROO of section 3.3: ``update(y_k, u_prev) -> x^(k)`` (eq. 38-39)."""

    kind = "nroo"

    def __init__(self, model, G, *, printed_eq38: bool = False, part: Partition | None = None):
        part = part or partition(model.A, model.B, model.C, model.D)
        r, p = part.n - part.p, part.p
        G = np.asarray(G, float)
        if G.shape != (r, p) or not np.all(np.isfinite(G)):
            raise BadInput(f"NROO gain G must be a finite {r}x{p} matrix, got shape {G.shape}")
        if printed_eq38 and r != p:
            raise BadInput("printed_eq38 needs n - p = p (the printed form adds an (n-p)x(n-p) and an (n-p)xp matrix)")
        self.part = part
        self.G = G
        self.printed_eq38 = bool(printed_eq38)
        Phi = part.A11 - G @ part.A21
        self.Phi = Phi
        # y(k) coefficient of (38): corrected (E3) or as printed.
        self.Gam_y = (Phi if printed_eq38 else Phi @ G) + part.A12 - G @ part.A22
        # (C_perp - G C) g: g has nonzero rows 1-2 only.
        self.Gam_g = (part.C_perp - G @ part.C)[:, :2].copy()
        self.Gam_u = (part.B1 - G @ part.B2).reshape(r)
        Tinv1, Tinv2 = part.Tinv[:, :r], part.Tinv[:, r:]
        # x^ = T^-1 [chi + G y; y] = H_chi chi + H_y y   (39)
        self.H_chi = Tinv1.copy()
        self.H_y = Tinv1 @ G + Tinv2
        self._r = r
        super().__init__(model)

    def reset(self, x0=None) -> None:
        super().reset(x0)
        self._chi = np.zeros(self._r)
        self._y_prev = np.zeros(self.p)

    @property
    def chi(self) -> np.ndarray:
        return self._chi.copy()

    def update(self, y_k, u_prev=None) -> np.ndarray:
        """Estimate x^(k) from y(k) and the command applied over [t_{k-1}, t_k)."""
        y, u, faults = self._read(y_k, u_prev)
        if not self._started:
            if y is None:
                self.last_fault = "nonfinite_y_at_start"
                self.n_faults += 1
                return self._xhat.copy()
            # E15: z1^(0) = 0  ->  chi(0) = -G y(0)  (or z1^(0) = C_perp x0 if given).
            z10 = 0.0 if self._x0 is None else self.part.C_perp @ self._x0
            self._chi = z10 - self.G @ y
            self._started = True
        else:
            x = self._xhat
            g1, g2 = self._g(x[0], x[1])
            Gg = self.Gam_g
            self._chi = (self.Phi @ self._chi + self.Gam_y @ self._y_prev + self.Gam_u * u
                         + Gg[:, 0] * g1 + Gg[:, 1] * g2)
            if y is None:
                # Reject y(k): substitute its model prediction; the innovation is then
                # zero and x^(k) equals the open-loop prediction from x^(k-1).
                y = self._C @ self._predict(x, u)
        xh = self.H_chi @ self._chi + self.H_y @ y
        if not float(xh @ xh) < DIVERGENCE_SQ:
            # A diverging estimate (e.g. an over-large G with noise feeding the quadratic
            # drag) must not reach the controller: restart from y(k) as at k = 0 (E15).
            faults.append("diverged_reset")
            self._chi = -(self.G @ y)
            xh = self.H_chi @ self._chi + self.H_y @ y
        self._xhat = xh
        self._y_prev = y
        self.last_fault = ",".join(faults) if faults else None
        self.n_faults += bool(faults)
        return self._xhat.copy()
