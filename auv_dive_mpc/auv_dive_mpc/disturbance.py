"""The estimated load in the MPC-NMOL prediction (issues 14, 17).

The prediction of eq. (50)-(51) is extended by a known input sequence:

    x(i+1) = Abar x(i) + B u(i) + c + v(i),   v(i) = D_p w^(k + i Tp + Tp/2)

where D_p is the design model's D at the prediction step Tp and w^ the load
forecast from the observer's load states d^ (``loadmodel``):

* bias (offset-free, ``MpcConfig.offset_free``): w^ = b^, held constant over
  the horizon; it goes into the constant term c;
* oscillators (``MpcConfig.disturbance_forecast``, ``--disturbance forecast``):
  w^(k + t) = Cw e^{Ac t} d^_osc, the expected free response of the oscillator
  model, sampled at the middle of each prediction step (a better hold of a
  1.2 rad/s load over 0.1 s than its start value).  Its output response is
  added to the free response (``prediction.forced_response``).

Steady-state target (offset-free tracking, Muske-Rawlings 1993 / Pannocchia-
Rawlings 2003).  With one input and two outputs a constant force cannot be
rejected in both z and theta: at an equilibrium z_dot = w - U theta = 0, and
the heave and pitch balances fix theta and delta once b is given.  The target
is therefore the equilibrium (x_s, u_s) of the design model with the bias,
    x_s = A x_s + g(x_s) + B u_s + D b^,   z_s = z_ref,
unique (4 equations in w, q, theta, delta; Newton from 0, 3 steps), and the MPC
tracks r = [z_ref, theta_s] instead of [z_ref, theta_ref].  Penalising only du
(eq. 56) and predicting with the same b^, the optimal du is 0 exactly when the
predicted outputs sit on r; the observer's integrating states make y -> C x^,
hence z -> z_ref: no steady-state depth offset.  theta_s is the trim pitch the
disturbance requires (theta_ref = 0 when b^ = 0, so the nominal loop is
unchanged).

``StateBiasEstimator``: the bias for ``--observer truth`` (the true state has no
load estimate): b^(k) = b^(k-1) + (Ts/tau) D_wq^-1 e(k), e the one-step error of
the design model's w, q prediction with b^ (tau = 0.5 s, ``TAU_STATE_BIAS``).
"""
from __future__ import annotations

import math

import numpy as np

from auv_dive_msgs_py.vehicle.loadmodel import LoadModel

#: Bound on the target pitch (rad): a diverging bias estimate must not ask for a loop.
THETA_TARGET_MAX = np.deg2rad(45.0)
_TH_MAX = float(THETA_TARGET_MAX)        # the same bound as a Python float (theta_of, per step)
#: Time constant of the state-based bias estimator (s).  Measured (Case 1, fin lift x 2):
#: 2 s chases the delta-proportional fin error late (z(60) - 5 = +0.067 m, 0.23 m after
#: 40 s), 1 s: -0.059 / 0.12 m, 0.5 s: -0.017 / 0.056 m; 4 s: +0.30 / 0.37 m.
TAU_STATE_BIAS = 0.5


def steady_target(model, b: np.ndarray, z_ref: float, iters: int = 3) -> tuple[np.ndarray, float]:
    """(x_s, u_s): the equilibrium of the design model under the load b at depth z_ref."""
    A, B, D = model.A, model.B, model.D
    s = np.zeros(4)                      # [w, q, theta, u]
    cols = [0, 1, 3]
    for _ in range(iters):
        x = np.array([s[0], s[1], z_ref, s[2]])
        F = (A - np.eye(4)) @ x + model.g(x) + B * s[3] + D @ b
        J = np.column_stack([(A - np.eye(4) + model.g_jacobian(x))[:, cols], B])
        s = s - np.linalg.solve(J, F)
    s[2] = min(max(s[2], -THETA_TARGET_MAX), THETA_TARGET_MAX)
    return np.array([s[0], s[1], z_ref, s[2]]), float(s[3])


class SteadyTarget:
    """``steady_target`` in closed form (the per-step cost of the Newton loop is ~0.1 ms).

    Rows z, theta of the design model are linear and free of g (Assumption 3) and
    z does not enter A: they give w = kw theta, q = kq theta.  Eliminating u
    from rows w, q with n = [B_q, -B_w] leaves, with the basis of g (eq. 42),
        alpha theta + beta theta|theta| + gamma theta^2 + n.(D b) = 0,
    a quadratic on each sign of theta; the root nearest the linear one is taken.
    """

    def __init__(self, model):
        A, B = np.asarray(model.A, float), np.asarray(model.B, float)
        Am = A - np.eye(4)
        cols = [0, 1, 3]
        # null direction of rows 2, 3 of (A - I) over [w, q, theta], scaled to theta = 1
        _, _, Vt = np.linalg.svd(Am[2:, :][:, cols])
        v = Vt[-1] / Vt[-1][2]
        self.kw, self.kq = float(v[0]), float(v[1])
        a = Am[:2, :][:, cols] @ v
        G = np.asarray(model.g_coeffs, float)
        c1 = G[:, 0] * self.kw * abs(self.kw) + G[:, 1] * self.kq * abs(self.kq)
        c2 = G[:, 2] * self.kw * self.kq
        n = np.array([B[1], -B[0]])
        self.n, self.alpha, self.beta, self.gamma = n, float(n @ a), float(n @ c1), float(n @ c2)
        self.D2 = np.asarray(model.D, float)[:2]
        (self.d00, self.d01), (self.d10, self.d11) = self.D2.tolist()
        self.n0, self.n1 = float(n[0]), float(n[1])
        # theta_of's per-sign constants: (sign, 2 a2, 4 a2), or (sign, None, None) where the
        # quadratic degenerates (|a2| < 1e-300: the linear root); the same numbers it formed per call
        al = self.alpha
        self._al2, self._nal = al * al, -al
        self._signs = []
        for sgn in (1.0, -1.0):
            a2 = self.gamma + sgn * self.beta
            self._signs.append((sgn, None, None) if abs(a2) < 1e-300 else (sgn, 2 * a2, 4 * a2))

    def theta(self, b) -> float:
        return self.theta_of(float(self.n @ (self.D2 @ b)))

    def theta_of(self, eps: float) -> float:
        """``theta`` given eps = n.(D b) (the step's hot path forms it in floats).

        Roots of alpha theta + a2 theta^2 + eps = 0 on each sign (a2 = gamma +- beta): of those
        on their sign's side, the one nearest the linear root -eps/alpha (itself if none)."""
        lin = -eps / self.alpha
        best = lin
        al2, nal = self._al2, self._nal
        for sgn, ta2, fa2 in self._signs:
            if ta2 is None:
                roots = (lin,)
            else:
                disc = al2 - fa2 * eps
                if disc < 0:
                    continue
                r = math.sqrt(disc)
                roots = ((nal + r) / ta2, (nal - r) / ta2)
            for th in roots:
                if th * sgn >= 0 and (best is lin or abs(th - lin) < abs(best - lin)):
                    best = th
        return min(max(best, -_TH_MAX), _TH_MAX)


class DisturbanceHook:
    """Everything the controller needs from a load estimate, at the prediction step Tp."""

    def __init__(self, base_model, pmodel, load: LoadModel, Np: int, *, bias: bool, forecast: bool,
                 bias_tau: float = 0.0, zeta_scale: float = 1.0):
        self.base, self.pmodel, self.Np = base_model, pmodel, int(Np)
        self.load = load
        self.use_bias = bool(bias and load.bias)
        self.bias_lp = None
        if self.use_bias and bias_tau > 0:
            from .guidance import BiasLowPass

            self.bias_lp = BiasLowPass(base_model.Ts, bias_tau, load.bias_slice)
        self.use_forecast = bool(forecast and load.has_waves)
        self.d = None
        self.target = SteadyTarget(base_model)
        self._Dp = np.asarray(pmodel.D, float).tolist()
        self._ib = load.bias_slice.start              # b^ = d[ib], d[ib + 1]
        if self.use_forecast:
            Tp = pmodel.Ts
            # the forecast's oscillators may ring longer than the observer's (zeta x zeta_scale):
            # the estimate is the observer's, only its extrapolation over the horizon changes
            lp = load.resampled(Tp, zeta_scale)
            lh = load.resampled(Tp / 2, zeta_scale)
            so = load.osc_slice
            Ap, Ah = lp.Ad[so, so], lh.Ad[so, so]
            Cw = load.Cw[:, so]
            # v(l) = D_p Cw Ap^l (Ah d_osc): the output of the cascade
            # [x; e](l+1) = [[Abar, D_p Cw], [0, Ap]] [x; e](l), x(0) = 0, e(0) = Ah d_osc
            self.Ap, self.Ah = Ap, Ah
            self.DpCw = pmodel.D @ Cw
            no = Ap.shape[0]
            self._Aaug = np.zeros((4 + no, 4 + no))
            self._Aaug[4:, 4:] = Ap
            self._Aaug[:4, 4:] = self.DpCw
            self._Caug = np.zeros((2, 4 + no))
            # the same v(l) as one product for the controller's banded solve: M[l] = D_p Cw Ap^l Ah
            M = np.empty((self.Np, 4, no))
            P = Ah
            for i in range(self.Np):
                M[i] = self.DpCw @ P
                P = Ap @ P
            self._M = M
            self._M_order = None          # (order, M with the rows in that order, (Np nx, no))

    def set(self, d) -> None:
        """The observer's load states for this sample (None: no estimate); the bias
        low-passed when ``bias_tau`` > 0."""
        self.d = None if d is None else np.asarray(d, float).reshape(-1)
        if self.bias_lp is not None and self.d is not None:
            self.d = self.bias_lp(self.d)

    def reset(self) -> None:
        """Forget the bias filter (the estimate is set each sample)."""
        if self.bias_lp is not None:
            self.bias_lp.reset()

    @property
    def active(self) -> bool:
        return self.d is not None and (self.use_bias or self.use_forecast)

    def fast_terms(self):
        """(D_p b^ as 4 floats or None, theta_s or None): ``bias_term`` and the target
        pitch of ``reference`` in Python floats, for the controller's per-step path."""
        if not self.use_bias:
            return None, None
        d = self.d.tolist()
        i = self._ib
        b0, b1 = d[i], d[i + 1]
        Dp = self._Dp
        if len(Dp) == 4:               # the AUV's 4 states written out (a comprehension is a call in 3.11)
            (p00, p01), (p10, p11), (p20, p21), (p30, p31) = Dp
            cb = [p00 * b0 + p01 * b1, p10 * b0 + p11 * b1, p20 * b0 + p21 * b1, p30 * b0 + p31 * b1]
        else:
            cb = [r0 * b0 + r1 * b1 for r0, r1 in Dp]
        t = self.target
        eps = t.n0 * (t.d00 * b0 + t.d01 * b1) + t.n1 * (t.d10 * b0 + t.d11 * b1)
        return cb, t.theta_of(eps)

    def bias_term(self) -> np.ndarray | None:
        """D_p b^ for the constant term c, or None."""
        if not self.use_bias:
            return None
        return self.pmodel.D @ self.load.bias_of(self.d)

    def sequence(self) -> np.ndarray | None:
        """v(i), i = 0..Np-1, shape (Np, 4) (for checks), or None."""
        if not self.use_forecast:
            return None
        e = self.Ah @ self.d[self.load.osc_slice]
        out = np.empty((self.Np, 4))
        for i in range(self.Np):
            out[i] = self.DpCw @ e
            e = self.Ap @ e
        return out

    def forcing_sequence(self, order) -> np.ndarray | None:
        """v(i), i = 0..Np-1, as (Np, 4) with the states in ``order`` (prediction.BandPrediction's),
        from one product with d^_osc; None without the forecast.  Added to the banded solve's
        right-hand side it gives ``output_response`` in the same solve as the free response."""
        if not self.use_forecast:
            return None
        cache = self._M_order
        if cache is None or cache[0] != tuple(order):
            Mo = np.ascontiguousarray(self._M[:, list(order), :]).reshape(self.Np * 4, -1)
            cache = self._M_order = (tuple(order), Mo)
        return (cache[1] @ self.d[self.load.osc_slice]).reshape(self.Np, 4)

    def output_response(self, Abar: np.ndarray, C: np.ndarray) -> np.ndarray | None:
        """Stacked y(k+1..k+Np) response of x(i+1) = Abar x(i) + v(i) from x = 0, or None.

        Output powers of the cascade (by doubling, prediction.output_powers) times
        its initial state: no Python loop over the horizon."""
        if not self.use_forecast:
            return None
        from .prediction import output_powers

        Aa = self._Aaug
        Aa[:4, :4] = Abar
        Ca = self._Caug
        Ca[:, :4] = C
        P = output_powers(Aa, Ca, self.Np + 1)
        xi0 = np.zeros(Aa.shape[0])
        xi0[4:] = self.Ah @ self.d[self.load.osc_slice]
        return (P[1:] @ xi0).reshape(-1)

    def reference(self, ref: np.ndarray) -> np.ndarray:
        """[z_ref, theta_s] with the bias (module doc), else ref."""
        if not self.use_bias:
            return ref
        return np.array([ref[0], self.target.theta(self.load.bias_of(self.d)) + ref[1]])


class StateBiasEstimator:
    """Bias from the true state (module doc); ``update(x, u_prev) -> d`` = [b_Z, b_M]."""

    def __init__(self, model, tau: float | None = None):
        self.model = model
        tau = TAU_STATE_BIAS if tau is None else tau
        self.gain = (model.Ts / tau) * np.linalg.inv(model.D[:2, :2])
        self.reset()

    def reset(self) -> None:
        self.b = np.zeros(2)
        self.x_prev = None

    def update(self, x, u_prev, gain: float = 1.0) -> np.ndarray:
        x = np.asarray(x, float)
        if self.x_prev is not None and np.all(np.isfinite(x)) and np.isfinite(u_prev):
            pred = self.model.step(self.x_prev, gain * float(u_prev), self.b)
            self.b = self.b + self.gain @ (x[:2] - pred[:2])
        self.x_prev = x.copy() if np.all(np.isfinite(x)) else None
        return self.b.copy()
