"""Online estimate of the fin effectiveness F (issue 17: a plant fin-lift error).

The offset-free design (disturbance.py) carries a fin-lift error Z_delta, M_delta
x F as part of the additive bias b^: at a steady state the error (F - 1) B delta_s
is a constant force in the range of D (B = D [Z_delta, M_delta]', loadmodel), so
it cannot be told from b by a third integrating state (rank condition, README).
The bias then holds the error at the *current* elevator only; every manoeuvre
changes it, and the MPC plans with an input gain that is wrong by F: for F = 0.25
the loop limit-cycles around the target (issue 17's table).  What the bias cannot
carry is the *gain*, and that is identifiable whenever the elevator moves.

Estimator (recursive least squares with exponential forgetting, Ljung &
Soderstrom 1983, "Theory and Practice of Recursive Identification", s2.6;
Astrom & Wittenmark, "Adaptive Control", 2nd ed., s2.2), scalar parameter
theta = F - 1 in the one-step residual of the design model of eq. (5):

    e(k) = [w, q]~(k+1) - ([A x~(k) + g(x~(k)) + B u(k)])_{w,q}
         = (F - 1) B_wq u(k) + D_wq w(k) + (model error)

* Regressor and data from the measured outputs, not from the observer's w^, q^:
  a model-based observer (the NROO, eq. 38-39) predicts w^, q^ with the design
  B, so its one-step residual shows F ~ 1 whatever the plant (measured: 0.88 for
  a plant at 0.25).  The outputs z, theta are measured (y = [z, theta], the
  NROO's z^, theta^ are y); w, q follow from their increments with the
  kinematics of eq. (1), z_dot = w cos(theta) - U sin(theta), theta_dot = q:
      w~(k) = ((z(k+1) - z(k))/Ts + U sin(th_m)) / cos(th_m),   th_m = (th(k) + th(k+1))/2
      q~(k) = (th(k+1) - th(k)) / Ts
  (for the printed ``paper`` model, whose z row is linear, its own rows).  The
  residual of step k is therefore available at k + 2.
* The constant part (the bias, a buoyancy or trim error, the fin error at the
  present elevator) is removed by a first-order high-pass of both e and u
  (time constant ``tau_hp``): e_h = (F - 1) B_wq u_h.  Theta is then
      theta = sum_j lam^(k-j) u_h(j) B_wq.e_h(j) / sum_j lam^(k-j) u_h(j)^2 |B_wq|^2,
  lam = exp(-Ts/tau_forget).
* Excitation guard: a sample enters (and the past is discounted) only when
  |u_h| >= ``u_excite``, so a held elevator neither forgets nor drifts; and
  only with the hull well under the surface (z >= ``z_min``), where the fin
  is in the water and the design model holds (the plant scales the fin lift
  by the wetted fraction).
* F^ = 1 until the information sum reaches ``info_min`` (about 1 deg of
  high-passed elevator for 1 s), then 1 + theta projected onto [f_min, f_max].

The controller (``MpcNmol``) uses F^ as the gain of its *input moves*: the
prediction of eq. (50) becomes y = Psi x^ + Gamma u(k-1) + F^ Theta du + Phi_c c,
i.e. x(i+1) = Abar x(i) + B u(k-1) + F^ B (u(i) - u(k-1)) + c + D_p b^.  The
constant part B u(k-1) + D_p b^ is left to the bias, which holds the fin error
at u(k-1); at a steady state du = 0 and the prediction, hence the target and
the offset-free property, are those of disturbance.py.  The steady-state
target pitch does not depend on the input gain at all (``SteadyTarget``
eliminates u with n = [B_q, -B_w], and n.(F B) = 0): only u_s would change,
and the cost does not use it.

Inputs are the estimate sequence x^(k) and the controller's own commands u(k-1),
so the in-process loop and the ROS graph (mpc_node) compute the same F^ from the
same doubles.  Pure Python floats (per-step cost ~ 5 us).
"""
from __future__ import annotations

import math

#: Defaults (module doc; measured on issue 17's Case 1 runs, README).
TAU_HP = 1.0          # s, high-pass of e and u (issue 17 runs: 3 s left fin x 0.25 at +0.076 m)
TAU_FORGET = 5.0      # s, forgetting horizon of the excited samples
U_EXCITE = 0.002      # rad (0.11 deg) of high-passed elevator
Z_MIN = 1.0           # m
INFO_MIN = 3e-4       # rad^2 s: sum of u_h^2 Ts before F^ leaves 1
F_MIN, F_MAX = 0.2, 5.0


class FinEffectivenessEstimator:
    """F^ from the output sequence and the commands (module doc).

    ``update(xhat, u_prev)`` once per control step with x^(k) and u(k-1); returns F^.
    """

    def __init__(self, model, *, tau_hp: float = TAU_HP, tau_forget: float = TAU_FORGET,
                 u_excite: float = U_EXCITE, z_min: float = Z_MIN, info_min: float = INFO_MIN,
                 f_min: float = F_MIN, f_max: float = F_MAX):
        A = model.A
        Ts = float(model.Ts)
        self.Ts = Ts
        # rows z, theta of the design model: z+ = z + Ts (kzw w - U theta), theta+ = theta + Ts kq q
        if A[2][1] != 0.0 or A[3][0] != 0.0 or A[2][2] != 1.0 or A[3][3] != 1.0:
            raise ValueError("FinEffectivenessEstimator needs the kinematic z, theta rows of eq. (5)")
        self.kzw = float(A[2][0]) / Ts
        self.kq = float(A[3][1]) / Ts
        self.U = -float(A[2][3]) / (Ts * self.kzw)
        self.linear_kinematics = getattr(model, "preset", "") == "paper"
        self.A2 = [[float(A[i][j]) for j in range(4)] for i in range(2)]
        self.G = [[float(v) for v in row] for row in model.g_coeffs]
        self.B2 = (float(model.B[0]), float(model.B[1]))
        self.b2 = self.B2[0] ** 2 + self.B2[1] ** 2
        self.a_hp = Ts / float(tau_hp)
        self.lam = math.exp(-Ts / float(tau_forget))
        self.u_excite = float(u_excite)
        self.z_min = float(z_min)
        self.info_min = float(info_min) / Ts          # in units of sum u_h^2
        self.f_min, self.f_max = float(f_min), float(f_max)
        self.reset()

    def reset(self) -> None:
        """F^ = 1, no information, no history."""
        self.F = 1.0
        self.R = 0.0          # sum lam^(k-j) u_h^2            (information)
        self.S = 0.0          # sum lam^(k-j) u_h B.e_h / |B|^2
        self.samples = 0
        self.forget_history()

    def forget_history(self) -> None:
        """Break the sample chain (a held or missing estimate); F^ and R, S are kept."""
        self._y = []          # last (z, theta) samples, at most 3
        self._u = []          # u(k-2), u(k-1) aligned with them
        self._lp = None       # low-pass states (e_w, e_q, u)

    def _wq(self, z0, th0, z1, th1):
        Ts = self.Ts
        if self.linear_kinematics:
            w = ((z1 - z0) / Ts + self.U * th0) / self.kzw
        else:
            thm = 0.5 * (th0 + th1)
            w = ((z1 - z0) / Ts + self.U * math.sin(thm)) / (self.kzw * math.cos(thm))
        return w, (th1 - th0) / (Ts * self.kq)

    def update(self, xhat, u_prev: float) -> float:
        z, th = float(xhat[2]), float(xhat[3])
        if not (math.isfinite(z) and math.isfinite(th) and math.isfinite(u_prev)):
            self.forget_history()
            return self.F
        y, us = self._y, self._u
        y.append((z, th))
        us.append(float(u_prev))      # u(k-1): the input over [k-1, k)
        if len(y) < 3:
            return self.F
        if len(y) > 3:
            del y[0], us[0]
        (z0, th0), (z1, th1), (z2, th2) = y
        u = us[1]                     # u over [k-2, k-1)
        w0, q0 = self._wq(z0, th0, z1, th1)
        w1, q1 = self._wq(z1, th1, z2, th2)
        (a00, a01, a02, a03), (a10, a11, a12, a13) = self.A2
        G = self.G
        b0, b1, b2 = w0 * abs(w0), q0 * abs(q0), w0 * q0
        B0, B1 = self.B2
        ew = w1 - (a00 * w0 + a01 * q0 + a02 * z0 + a03 * th0
                   + G[0][0] * b0 + G[0][1] * b1 + G[0][2] * b2 + B0 * u)
        eq = q1 - (a10 * w0 + a11 * q0 + a12 * z0 + a13 * th0
                   + G[1][0] * b0 + G[1][1] * b1 + G[1][2] * b2 + B1 * u)
        lp = self._lp
        if lp is None:                # start the high-pass at the first residual (no step)
            self._lp = [ew, eq, u]
            return self.F
        a = self.a_hp
        lp[0] += a * (ew - lp[0])
        lp[1] += a * (eq - lp[1])
        lp[2] += a * (u - lp[2])
        uh = u - lp[2]
        if z0 >= self.z_min and abs(uh) >= self.u_excite:
            lam = self.lam
            self.R = lam * self.R + uh * uh
            self.S = lam * self.S + uh * (B0 * (ew - lp[0]) + B1 * (eq - lp[1])) / self.b2
            self.samples += 1
            if self.R >= self.info_min:
                self.F = min(max(1.0 + self.S / self.R, self.f_min), self.f_max)
        return self.F
