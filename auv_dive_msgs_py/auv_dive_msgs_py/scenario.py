"""The scenario of a run: every option of `auv-dive simulate`, validated once.

Part of the contract: the simulator, observer and controller nodes take these
fields as ROS parameters and validate them here, in one place.

The same Scenario drives the in-process runner, the node parameters of a graph
run and the metrics, so a run is described in exactly one place.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from .errors import BadInput, as_number
from .model import PRESETS, TS_PAPER

CASES = (1, 2)
OBSERVERS = ("nroo", "foo", "truth", "kf-wave", "nroo-wave")
#: Observers that carry the wave-load oscillators (issue 14).
LOAD_OBSERVERS = ("kf-wave", "nroo-wave")
DISTURBANCES = ("none", "forecast")
OFFSET_FREE = ("auto", "on", "off")
#: Documented ranges of the plant perturbations (issue 17); exit 2 outside.
BUOYANCY_RANGE_N = (-30.0, 30.0)     # B - W, about +-10 % of W
FIN_SCALE_RANGE = (0.1, 5.0)
COEFF_SCALE_RANGE = (0.1, 10.0)      # VALUE / nominal, same sign
COEFF_ZERO_NOMINAL_MAX = 0.1         # |VALUE| for a field whose nominal is 0 (xg, xb, zb: m)
#: Fields --plant-coeff may not set (they have their own option or are not coefficients).
COEFF_EXCLUDED = ("W", "B", "U_fin_model", "Z_delta_at_U", "M_delta_at_U")
CONTROLLERS = ("mpc-nmol", "nmpc")
TUNINGS = ("default", "paper")
GAINS = ("auto", "paper", "lmi")


_finite = as_number


def _choice(name, v, choices):
    if v not in choices:
        raise BadInput(f"unknown {name} {v!r} (choose from {', '.join(map(str, choices))})")
    return v


@dataclass(frozen=True)
class Scenario:
    """Case 1 = no waves, Case 2 = waves (paper section 5.2)."""

    case: int = 2
    observer: str = "nroo"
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
    disturbance: str = "none"
    offset_free: str = "auto"
    buoyancy_n: float = 0.0
    fin_scale: float = 1.0
    plant_coeffs: str = ""

    def __post_init__(self):
        try:
            case = int(self.case)
        except (TypeError, ValueError):
            raise BadInput(f"unknown case {self.case!r} (choose from 1, 2)") from None
        object.__setattr__(self, "case", _choice("case", case, CASES))
        _choice("observer", self.observer, OBSERVERS)
        _choice("controller", self.controller, CONTROLLERS)
        _choice("tuning", self.tuning, TUNINGS)
        _choice("plant", self.plant, PRESETS)
        _choice("observer gain", self.observer_gain, GAINS)
        for name in ("duration", "Ts"):
            object.__setattr__(self, name, _finite(name, getattr(self, name), positive=True))
        for name in ("Hs", "sigma_z", "sigma_theta_deg"):
            object.__setattr__(self, name, _finite(name, getattr(self, name), nonneg=True))
        for name in ("beta_deg", "z_ref", "theta_ref_deg"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        try:
            n = int(self.n_waves)
            s = int(self.seed)
        except (TypeError, ValueError):
            raise BadInput(f"n_waves and seed must be integers, got {self.n_waves!r}, {self.seed!r}") from None
        if n < 1 or n != float(self.n_waves):
            raise BadInput(f"n_waves must be an integer >= 1, got {self.n_waves!r}")
        if s < 0:
            raise BadInput(f"seed must be >= 0, got {self.seed!r}")
        object.__setattr__(self, "n_waves", n)
        object.__setattr__(self, "seed", s)
        if self.plant == "paper" and abs(self.Ts - TS_PAPER) > 1e-12:
            raise BadInput(f"Ts {self.Ts!r}: the paper plant is the printed model at Ts = {TS_PAPER}")
        _choice("disturbance", self.disturbance, DISTURBANCES)
        _choice("offset_free", self.offset_free, OFFSET_FREE)
        b = _finite("buoyancy_n", self.buoyancy_n)
        if not BUOYANCY_RANGE_N[0] <= b <= BUOYANCY_RANGE_N[1]:
            raise BadInput(f"buoyancy_n {b!r} N outside [{BUOYANCY_RANGE_N[0]:g}, {BUOYANCY_RANGE_N[1]:g}] N")
        object.__setattr__(self, "buoyancy_n", b)
        f = _finite("fin_scale", self.fin_scale)
        if not FIN_SCALE_RANGE[0] <= f <= FIN_SCALE_RANGE[1]:
            raise BadInput(f"fin_scale {f!r} outside [{FIN_SCALE_RANGE[0]:g}, {FIN_SCALE_RANGE[1]:g}]")
        object.__setattr__(self, "fin_scale", f)
        if not isinstance(self.plant_coeffs, str):
            raise BadInput(f"plant_coeffs must be a string NAME=VALUE[,NAME=VALUE...], got {self.plant_coeffs!r}")
        object.__setattr__(self, "plant_coeffs", format_coeffs(parse_coeffs(self.plant_coeffs)))
        if self.plant != "remus" and (b != 0.0 or f != 1.0 or self.plant_coeffs):
            raise BadInput("buoyancy_n, fin_scale and plant_coeffs perturb the remus plant only (--plant remus)")
        if self.disturbance == "forecast":
            if self.observer not in LOAD_OBSERVERS:
                raise BadInput(f"--disturbance forecast needs an observer with a load estimate "
                               f"({', '.join(LOAD_OBSERVERS)}); {self.observer!r} provides none")
            if self.controller != "mpc-nmol":
                raise BadInput("--disturbance forecast applies to the mpc-nmol controller only")
        if self.offset_free == "on" and (self.observer == "foo" or self.controller != "mpc-nmol"):
            raise BadInput("offset_free on needs the mpc-nmol controller and an observer with a bias "
                           "model (nroo, kf-wave, nroo-wave, truth); the foo has none")
        if self.duration < self.Ts:
            raise BadInput(f"duration {self.duration!r} s is shorter than one sample ({self.Ts} s)")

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
        return (self.offset_free == "auto" and self.tuning == "default" and self.controller == "mpc-nmol"
                and self.observer != "foo")

    @property
    def forecast_on(self) -> bool:
        return self.disturbance == "forecast"

    @property
    def coeffs(self) -> dict:
        """{field: value} of --plant-coeff."""
        return parse_coeffs(self.plant_coeffs)

    @property
    def waves_on(self) -> bool:
        return self.case == 2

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

    from .model import RemusCoefficients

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
