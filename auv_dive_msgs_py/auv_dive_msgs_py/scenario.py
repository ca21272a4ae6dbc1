"""The scenario of a run: every option of `auv-dive simulate`, validated once.

Part of the contract: the simulator, observer and controller nodes take these
fields as ROS parameters and validate them here, in one place.

The same Scenario drives the in-process runner, the node parameters of a graph
run and the metrics, so a run is described in exactly one place.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from .errors import BadInput, as_integer, as_number
from .model import PRESETS, TS_PAPER

CASES = (1, 2)
OBSERVERS = ("nroo", "foo", "truth")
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
        object.__setattr__(self, "n_waves", as_integer("n_waves", self.n_waves, lo=1))
        object.__setattr__(self, "seed", as_integer("seed", self.seed, lo=0))
        if self.plant == "paper" and abs(self.Ts - TS_PAPER) > 1e-12:
            raise BadInput(f"Ts {self.Ts!r}: the paper plant is the printed model at Ts = {TS_PAPER}")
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
