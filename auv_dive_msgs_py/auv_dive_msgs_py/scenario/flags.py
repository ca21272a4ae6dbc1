"""The command-line flags that set a Scenario: one table that the CLI (``auv_dive_sim.cli``)
and the campaign specs (``auv_dive_sim.campaign.spec``, flag spellings as aliases) both read.

Types and defaults come from the Scenario dataclass; ``SCENARIO_FLAGS`` names a flag only
where it is not --snake-to-kebab of the field, or a help text says more than the name.
"""
from __future__ import annotations

import argparse

from auv_dive_msgs_py.scenario.ranges import RANGES
from auv_dive_msgs_py.scenario.scenario import (AUTO, CASES, CONTROLLERS, DISTURBANCES, GAINS, OBSERVERS,
                                                OFFSET_FREE, TUNINGS, Scenario)
from auv_dive_msgs_py.vehicle.model import PRESETS

__all__ = ['SCENARIO_FLAGS', 'REPEATABLE', 'parse_bool', 'scenario_flags', 'flag_aliases', 'normalise_flag']


#: Scenario field -> (flag, help, choices) where the flag is not --snake-to-kebab of the field
#: or a help text says more than the name.  Types and defaults always come from the Scenario
#: dataclass; a field not listed here gets --field-name (or its ``metadata`` flag/help/choices).
SCENARIO_FLAGS = {
    "case": (None, "1 = no waves, 2 = waves, 3 = waves starting at the reference depth", CASES),
    "observer": (None, "or MODULE:FACTORY (a user's observer, docs/controllers.md); auto = kf-wave for "
                 "mpc-nmol with --tuning default in waves, nroo otherwise", (AUTO,) + OBSERVERS),
    "controller": (None, "or MODULE:FACTORY (a user's controller; launch: external)", CONTROLLERS),
    "tuning": (None, None, TUNINGS),
    "plant": (None, None, PRESETS),
    "duration": (None, "seconds", None),
    "seed": (None, "wave/noise seed", None),
    "Ts": ("--ts", "sampling period, s (the paper plant needs 0.01)", None),
    "Hs": ("--hs", "significant wave height, m", None),
    "beta_deg": ("--beta", "wave heading, deg", None),
    "n_waves": (None, "wave components", None),
    "z_ref": ("--depth-ref", "depth setpoint, m", None),
    "theta_ref_deg": ("--pitch-ref", "pitch setpoint, deg", None),
    "sigma_z": (None, "depth sensor noise std, m", None),
    "sigma_theta_deg": ("--sigma-theta", "pitch sensor noise std, deg", None),
    "observer_gain": (None, "auto = printed G with --tuning paper, synthesised otherwise", GAINS),
    "z0": (None, "initial depth, m (None: 0; case 3: the reference depth)", None),
    "theta0_deg": (None, "initial pitch, deg", None),
    "rate_max_deg_s": (None, "elevator rate limit of plant and controller, deg/s", None),
    "delta_max_deg": (None, "elevator angle limit of plant and controller, deg", None),
    "depth_ref_rate": (None, "ramp the depth reference from z0 at this rate, m/s (0 = a step)", None),
    "disturbance": (None, "the observer's wave-load forecast in the MPC prediction "
                    "(forecast needs --observer kf-wave or nroo-wave; auto = forecast with the auto "
                    "observer's kf-wave, none otherwise)", (AUTO,) + DISTURBANCES),
    "offset_free": (None, "bias estimate + steady-state target (auto = on with --tuning default)", OFFSET_FREE),
    "fin_estimate": (None, "online fin-effectiveness estimate F^ (computed on the observer side, the MPC "
                     "predicts with it; auto = on with --tuning default)", OFFSET_FREE),
    "buoyancy_n": (None, "plant B - W, N (remus plant only)", None),
    "fin_scale": (None, "plant fin lift x F (remus plant only)", None),
    "plant_coeffs": ("--plant-coeff", "NAME=VALUE: a RemusCoefficients field of the plant only "
                     "(repeatable; 0.1-10 x nominal)", None),
}
#: Scenario fields given by a repeatable flag, joined with "," into the field's string.
REPEATABLE = ("plant_coeffs",)


def parse_bool(s: str) -> bool:
    v = str(s).strip().lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{s!r} is not true or false")


def scenario_flags(cls=Scenario) -> list:
    """(flag, field name, type, default, choices, help) for every field of the Scenario dataclass, in order."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        flag, hlp, choices = SCENARIO_FLAGS.get(f.name, (None, None, None))
        flag = flag or f.metadata.get("flag") or "--" + f.name.replace("_", "-").lower()
        hlp = hlp or f.metadata.get("help") or f.name.replace("_", " ")
        choices = choices or f.metadata.get("choices")
        if f.name in RANGES:   # the documented range, from the one table
            lo, hi, unit = RANGES[f.name]
            hlp = f"{hlp}, in [{lo:g}, {hi:g}]"
        typ = hints.get(f.name, str)
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if typing.get_origin(typ) in (typing.Union, getattr(__import__("types"), "UnionType", None)) and len(args) == 1:
            typ = args[0]              # Optional[X]: the flag takes an X, the default stays None
        typ = parse_bool if typ is bool else typ if typ in (int, float) else str
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        out.append((flag, f.name, typ, default, choices, hlp))
    return out


def normalise_flag(name: str) -> str:
    """`--Depth-Ref` -> `depth_ref`: how a flag or field name is compared."""
    return name.strip().lstrip("-").lower().replace("-", "_")


def flag_aliases(cls=Scenario) -> dict:
    """Normalised flag spelling -> Scenario field (`hs` -> Hs, `depth_ref` -> z_ref, ...)."""
    return {normalise_flag(flag): name for flag, name, *_ in scenario_flags(cls)}
