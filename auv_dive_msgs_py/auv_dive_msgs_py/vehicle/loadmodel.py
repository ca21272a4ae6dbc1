"""Disturbance model shared by the load-estimating observers and the MPC forecast.

The design model of eq. (5), x(k+1) = A x + g(x) + B u + D w, treats the wave
load w = [Z_wave, M_wave] as unknown.  The paper notes (section 4.2) that it
"can be considered as the state disturbance"; here it gets a model, so that an
observer can estimate it and the MPC can forecast it (issues 14 and 17):

    w = Cw d,   d(k+1) = Ad d(k) + noise,
    d = [xi_Z, xi_Z', xi_M, xi_M', b_Z, b_M]     (parts optional)

* Oscillators (the wave part).  Each load channel is the output xi of a
  second-order oscillator  xi'' + 2 zeta w0 xi' + w0^2 xi = n(t), white n of
  intensity 4 zeta w0^3 sigma^2 (so the stationary std of xi is sigma).  Its
  spectrum peaks at w0; zeta sets the bandwidth.
  Identification (``identify_oscillators``), from the sea state alone, no
  measured data: the Pierson-Moskowitz spectrum of eq. (6) is mapped to the
  load of the hull at depth d by the linear (inertia) part of the Morison load
  of E5 on the same 20 strips as the plant: per unit wave amplitude at
  frequency w the strip load is rho Cm (pi D^2/4) w^2 e^{-k d} e^{-i k x cos b},
  k = w^2/g (E6), so
      |H_Z(w)| = rho Cm A w^2 e^{-kd} |sum_j e^{-i k x_j cos b} dx|,
      |H_M(w)| = rho Cm A w^2 e^{-kd} |sum_j x_j e^{-i k x_j cos b} dx|
  (the drag term is quadratic and small at 5 m: dropped).  The load spectrum
  S_Z(w) = |H_Z|^2 S_PM(w) is then re-binned onto the encounter frequency
  w_e = |w - w^2 U cos(b)/g| (the vehicle sees w_e, E6), and the oscillator
  takes: w0 = the peak of the encounter spectrum, zeta = half the relative
  half-power bandwidth (w2 - w1) / (2 w0) (exact for a lightly damped
  second-order spectrum), sigma^2 = the integral of S_Z.  At 5 m, Hs = 0.88 m,
  beta = 45 deg, U = 1.51 m/s: see ``identify_oscillators`` and the tests.
* Bias (the offset-free part, Pannocchia-Rawlings 2003 / Maeder-Morari 2009):
  a constant force and moment b = [b_Z, b_M], a random walk in the model,
  entering through the same D as the waves.  Why there: a buoyancy error is a
  force (W - B) cos(theta), a fin-lift error is a force and a moment
  proportional to the (at steady state constant) elevator, a trim error a
  moment: all are constant generalised forces at steady state.  Two
  integrating disturbances for two measured outputs (z, theta), and the
  detectability condition rank [[A - I, D], [C, 0]] = n + 2 holds (D has full
  column rank and C x = 0, (A - I) x = -D b force x = 0, b = 0: checked in
  ``offset_free_rank``), so the augmented pair is detectable.

State order of the augmented model: [w, q, d, z, theta], so that C = [0 I]
and the NROO's coordinate change stays T = I (eq. 71).  Pure numpy/scipy.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import expm

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.vehicle.model import RemusCoefficients

#: Gravity, Pierson-Moskowitz constants (eq. 6; the same numbers as the wave simulator).
G_ACC = 9.81
PM_ALPHA = 8.1e-3
PM_BETA = 3.11
#: Morison constants and water density of the paper's sea (section 5.2).
RHO = 1025.0
CM = 1.95
N_STRIPS = 20

#: Random-walk intensity of the bias (std of its increment per sqrt(s)): about
#: a 9 N buoyancy error acquired in a few seconds, a wave at 1.25 rad/s mostly not.
#: Force, measured on the delta-stretched sea (docs/robustness.md, issue 17): 1.0 followed the waves
#: (Case 2 depth RMS after 30 s +22 % against no bias, Case 3 +22 %); 0.5: +8.6 % / +9.7 %,
#: nominal Case 1 settles in 24.5 s (23.7 s with 1.0); 0.3 slowed that to 30.7 s; 0.15 left
#: 0.38 m after 40 s with B - W = +9 N.
BIAS_RW_Z = 0.5     # N / sqrt(s)
BIAS_RW_M = 0.03    # N m / sqrt(s); measured (docs/notes/offsetfree.md): 0.1 slowed the
                    # nominal dive's settling to 30.6 s (24.3 s without the bias), 0.03: 23.7 s
#: The bias intensities of a scenario's observer follow its design sea state (issue 24,
#: ``bias_rw_for``; docs/controller_design.md, Status).  Calm water (no wave to follow): fast,
#: so that a buoyancy, fin or Munk error is taken up within the dive (Case 1, default loop:
#: nominal settles in 24.6 s; the offset-free, Munk and buoyancy-and-fin rows all end within
#: 0.05 m; with 0.5 / 0.03, five of the six Munk and corner rows did not).  Waves: slower than
#: 0.5 / 0.03, so that the bias follows less of the sea below the wave band.  The default loop
#: in waves, seeds 0-99, Case 2 / 3 depth RMS after 30 s: 0.3 / 0.02 0.241 / 0.233 m, no sea
#: > 1 m off after 40 s; 0.5 / 0.03 0.244 / 0.239 m and 2 seas; 0.2 / 0.01 0.245 / 0.231 m but
#: +9 N with fin x0.5 in waves (Case 2 seeds 0-9) 0.72 m against 0.45 m with 0.3 / 0.02.
BIAS_RW_CALM = (3.0, 1.0)
BIAS_RW_WAVES = (0.3, 0.02)
#: kf-wave in waves: its oscillators carry the wave band, so its bias need not be slow to
#: keep out of it; faster, it takes up the model errors the oscillators would otherwise
#: take (with kf-wave + forecast, Case 2 / 3, +9 N with fin x0.5, seeds 0-9: 0.34 / 0.33 m
#: with 1.0 / 0.1 against 0.98 / 0.70 m with BIAS_RW_WAVES; nominal seeds 0-19 0.205 against
#: 0.204 m in Case 2; 3 / 0.3: 0.210 / 0.209 m nominal; docs/controller_design.md).
BIAS_RW_WAVES_KF = (1.0, 0.1)

LOAD_NAMES = ("Z_wave", "M_wave")


def pm_spectrum(w, Hs: float) -> np.ndarray:
    """Pierson-Moskowitz S(w) of eq. (6), m^2 s/rad."""
    w = np.asarray(w, float)
    if Hs <= 0:
        return np.zeros_like(w)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        s = PM_ALPHA * G_ACC ** 2 / w ** 5 * np.exp(-PM_BETA / (Hs ** 2 * w ** 4))
    return np.where(w > 0, s, 0.0)


@dataclass(frozen=True)
class Oscillator:
    """xi'' + 2 zeta w0 xi' + w0^2 xi = n, stationary std(xi) = sigma (module doc)."""

    name: str
    omega0: float      # rad/s
    zeta: float
    sigma: float       # N or N m

    @property
    def Ac(self) -> np.ndarray:
        w0, z = self.omega0, self.zeta
        return np.array([[0.0, 1.0], [-w0 * w0, -2.0 * z * w0]])

    @property
    def intensity(self) -> float:
        """Spectral intensity q of n such that the stationary variance of xi is sigma^2."""
        return 4.0 * self.zeta * self.omega0 ** 3 * self.sigma ** 2

    def discrete(self, Ts: float) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, Qd): exact zero-order discretisation and the integrated noise covariance
        (Van Loan: expm of [[-Ac, G q G'], [0, Ac']] Ts)."""
        Ac = self.Ac
        Gq = np.array([[0.0, 0.0], [0.0, self.intensity]])
        M = np.zeros((4, 4))
        M[:2, :2] = -Ac
        M[:2, 2:] = Gq
        M[2:, 2:] = Ac.T
        E = expm(M * Ts)
        Ad = E[2:, 2:].T
        Qd = Ad @ E[:2, 2:]
        return Ad, 0.5 * (Qd + Qd.T)


def encounter_load_spectra(Hs: float, beta_deg: float, U: float, depth: float,
                           hull: RemusCoefficients | None = None, *, rho: float = RHO, Cm: float = CM,
                           n_strips: int = N_STRIPS, d_we: float = 0.005, we_max: float = 12.0):
    """(w_e grid, S_Z(w_e), S_M(w_e)): load spectra of the hull at ``depth`` on the
    encounter frequency (module doc).  Variance-preserving re-binning."""
    hull = hull or RemusCoefficients()
    D, L = hull.hull_diameter, hull.hull_length
    w = np.linspace(0.05, 15.0, 60001)
    dw = w[1] - w[0]
    k = w ** 2 / G_ACC
    cb = math.cos(math.radians(beta_deg))
    dx = L / n_strips
    xs = -L / 2 + (np.arange(n_strips) + 0.5) * dx
    E = np.exp(-1j * np.outer(k * cb, xs))            # strip phases
    a = rho * Cm * math.pi * D ** 2 / 4 * w ** 2 * np.exp(-k * max(depth, 0.0))
    HZ = a * np.abs(E.sum(axis=1) * dx)
    HM = a * np.abs(E @ xs * dx)
    S = pm_spectrum(w, Hs)
    we = np.abs(w - k * U * cb)
    edges = np.arange(0.0, we_max + d_we, d_we)
    SZ, _ = np.histogram(we, edges, weights=HZ ** 2 * S * dw)
    SM, _ = np.histogram(we, edges, weights=HM ** 2 * S * dw)
    centres = 0.5 * (edges[1:] + edges[:-1])
    return centres, SZ / d_we, SM / d_we


def _fit(name: str, we: np.ndarray, S: np.ndarray) -> Oscillator:
    """Peak, half-power bandwidth and variance of a spectrum -> Oscillator (module doc)."""
    dwe = we[1] - we[0]
    var = float(np.sum(S) * dwe)
    if not var > 0:
        return Oscillator(name, 1.0, 0.5, 0.0)
    # light smoothing (5 bins) against the binning ripple
    Ss = np.convolve(S, np.ones(5) / 5, mode="same")
    i = int(np.argmax(Ss))
    half = Ss[i] / 2
    lo = i
    while lo > 0 and Ss[lo] > half:
        lo -= 1
    hi = i
    while hi < len(Ss) - 1 and Ss[hi] > half:
        hi += 1
    w0 = float(we[i])
    zeta = float(min(max((we[hi] - we[lo]) / (2 * w0), 0.02), 0.9))
    return Oscillator(name, w0, zeta, math.sqrt(var))


def identify_oscillators(Hs: float, beta_deg: float, U: float, depth: float,
                         hull: RemusCoefficients | None = None) -> tuple[Oscillator, Oscillator]:
    """(Z oscillator, M oscillator) identified from the sea state (module doc).

    Memoised on its (hashable, frozen) arguments: the spectra take ~75 ms on a
    60,001-point grid, and the observer and the controller of a run, and every run
    of a sweep worker with the same design sea, ask for the same pair."""
    return _identify_oscillators(float(Hs), float(beta_deg), float(U), float(depth), hull)


@functools.lru_cache(maxsize=64)
def _identify_oscillators(Hs: float, beta_deg: float, U: float, depth: float,
                          hull: RemusCoefficients | None) -> tuple[Oscillator, Oscillator]:
    we, SZ, SM = encounter_load_spectra(Hs, beta_deg, U, depth, hull)
    return _fit("Z_wave", we, SZ), _fit("M_wave", we, SM)


@dataclass(frozen=True)
class LoadModel:
    """d(k+1) = Ad d + noise, w = Cw d (module doc); ``oscillators`` empty for bias only."""

    Ts: float
    oscillators: tuple = ()
    bias: bool = True
    bias_rw: tuple = (BIAS_RW_Z, BIAS_RW_M)
    #: std of the wave load this model does not carry (bias only: the design sea's
    #: load, as white process noise on w, q; see kf_wave.process_covariance)
    unmodelled_std: tuple = (0.0, 0.0)
    Ad: np.ndarray = field(init=False, repr=False)
    Qd: np.ndarray = field(init=False, repr=False)
    Cw: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if not self.oscillators and not self.bias:
            raise BadInput("a load model needs oscillators, a bias, or both")
        if self.oscillators and len(self.oscillators) != 2:
            raise BadInput("the wave part needs one oscillator per load channel (Z, M)")
        nd = self.nd
        Ad, Qd, Cw = np.zeros((nd, nd)), np.zeros((nd, nd)), np.zeros((2, nd))
        i = 0
        for ch, osc in enumerate(self.oscillators):
            a, q = osc.discrete(self.Ts)
            Ad[i:i + 2, i:i + 2] = a
            Qd[i:i + 2, i:i + 2] = q
            Cw[ch, i] = 1.0
            i += 2
        if self.bias:
            for ch in range(2):
                Ad[i, i] = 1.0
                Qd[i, i] = self.bias_rw[ch] ** 2 * self.Ts
                Cw[ch, i] = 1.0
                i += 1
        object.__setattr__(self, "Ad", Ad)
        object.__setattr__(self, "Qd", Qd)
        object.__setattr__(self, "Cw", Cw)

    @property
    def nd(self) -> int:
        return 2 * len(self.oscillators) + (2 if self.bias else 0)

    @property
    def has_waves(self) -> bool:
        return bool(self.oscillators)

    @property
    def names(self) -> tuple:
        """Names of the entries of d (the /auv/disturbance_state layout)."""
        out = []
        for osc in self.oscillators:
            out += [osc.name, osc.name + "_rate"]
        if self.bias:
            out += ["Z_bias", "M_bias"]
        return tuple(out)

    @property
    def osc_slice(self) -> slice:
        return slice(0, 2 * len(self.oscillators))

    @property
    def bias_slice(self) -> slice:
        n = 2 * len(self.oscillators)
        return slice(n, n + (2 if self.bias else 0))

    def load(self, d) -> np.ndarray:
        """[Z, M] = Cw d (oscillator outputs plus bias)."""
        return self.Cw @ np.asarray(d, float)

    def bias_of(self, d) -> np.ndarray:
        return np.asarray(d, float)[self.bias_slice] if self.bias else np.zeros(2)

    def resampled(self, Ts: float, zeta_scale: float = 1.0) -> "LoadModel":
        """The same model at sample time ``Ts``; ``zeta_scale`` multiplies each oscillator's
        damping ratio (the MPC's forecast, ``MpcConfig.forecast_zeta_scale``)."""
        osc = self.oscillators if zeta_scale == 1.0 else tuple(
            replace(o, zeta=o.zeta * zeta_scale) for o in self.oscillators)
        return LoadModel(Ts, osc, self.bias, self.bias_rw, self.unmodelled_std)

    def to_json(self) -> dict:
        return {"Ts": self.Ts, "bias": self.bias, "bias_rw": list(self.bias_rw),
                "oscillators": [{"name": o.name, "omega0": o.omega0, "zeta": o.zeta, "sigma": o.sigma}
                                for o in self.oscillators], "names": list(self.names)}


def make_load_model(Ts: float, *, waves: bool, bias: bool, Hs: float = 0.88, beta_deg: float = 45.0,
                    U: float = 1.51, depth: float = 5.0, hull: RemusCoefficients | None = None,
                    bias_rw_z: float | None = None, bias_rw_m: float | None = None) -> LoadModel:
    """The load model of a run: oscillators from the design sea state at the
    reference depth (``identify_oscillators``) and/or the bias."""
    ident = identify_oscillators(Hs, beta_deg, U, depth, hull)
    if waves and not all(o.sigma > 0 for o in ident):
        raise BadInput(f"no wave load to model at Hs = {Hs!r} m (the wave load model needs Hs > 0)")
    osc = ident if waves else ()
    unmodelled = (0.0, 0.0) if waves else (ident[0].sigma, ident[1].sigma)
    rw = (BIAS_RW_Z if bias_rw_z is None else bias_rw_z, BIAS_RW_M if bias_rw_m is None else bias_rw_m)
    return LoadModel(Ts, tuple(osc), bias, rw, unmodelled)


class AugmentedModel:
    """The design model with the load states: x_a = [w, q, d, z, theta] (module doc).

    x_a(k+1) = A x_a + g(x_a) + B u + D nu,  y = C x_a = [z, theta],
    with A = [[A_base, D_base Cw], [0, Ad]] (reordered), g on the w, q rows and
    D the unknown-input channel: the base model's D (the part of the load the
    model still misses) beside unit columns on the load states (their noise).
    Offers what the observers use of a DiscreteModel (A, B, C, D, g_coeffs, Ts, g, step).
    """

    def __init__(self, base, load: LoadModel):
        if abs(load.Ts - base.Ts) > 1e-15:
            load = load.resampled(base.Ts)
        self.base, self.load_model = base, load
        nd = load.nd
        n = 4 + nd
        self.n, self.nd, self.Ts, self.U = n, nd, base.Ts, base.U
        # index of each base state in the augmented vector
        self.ib = np.array([0, 1, n - 2, n - 1])
        self.idd = np.arange(2, 2 + nd)
        A = np.zeros((n, n))
        A[np.ix_(self.ib, self.ib)] = base.A
        A[np.ix_(self.ib, self.idd)] = base.D @ load.Cw
        A[np.ix_(self.idd, self.idd)] = load.Ad
        B = np.zeros(n)
        B[self.ib] = base.B
        C = np.zeros((2, n))
        C[0, n - 2] = C[1, n - 1] = 1.0
        D = np.zeros((n, 2 + nd))
        D[np.ix_(self.ib, [0, 1])] = base.D
        D[self.idd, 2 + np.arange(nd)] = 1.0
        self.A, self.B, self.C, self.D = A, B, C, D
        self.g_coeffs = np.array(base.g_coeffs, float)
        self.D_printed = None

    def g(self, xa) -> np.ndarray:
        out = np.zeros(self.n)
        out[self.ib] = self.base.g(np.asarray(xa, float)[self.ib])
        return out

    def step(self, xa, u: float) -> np.ndarray:
        return self.A @ xa + self.g(xa) + self.B * float(u)

    def split(self, xa) -> tuple[np.ndarray, np.ndarray]:
        """(x = [w, q, z, theta], d)."""
        xa = np.asarray(xa, float)
        return xa[self.ib].copy(), xa[self.idd].copy()

    def join(self, x, d) -> np.ndarray:
        xa = np.zeros(self.n)
        xa[self.ib] = x
        xa[self.idd] = d
        return xa


def offset_free_rank(base) -> tuple[int, int]:
    """(rank [[A - I, D], [C, 0]], n + 2): the detectability condition of an
    integrating input disturbance through D (Pannocchia-Rawlings 2003, Prop. 1)."""
    n = base.A.shape[0]
    M = np.block([[base.A - np.eye(n), base.D], [base.C, np.zeros((base.C.shape[0], 2))]])
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > 1e-9 * s[0])), n + 2


def load_model_for(sc) -> LoadModel | None:
    """The load model of a scenario's observer/controller pair, or None.

    Oscillators for the load observers (kf-wave, nroo-wave), designed for the
    scenario's sea parameters (Hs, beta: the design sea state, also in calm
    water) at the reference depth; the bias when the scenario is offset-free,
    with the intensities of its design sea (``bias_rw_for``).
    """
    from auv_dive_msgs_py.vehicle.model import get_model
    from auv_dive_msgs_py.scenario.scenario import LOAD_OBSERVERS

    waves = sc.observer in LOAD_OBSERVERS
    bias = sc.offset_free_on
    if not (waves or bias):
        return None
    U = get_model(sc.plant, sc.Ts).U
    Hs = sc.Hs if sc.Hs > 0 else 0.88
    rw_z, rw_m = bias_rw_for(sc)
    return make_load_model(sc.Ts, waves=waves, bias=bias, Hs=Hs, beta_deg=sc.beta_deg, U=U,
                           depth=max(sc.z_ref, 0.0), bias_rw_z=rw_z, bias_rw_m=rw_m)


def bias_rw_for(sc) -> tuple:
    """(force, moment) random-walk intensities of the bias for scenario ``sc``: ``BIAS_RW_CALM``
    when its design sea is calm (``Scenario.design_sea_calm``), else ``BIAS_RW_WAVES_KF`` for
    the kf-wave observer and ``BIAS_RW_WAVES`` for the others."""
    if sc.design_sea_calm:
        return BIAS_RW_CALM
    return BIAS_RW_WAVES_KF if sc.observer == "kf-wave" else BIAS_RW_WAVES
