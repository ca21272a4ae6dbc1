"""Controller configuration and the named tunings (SPEC E8, E9, E14).

``TUNINGS["paper"]`` is the printed configuration of section 5.2 exactly:
Np = 30, Nu = 2, Q = I (2 Np x 2 Np, E14), R = 10, |delta| <= 30 deg,
5 deg/s (= 0.05 deg per 10 ms step, E9), -90 <= theta <= 90 deg, the printed
linearisation (eq. 40, E4), no disturbance feed-forward (E7), Hildreth, and the
prediction step equal to Ts.  It does not close the loop (E8).

``TUNINGS["default"]`` is the tuning found by measurement (see docs/theory.md,
Tunings, and tests/test_mpc_closed_loop.py).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields, replace

from auv_dive_msgs_py.scenario.errors import BadInput, as_integer, as_number
from auv_dive_msgs_py.vehicle.model import DELTA_MAX_RAD, DELTA_RATE_MAX_RAD_S

LINEARISATIONS = ("printed", "affine")
QP_SOLVERS = ("hildreth", "daqp")


@dataclass(frozen=True)
class MpcConfig:
    """Everything that defines the MPC-NMOL / NMPC problem (eq. 48-58).

    Np, Nu       prediction and control horizons (input held after Nu moves)
    move_block   prediction steps per move (1 = eq. 49: one increment per step;
                 b > 1: each decision is a per-step increment repeated over b
                 steps, so the input ramps; Nu b <= Np)
    Tp           prediction step in s (None: the model's Ts). The QP is re-solved
                 every Ts; the first move, an increment per Tp, is applied as a
                 ramp: delta(k) = delta(k-1) + du_0 Ts/Tp (so the applied rate
                 is du_0/Tp <= rate_max).
    q_depth, q_pitch   per-step output weights (Q = diag, E14)
    r            input-increment weight (R = r I_Nu)
    terminal_weight    factor on Q at the last prediction step (1 = none)
    delta_max_rad, rate_max_rad_s   |delta| and |d delta/dt| limits
    theta_min_rad, theta_max_rad    pitch bounds (None, None: no pitch rows in the QP; the
                 reference is then unbounded); z_min, z_max optional depth bounds
    linearisation  "printed" (eq. 40) or "affine" (Taylor, E4)
    disturbance_ff feed forward the one-step model error of eq. (46) (E7)
    offset_free  use the observer's bias estimate: constant load in the prediction
                 and the steady-state target (disturbance.py)
    disturbance_forecast  use the observer's oscillator states: the load
                 forecast over the horizon as a known input (disturbance.py)
    forecast_zeta_scale  the forecast's oscillators ring with damping ratio zeta x this
                 (1: the observer's own model)
    fin_estimate the online estimate F^ of the fin effectiveness (the estimation
                 side's, auv_dive_observer.fin_effectiveness, taken with
                 set_fin_gain) scales the input moves in eq. (50)
    qp_solver    "hildreth" (eq. 64-69) or "daqp" (exact active set)
    hildreth_max_iter, hildreth_tol   iteration cap and relative stopping tolerance
    hildreth_polish  solve eq. (62)-(63) on the active set Hildreth has found and
                 accept it when it satisfies KKT (same minimiser, fewer sweeps)
    guidance_kz, guidance_kzd, guidance_tau, guidance_theta_max_rad
                 depth guidance (issue 24, guidance.py; MPC-NMOL only): the pitch the
                 MPC tracks is theta_s + sat(-kz (z_ref - z^) + kzd zdot_f,
                 +-theta_max), zdot_f the rate of z^ filtered over guidance_tau s;
                 guidance_kz = guidance_kzd = 0: off (the reference as given);
                 guidance_ki (rad/(m s)) a depth integral in it;
                 guidance_depth_band (m) > 0: the kz term is a depth hold engaged at
                 capture, -kz sat(e, +-band), on once |e| < band (0: always on, unsaturated)
    bias_tau     time constant (s) of a low-pass on the offset-free bias b^ before
                 the MPC uses it (guidance.BiasLowPass; 0: none)
    exact_fallback  a QP Hildreth cannot decide (E's condition number above
                 mpc.HILDRETH_COND_MAX, no convergence in hildreth_max_iter, or no
                 solution) is solved exactly (hildreth.solve_qp2 for Nu = 2, DAQP
                 otherwise); False: the input/rate box fallback, as the paper
    """

    Np: int = 30
    Nu: int = 2
    move_block: int = 1
    Tp: float | None = None
    q_depth: float = 1.0
    q_pitch: float = 1.0
    r: float = 10.0
    terminal_weight: float = 1.0
    delta_max_rad: float = DELTA_MAX_RAD
    rate_max_rad_s: float = DELTA_RATE_MAX_RAD_S
    theta_min_rad: float | None = -math.radians(90.0)
    theta_max_rad: float | None = math.radians(90.0)
    z_min: float | None = None
    z_max: float | None = None
    linearisation: str = "printed"
    disturbance_ff: bool = False
    offset_free: bool = False
    disturbance_forecast: bool = False
    fin_estimate: bool = False
    qp_solver: str = "hildreth"
    hildreth_max_iter: int = 500
    hildreth_tol: float = 1e-10
    hildreth_polish: bool = False
    exact_fallback: bool = True
    guidance_kz: float = 0.0
    guidance_ki: float = 0.0
    guidance_kzd: float = 0.0
    guidance_tau: float = 0.5
    guidance_theta_max_rad: float = math.radians(30.0)
    guidance_depth_band: float = 0.0
    bias_tau: float = 0.0
    forecast_zeta_scale: float = 1.0

    def __post_init__(self):
        for name in ("Np", "Nu", "move_block", "hildreth_max_iter"):
            object.__setattr__(self, name, as_integer(name, getattr(self, name), lo=1))
        if self.Np < self.Nu:
            raise BadInput(f"Np ({self.Np}) must be >= Nu ({self.Nu})")
        if self.Np < self.Nu * self.move_block:
            raise BadInput(f"Np ({self.Np}) must be >= Nu * move_block ({self.Nu} * {self.move_block})")
        for name in ("q_depth", "q_pitch", "r", "terminal_weight", "delta_max_rad",
                     "rate_max_rad_s", "hildreth_tol", "forecast_zeta_scale"):
            object.__setattr__(self, name, as_number(name, getattr(self, name), positive=True))
        if self.Tp is not None:
            object.__setattr__(self, "Tp", as_number("Tp", self.Tp, positive=True))
        for name in ("guidance_kz", "guidance_ki", "guidance_kzd", "guidance_tau", "guidance_depth_band",
                     "bias_tau"):
            object.__setattr__(self, name, as_number(name, getattr(self, name), nonneg=True))
        object.__setattr__(self, "guidance_theta_max_rad",
                           as_number("guidance_theta_max_rad", self.guidance_theta_max_rad, positive=True))
        if (self.theta_min_rad is None) != (self.theta_max_rad is None):
            raise BadInput("theta_min_rad and theta_max_rad are both numbers or both None (no pitch rows)")
        if self.theta_min_rad is not None:
            tmin = as_number("theta_min_rad", self.theta_min_rad)
            tmax = as_number("theta_max_rad", self.theta_max_rad)
            if tmin > tmax:
                raise BadInput(f"theta_min_rad ({tmin}) > theta_max_rad ({tmax})")
            object.__setattr__(self, "theta_min_rad", tmin)
            object.__setattr__(self, "theta_max_rad", tmax)
        for name in ("z_min", "z_max"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, as_number(name, v))
        if self.z_min is not None and self.z_max is not None and self.z_min > self.z_max:
            raise BadInput(f"z_min ({self.z_min}) > z_max ({self.z_max})")
        if self.linearisation not in LINEARISATIONS:
            raise BadInput(f"linearisation must be one of {', '.join(LINEARISATIONS)}, got {self.linearisation!r}")
        if self.qp_solver not in QP_SOLVERS:
            raise BadInput(f"qp_solver must be one of {', '.join(QP_SOLVERS)}, got {self.qp_solver!r}")
        for name in ("disturbance_ff", "hildreth_polish", "offset_free", "disturbance_forecast",
                     "fin_estimate", "exact_fallback"):
            if not isinstance(getattr(self, name), bool):
                raise BadInput(f"{name} must be true or false, got {getattr(self, name)!r}")

    def with_overrides(self, **overrides) -> "MpcConfig":
        """A copy with some fields replaced (validated again); unknown names -> BadInput."""
        names = {f.name for f in fields(self)}
        for k in overrides:
            if k not in names:
                raise BadInput(f"unknown MPC option {k!r}")
        return replace(self, **overrides)

    @property
    def guidance_on(self) -> bool:
        return self.guidance_kz > 0.0 or self.guidance_kzd > 0.0

    def prediction_step(self, Ts: float) -> float:
        return Ts if self.Tp is None else self.Tp


#: The printed configuration of section 5.2 (eq. 75), exactly.
PAPER = MpcConfig()

#: The measured default (SPEC E8; grid and results in docs/theory.md, Tunings):
#: 0.1 s prediction step, 6 s horizon, two ramp moves of 1.5 s each (rate
#: blocking), per-step weights depth 0.1 / pitch 1, R = 10, the printed 30 deg,
#: 5 deg/s and +-90 deg limits, affine (Taylor) linearisation, Hildreth with
#: the active-set polish.  Case 1, true state: settles in 23.5 s (paper plant)
#: and 23.8 s (remus plant).  move_block = 10 settles faster (14.9 s / 20.3 s)
#: but lost the remus plant in waves with seed 1; 15 survived seeds 0-2.
#: offset_free: the observer's bias estimate enters the prediction and the
#: steady-state target (issue 17; disturbance.py); without an estimate (e.g.
#: the FOO, or a bare controller) the controller is the one above.
#: fin_estimate: the online fin-effectiveness estimate F^ scales the input moves
#: (issue 17, fin lift x 0.25 / 0.5; auv_dive_observer/fin_effectiveness.py, filtered and gated: F^ = 1 exactly on the
#: nominal hull, calm or in waves, with or without sensor noise, measured).
#: hildreth_max_iter 30 (issue 24, real time): a QP Hildreth has not solved in 30 sweeps goes
#: to the exact solve at once.  With 1000, Case 2 seeds 70 and 74 spent 1000 sweeps on a
#: degenerate dual (19 ms of CPU in one step); with 100 the worst step over 100 seas was still
#: 5.4 ms on an idle machine (seed 68: two 100-sweep passes, then the exact solve); with 30 that
#: step is 2.6 ms, and the commands are the same as with 1000 to 1e-13 (docs/controller_design.md);
#: on the two-move fast path the exact solve is of the same rows, without rebuilding the QP (mpc.py).
DEFAULT = MpcConfig(Np=60, Nu=2, move_block=15, Tp=0.1, q_depth=0.1, q_pitch=1.0, r=10.0,
                    linearisation="affine", disturbance_ff=False, qp_solver="hildreth",
                    hildreth_max_iter=30, hildreth_polish=True, offset_free=True, fin_estimate=True)
#: --tuning guided: the default plus depth-rate guidance (issue 24, guidance.py): the MPC
#: tracks the pitch theta_s + 0.6 zdot_f (zdot_f the rate of z^ filtered over 0.5 s), a
#: depth-rate damping through the pitch reference that leaves the equilibrium (zdot = 0)
#: and the offset-free depth term unchanged.  Better under waves (Case 2 depth RMS after
#: 30 s 0.244 m against 0.31 m over 100 seas, overshoot about halved), but it loses two
#: calm rows the default meets (settling 33 s against 24.5 s; fin lift x 0.25 ends
#: 0.085 m off at 60 s against the 0.05 m the default holds), so ``default`` is GUIDED in
#: waves only (``for_sea``): docs/controller_design.md.
GUIDED = dataclasses.replace(DEFAULT, guidance_kzd=0.6, guidance_tau=0.5)

#: The default loop in waves with the kf-wave observer's load forecast (``for_sea`` with
#: forecast; issue 24, docs/controller_design.md): GUIDED with the depth-rate guidance gain
#: 1.2 rad per m/s, no pitch rows in the QP, two moves of 1 s and a depth hold engaged at
#: capture.  Why 1.2 (with 1.5 s
#: moves): Case 2 / 3 seeds 0-19 depth RMS
#: after 30 s 0.205 / 0.202 m with 0.6, 0.199 / 0.196 with 0.9, 0.200 / 0.192 with 1.2,
#: 0.208 / 0.192 with 1.6; with model errors in waves (seeds 0-9) 1.2 against 0.6: -9 N with
#: fin x0.5 0.346 / 0.248 against 0.381 / 0.273 m, fin x0.25 0.392 / 0.336 against 0.464 /
#: 0.325.  Why no pitch rows: the printed +-90 deg bounds on a 6 s linear prediction that
#: carries the forecast load are crossed on 1-4 % of the steps (never by the vehicle: its
#: largest pitch in 1,000 seas is 57 deg), and each such step leaves the fast path for the full
#: QP (about 1.7 ms); without the rows the same seeds give the same depth RMS to 1 mm and
#: the median run's p99 step falls from 1.29 to 0.14 ms (Case 2 seeds 0-19).
#: Why two moves of 1 s (move_block 10, was 15 as in DEFAULT; 2026-12-25, third session): the
#: 1.5 s moves lagged the waves the faster the vehicle meets them.  In head seas (``--beta
#: 180``, seeds 0-9) the PID was 19 % better in Case 2; move_block 20 / 15 / 10 / 8 gave 0.165 /
#: 0.123 / 0.115 / 0.119 m (Case 2) and 0.135 / 0.120 / 0.108 / 0.111 m (Case 3), the PID 0.117 /
#: 0.116.  In the cases' sea (seeds 0-19) 0.186 / 0.185 m against 0.200 / 0.192 m with 15, held out
#: (1000-1019) 0.179 / 0.172 against 0.186 / 0.178; Np 40 / 80 with it: worse (0.547 / 0.221 m
#: Case 2).  Nu 3 of 1 s was as good in head seas but leaves the two-move fast path (p99 1 ms).
#: Why a depth hold at capture (guidance_kz 0.8 rad/m within a 0.3 m band: at most 14 deg;
#: fourth 2026-12-25 session): the MPC's small depth weight left a slow depth error.  On seeds
#: 20-59 0.173 / 0.170 m against 0.193 / 0.191, the dive unchanged; always on it steepened the
#: dive.  Cost: fin lift x0.25 in waves 0.480 / 0.461 against 0.399 / 0.324 m (seeds 0-9).
#: Why the forecast keeps the observer's damping (forecast_zeta_scale 1; sixth 2026-12-25
#: session): half of it (0.5) was 1-2 % better in the cases' sea (seeds 0-99 0.171 / 0.167
#: against 0.174 / 0.169 m, held out 0.171 / 0.166 against 0.174 / 0.168) and with the weak fin,
#: but 9-10 % worse in Case 2 with the Munk moment x0.25 / x1.5 and -9 N with fin x0.5, where
#: the default already loses to the PID or is closest to it.
#: The variants and the cards: docs/controller_design.md.
WAVES_FORECAST = dataclasses.replace(GUIDED, guidance_kzd=1.2, theta_min_rad=None, theta_max_rad=None,
                                     move_block=10, guidance_kz=0.8, guidance_depth_band=0.3)

TUNINGS: dict[str, MpcConfig] = {"paper": PAPER, "default": DEFAULT, "guided": GUIDED}


def for_sea(tuning, calm: bool, forecast: bool = False):
    """The configuration the tuning ``tuning`` (a name or an MpcConfig) runs with in a design
    sea that is ``calm`` or not (``Scenario.design_sea_calm``; issue 24), with or without the
    observer's load ``forecast`` (``Scenario.forecast_on``).

    ``"default"`` in waves with the forecast (the default loop there, ``Scenario.resolve_loop``)
    is ``WAVES_FORECAST``.

    ``"default"`` in waves without the forecast (``--observer nroo``) is ``"guided"``
    (``GUIDED``): the depth-rate guidance damps the
    wave-driven depth rate (Case 2 seeds 0-99, with the wave bias of ``loadmodel.BIAS_RW_WAVES``:
    depth RMS after 30 s 0.241 m, against 0.314 m for the earlier default without guidance and
    bias 0.5 / 0.03), while in calm water (with the calm bias) it settles the nominal dive in
    25.2 s against 24.6 s and leaves Munk x0.25 0.10 m off at 60 s against 0.043 m, so calm
    water keeps ``DEFAULT``.  Every other name (and an
    MpcConfig) is the same in both.  docs/controller_design.md has the measurements."""
    if tuning == "default" and not calm:
        return WAVES_FORECAST if forecast else "guided"
    return tuning


def resolve_tuning(tuning) -> MpcConfig:
    """A tuning name or an MpcConfig -> MpcConfig (BadInput for unknown names)."""
    if isinstance(tuning, MpcConfig):
        return tuning
    if isinstance(tuning, str) and tuning in TUNINGS:
        return TUNINGS[tuning]
    raise BadInput(f"unknown tuning {tuning!r} (choose from {', '.join(TUNINGS)} or pass an MpcConfig)")
