"""The scenario of a run: every option of `auv-dive simulate`, validated once.

Part of the contract: the simulator, observer and controller nodes take these
fields as ROS parameters and validate them here, in one place.

The same Scenario drives the in-process runner, the node parameters of a graph
run and the metrics, so a run is described in exactly one place.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from auv_dive_msgs_py.scenario.errors import BadInput, as_integer, as_number
from auv_dive_msgs_py.vehicle.model import PRESETS, TS_PAPER
from auv_dive_msgs_py.scenario.plugin import is_factory_name
from auv_dive_msgs_py.scenario.ranges import in_range

CASES = (1, 2, 3)
OBSERVERS = ("nroo", "foo", "truth", "kf-wave", "nroo-wave")
#: Observers that carry the wave-load oscillators (issue 14).
LOAD_OBSERVERS = ("kf-wave", "nroo-wave")
DISTURBANCES = ("none", "forecast")
#: The default of --observer and --disturbance: the default loop's pair for the design sea
#: (``Scenario.resolve_loop``, issue 24); never left in a built Scenario.
AUTO = "auto"
OFFSET_FREE = ("auto", "on", "off")
#: Documented ranges of --plant-coeff (issue 17; buoyancy_n and fin_scale are in ranges.RANGES).
COEFF_SCALE_RANGE = (0.1, 10.0)      # VALUE / nominal, same sign
COEFF_ZERO_NOMINAL_MAX = 0.1         # |VALUE| for a field whose nominal is 0 (xg, xb, zb: m)
#: Fields --plant-coeff may not set (they have their own option or are not coefficients).
COEFF_EXCLUDED = ("W", "B", "U_fin_model", "Z_delta_at_U", "M_delta_at_U")
CONTROLLERS = ("mpc-nmol", "nmpc", "pid", "lqr-i")
#: launch only: no controller node is started; a foreign node publishes /auv/elevator_cmd.
EXTERNAL = "external"
TUNINGS = ("default", "guided", "paper")
GAINS = ("auto", "paper", "lmi")


_finite = as_number


def _choice(name, v, choices):
    if v not in choices:
        raise BadInput(f"unknown {name} {v!r} (choose from {', '.join(map(str, choices))})")
    return v


@dataclass(frozen=True)
class Scenario:
    """Case 1 = no waves, Case 2 = waves (paper section 5.2), Case 3 = waves,
    starting at the reference depth (depth keeping).

    Every field with a physical meaning has a documented range
    (``ranges.RANGES``: setpoints, sizes, noise, initial state, actuator),
    enforced here (BadInput outside); the issue-13 fields:
    z0 (m, down) initial depth: None = the case's start (0 for
    cases 1 and 2, z_ref for case 3; case 3 with another z0 is an error).
    theta0_deg (deg, nose up) initial pitch.
    rate_max_deg_s (deg/s) elevator slew-rate limit and
    delta_max_deg (deg) elevator angle limit: the plant's
    actuator AND the controller's constraints (defaults: the printed 5 and 30).
    depth_ref_rate (m/s) ramped depth reference: 0 = off (a step
    to z_ref); > 0: the controller's depth reference moves from z0 toward
    z_ref at this rate (``depth_reference``).
    """

    case: int = 2
    observer: str = AUTO
    controller: str = "mpc-nmol"
    tuning: str = "default"
    plant: str = "remus"
    duration: float = 60.0
    seed: int = 0
    Ts: float = TS_PAPER
    Hs: float = 0.88
    beta_deg: float = 45.0
    n_waves: int = 271
    z_ref: float = 5.0
    theta_ref_deg: float = 0.0
    sigma_z: float = 0.0
    sigma_theta_deg: float = 0.0
    observer_gain: str = "auto"
    z0: float | None = None
    theta0_deg: float = 0.0
    rate_max_deg_s: float = 5.0
    delta_max_deg: float = 30.0
    depth_ref_rate: float = 0.0
    disturbance: str = AUTO
    offset_free: str = "auto"
    fin_estimate: str = "auto"
    buoyancy_n: float = 0.0
    fin_scale: float = 1.0
    plant_coeffs: str = ""

    def __post_init__(self):
        try:
            case = int(self.case)
        except (TypeError, ValueError):
            raise BadInput(f"unknown case {self.case!r} (choose from 1, 2, 3)") from None
        object.__setattr__(self, "case", _choice("case", case, CASES))
        # built-in names, or MODULE:FACTORY (a user's; imported when the run is built, plugin.py)
        if not is_factory_name(self.observer):
            _choice("observer", self.observer, (AUTO,) + OBSERVERS + ("MODULE:FACTORY",))
        if not is_factory_name(self.controller) and self.controller != EXTERNAL:
            _choice("controller", self.controller, CONTROLLERS + (EXTERNAL, "MODULE:FACTORY"))
        _choice("tuning", self.tuning, TUNINGS)
        _choice("plant", self.plant, PRESETS)
        _choice("observer gain", self.observer_gain, GAINS)
        for name in ("duration", "Ts"):
            object.__setattr__(self, name, _finite(name, getattr(self, name), positive=True))
        for name in ("Hs", "sigma_z", "sigma_theta_deg"):
            object.__setattr__(self, name, _finite(name, getattr(self, name), nonneg=True))
        for name in ("beta_deg", "z_ref", "theta_ref_deg"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        object.__setattr__(self, "n_waves", as_integer("n_waves", self.n_waves, lo=1))
        object.__setattr__(self, "seed", as_integer("seed", self.seed, lo=0))
        for name in ("z_ref", "theta_ref_deg", "Hs", "n_waves", "duration", "sigma_z", "sigma_theta_deg"):
            in_range(name, getattr(self, name))   # the documented ranges (ranges.py)
        if self.plant == "paper" and abs(self.Ts - TS_PAPER) > 1e-12:
            raise BadInput(f"Ts {self.Ts!r}: the paper plant is the printed model at Ts = {TS_PAPER}")
        z0 = self.z_ref if (self.z0 is None and case == 3) else (0.0 if self.z0 is None else self.z0)
        z0 = in_range("z0", z0)
        if case == 3 and z0 != self.z_ref:
            raise BadInput(f"case 3 starts at the reference depth z_ref = {self.z_ref:g} m, got z0 = {z0:g} m "
                           "(use case 2 with z0 for another start)")
        object.__setattr__(self, "z0", z0)
        for name in ("theta0_deg", "rate_max_deg_s", "delta_max_deg", "depth_ref_rate"):
            object.__setattr__(self, name, in_range(name, getattr(self, name)))
        _choice("disturbance", self.disturbance, (AUTO,) + DISTURBANCES)
        _choice("offset_free", self.offset_free, OFFSET_FREE)
        _choice("fin_estimate", self.fin_estimate, OFFSET_FREE)
        b = in_range("buoyancy_n", self.buoyancy_n)
        object.__setattr__(self, "buoyancy_n", b)
        f = in_range("fin_scale", self.fin_scale)
        object.__setattr__(self, "fin_scale", f)
        if not isinstance(self.plant_coeffs, str):
            raise BadInput(f"plant_coeffs must be a string NAME=VALUE[,NAME=VALUE...], got {self.plant_coeffs!r}")
        object.__setattr__(self, "plant_coeffs", format_coeffs(parse_coeffs(self.plant_coeffs)))
        if self.plant != "remus" and (b != 0.0 or f != 1.0 or self.plant_coeffs):
            raise BadInput("buoyancy_n, fin_scale and plant_coeffs perturb the remus plant only (--plant remus)")
        was_auto = self.observer == AUTO
        obs, dist = self.resolve_loop()
        object.__setattr__(self, "observer", obs)
        object.__setattr__(self, "disturbance", dist)
        if self.disturbance == "forecast":
            if self.observer not in LOAD_OBSERVERS:
                why = " (the auto observer for this loop)" if was_auto else ""
                raise BadInput(f"--disturbance forecast needs an observer with a load estimate "
                               f"({', '.join(LOAD_OBSERVERS)}); {self.observer!r}{why} provides none")
            if self.controller != "mpc-nmol":
                raise BadInput("--disturbance forecast applies to the mpc-nmol controller only")
        if self.offset_free == "on" and (self.observer in ("foo",) or self.observer not in OBSERVERS
                                        or self.controller != "mpc-nmol"):
            raise BadInput("offset_free on needs the mpc-nmol controller and an observer with a bias "
                           "model (nroo, kf-wave, nroo-wave, truth); the foo has none")
        if self.fin_estimate == "on" and self.controller != "mpc-nmol":
            raise BadInput("fin_estimate on applies to the mpc-nmol controller only")
        if self.duration < self.Ts:
            raise BadInput(f"duration {self.duration!r} s is shorter than one sample ({self.Ts} s)")

    def resolve_loop(self) -> tuple[str, str]:
        """(observer, disturbance) with ``auto`` resolved (issue 24; called by __post_init__).

        The default loop in a design sea with waves (``design_sea_calm`` false), for MPC-NMOL
        with ``--tuning default``, is the kf-wave observer with its load forecast in the
        prediction (docs/controller_design.md: depth RMS after 30 s, Case 2 / 3 seeds 0-99,
        measured against NROO + MPC-NMOL); everywhere else (calm design sea, another
        controller or tuning, ``--disturbance none``) the NROO without a forecast.  An
        observer given by name keeps ``auto`` disturbance at none, as before."""
        obs, dist = self.observer, self.disturbance
        if obs == AUTO:
            wave_loop = (self.controller == "mpc-nmol" and self.tuning == "default"
                         and not self.design_sea_calm and dist in (AUTO, "forecast"))
            obs = "kf-wave" if wave_loop else "nroo"
            if dist == AUTO:
                dist = "forecast" if wave_loop else "none"
        elif dist == AUTO:
            dist = "none"
        return obs, dist

    @property
    def steps(self) -> int:
        """Number of control steps: samples t_0 .. t_{K-1}."""
        return int(round(self.duration / self.Ts))

    @property
    def Ts_ns(self) -> int:
        return int(round(self.Ts * 1e9))

    @property
    def gain_method(self) -> str:
        """The NROO/FOO gain: `--tuning paper` uses the printed NROO gain (SPEC s7)."""
        if self.observer_gain != "auto":
            return self.observer_gain
        return "paper" if self.tuning == "paper" else "lmi"

    @property
    def offset_free_on(self) -> bool:
        """Offset-free MPC (issue 17): on by default with --tuning default, never implied
        by --tuning paper (the printed configuration); needs mpc-nmol and a bias model."""
        if self.offset_free == "on":
            return True
        return (self.offset_free == "auto" and self.tuning != "paper" and self.controller == "mpc-nmol"
                and self.observer in OBSERVERS and self.observer != "foo")   # a user's observer has no bias

    @property
    def fin_estimate_on(self) -> bool:
        """Online fin-effectiveness estimate (issue 17, auv_dive_observer/fin_effectiveness.py): on by default
        with --tuning default and mpc-nmol, never implied by --tuning paper."""
        if self.fin_estimate == "on":
            return True
        return self.fin_estimate == "auto" and self.tuning != "paper" and self.controller == "mpc-nmol"

    @property
    def forecast_on(self) -> bool:
        return self.disturbance == "forecast"

    @property
    def coeffs(self) -> dict:
        """{field: value} of --plant-coeff."""
        return parse_coeffs(self.plant_coeffs)

    @property
    def waves_on(self) -> bool:
        return self.case in (2, 3)

    @property
    def design_sea_calm(self) -> bool:
        """The sea state the estimator and controller are designed for is calm: no waves in
        this run (Case 1, or Hs = 0), as an operator would tell the vehicle.  The default
        loop's bias speed and depth guidance follow it (issue 24: ``loadmodel.bias_rw_for``,
        ``auv_dive_mpc.tuning.for_sea``)."""
        return not (self.waves_on and self.Hs > 0)

    @property
    def x0(self) -> list:
        """Initial true state [w, q, z, theta] (SI, rad)."""
        return [0.0, 0.0, float(self.z0), math.radians(self.theta0_deg)]

    @property
    def delta_max_rad(self) -> float:
        return math.radians(self.delta_max_deg)

    @property
    def rate_max_rad_s(self) -> float:
        return math.radians(self.rate_max_deg_s)

    @property
    def actuator_overrides(self) -> dict:
        """The MpcConfig fields the scenario's actuator sets (plant and controller share them)."""
        return {"delta_max_rad": self.delta_max_rad, "rate_max_rad_s": self.rate_max_rad_s}

    def depth_reference(self, t: float, z_target: float | None = None) -> float:
        """The controller's depth reference at t (s): z_target (default z_ref), ramped from z0
        at ``depth_ref_rate`` when that is > 0."""
        zt = self.z_ref if z_target is None else float(z_target)
        if self.depth_ref_rate <= 0:
            return zt
        step = self.depth_ref_rate * max(float(t), 0.0)
        return self.z0 + min(max(zt - self.z0, -step), step)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Scenario":
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise BadInput(f"unknown scenario option(s): {', '.join(sorted(unknown))}")
        return cls(**d)


def parse_coeffs(text: str) -> dict:
    """'NAME=VALUE[,NAME=VALUE...]' -> {NAME: float}, checked against RemusCoefficients
    and the documented ranges (VALUE / nominal in COEFF_SCALE_RANGE, same sign)."""
    from dataclasses import fields as _fields

    from auv_dive_msgs_py.vehicle.model import RemusCoefficients

    nominal = RemusCoefficients()
    allowed = {f.name for f in _fields(RemusCoefficients)} - set(COEFF_EXCLUDED)
    out = {}
    for item in (t.strip() for t in str(text).split(",")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise BadInput(f"plant coefficient {item!r} is not NAME=VALUE")
        if name not in allowed:
            hint = " (use --buoyancy-n / --fin-scale)" if name in COEFF_EXCLUDED else ""
            raise BadInput(f"unknown plant coefficient {name!r}{hint} (choose from {', '.join(sorted(allowed))})")
        v = _finite(f"plant coefficient {name}", value)
        nom = float(getattr(nominal, name))
        if nom == 0.0:
            if abs(v) > COEFF_ZERO_NOMINAL_MAX:
                raise BadInput(f"plant coefficient {name}={v!r} outside [-{COEFF_ZERO_NOMINAL_MAX:g}, {COEFF_ZERO_NOMINAL_MAX:g}]")
        else:
            ratio = v / nom
            if not COEFF_SCALE_RANGE[0] <= ratio <= COEFF_SCALE_RANGE[1]:
                raise BadInput(f"plant coefficient {name}={v!r} outside {COEFF_SCALE_RANGE[0]:g}..{COEFF_SCALE_RANGE[1]:g} "
                               f"x its nominal {nom:g} (same sign)")
        out[name] = v
    return out


def format_coeffs(d: dict) -> str:
    """The canonical string of parse_coeffs's result (sorted, repr floats)."""
    return ",".join(f"{k}={d[k]!r}" for k in sorted(d))
