"""Depth guidance for the MPC (issue 24): the cascade of a ship autopilot inside MPC-NMOL.

Successive loop closure (Fossen, Handbook of Marine Craft Hydrodynamics and Motion
Control, ch. 15: the depth loop around the pitch loop) gives the pitch the MPC tracks:

    theta_d(k) = sat(-k_z e - k_i I + k_zd zdot_f, +-theta_max),   e = z_ref - z^,

zdot_f the first-order filtered difference of z^ (time constant ``tau``), I the sum
of e Ts (conditional integration: only within ``I_BAND`` of the reference and while
theta_d is not saturated, so the dive does not wind it up).  The integral holds
depth where the trim theta_s is wrong (a model error the bias does not describe:
fin lift, Munk moment).  The MPC
then tracks [z_ref, theta_s + theta_d] (theta_s the offset-free trim of
``disturbance.SteadyTarget``) with a small depth weight: it is the pitch loop, with the
rate and angle limits as constraints.  Why: the MPC on its own predicts the
wave-driven heave velocity w^ through the Munk moment as if no further wave came and
answers it at wave frequency (measured: Case 2 depth RMS after 30 s 0.30 m against
0.25 m with w^ withheld); the depth loop closed on z^ and its filtered rate reacts
to the depth the waves leave, as the PID does.

``BiasLowPass``: the offset-free bias b^ the MPC uses, low-passed (time constant
``tau``, s).  The NROO's bias follows part of the wave load; its trim theta_s then
moves at wave frequency.  A constant bias passes unchanged (offset-free kept).

Pure Python floats (per-step cost ~1 us).
"""
from __future__ import annotations

import math


#: |e| (m) within which the depth integral runs.
I_BAND = 1.0


class DepthGuidance:
    """theta_d of the module doc; ``reset`` forgets the filter, the integral and the capture."""

    def __init__(self, Ts: float, k_z: float, k_zd: float, tau: float, theta_max: float, k_i: float = 0.0,
                 depth_band: float = 0.0):
        self.Ts, self.k_z, self.k_zd, self.theta_max = float(Ts), float(k_z), float(k_zd), float(theta_max)
        self.k_i = float(k_i)
        self.depth_band = float(depth_band)
        self.alpha = self.Ts / (float(tau) + self.Ts)
        self.reset()

    def reset(self) -> None:
        self.z_prev = None
        self.zdot = 0.0
        self.I = 0.0
        self.captured_ref = None     # z_ref at the last sample within depth_band (None: not captured)

    def forget_history(self) -> None:
        """Samples were missed: the next difference would span them."""
        self.z_prev = None

    def theta_d(self, z_hat: float, z_ref: float) -> float:
        zp = self.z_prev
        if zp is not None:
            self.zdot += self.alpha * ((z_hat - zp) / self.Ts - self.zdot)
        self.z_prev = z_hat
        e = z_ref - z_hat
        eb = self.depth_band
        if eb > 0.0:                 # depth hold engaged at capture (module doc)
            if -eb < e < eb:
                self.captured_ref = z_ref
            cr = self.captured_ref
            if cr is not None and abs(z_ref - cr) <= eb:
                ez = eb if e > eb else (-eb if e < -eb else e)
            else:
                ez = 0.0
        else:
            ez = e
        th = -self.k_z * ez - self.k_i * self.I + self.k_zd * self.zdot
        m = self.theta_max
        if -m < th < m:
            if self.k_i > 0.0 and abs(e) < I_BAND:
                self.I += e * self.Ts
            return th
        return m if th > 0 else -m


class BiasLowPass:
    """First-order low-pass of the bias entries of d^ (module doc)."""

    def __init__(self, Ts: float, tau: float, bias_slice: slice):
        self.alpha = float(Ts) / (float(tau) + float(Ts))
        self.sl = bias_slice
        self.reset()

    def reset(self) -> None:
        self.b = None

    def __call__(self, d):
        sl = self.sl
        b = d[sl]
        if self.b is None or not all(math.isfinite(v) for v in self.b):
            self.b = b.copy()
        else:
            self.b = self.b + self.alpha * (b - self.b)
        out = d.copy()
        out[sl] = self.b
        return out
