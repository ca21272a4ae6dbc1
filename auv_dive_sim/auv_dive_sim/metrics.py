"""metrics.json of a run (SPEC s7), from a RunLog (in process) or a bag (report).

Settling: the first time after which |z - z_ref| stays within 0.05 m.
"""
from __future__ import annotations

import math

import numpy as np

from auv_dive_msgs_py.model import DELTA_MAX_RAD, DELTA_RATE_MAX_RAD_S

SETTLING_BAND_M = 0.05
THETA_MAX_RAD = np.deg2rad(90.0)
# Numerical slack for "at the limit" (the actuator clips exactly to the limit).
_TOL = 1e-9


def _f(v):
    """JSON-safe float (None for NaN/inf/absent)."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def settling_time(t: np.ndarray, z: np.ndarray, z_ref: float, band: float = SETTLING_BAND_M):
    """First t after which |z - z_ref| <= band for the rest of the run, or None."""
    outside = np.abs(z - z_ref) > band
    if not outside.any():
        return float(t[0])
    last = int(np.nonzero(outside)[0][-1])
    if last == len(t) - 1:
        return None
    return float(t[last + 1])


def compute_metrics(log, rate_max_rad_s: float | None = None) -> dict:
    """The SPEC s7 metrics of a RunLog-like object (attributes as in runner.RunLog)."""
    sc = log.scenario
    t, x = log.t, log.x
    z, theta = x[:, 2], x[:, 3]
    z_ref, theta_ref = float(sc.z_ref), math.radians(sc.theta_ref_deg)
    Ts = float(sc.Ts)
    ts = settling_time(t, z, z_ref)
    if ts is None:
        rmse_after = None
    else:
        m = t >= ts
        rmse_after = float(np.sqrt(np.mean((z[m] - z_ref) ** 2)))
    # Overshoot past the reference in the direction of travel from the start.
    direction = 1.0 if z_ref >= z[0] else -1.0
    overshoot = max(0.0, float(np.max(direction * (z - z_ref)))) if len(z) else None
    delta = log.delta
    rate = np.abs(np.diff(delta)) / Ts if len(delta) > 1 else np.zeros(0)
    if rate_max_rad_s is None:
        rate_max_rad_s = DELTA_RATE_MAX_RAD_S
    # Constraint satisfaction is judged on the commands the controller issued
    # (the actuator would hide a violation by clipping) and on the true pitch.
    cmd = np.asarray(log.delta_cmd, float)
    cmd_rate = np.abs(np.diff(np.concatenate([[0.0], cmd]))) / Ts
    violations = int(
        np.sum(~np.isfinite(cmd))
        + np.sum(np.abs(cmd) > DELTA_MAX_RAD + _TOL)
        + np.sum(cmd_rate > rate_max_rad_s * (1 + 1e-6) + _TOL)
        + np.sum(np.abs(theta) > THETA_MAX_RAD + _TOL)
    )
    err = log.xhat - x
    est = {name: _f(np.sqrt(np.mean(err[:, i] ** 2))) for i, name in enumerate(("w", "q", "z", "theta"))}
    st = np.asarray(log.solve_time_us, float)
    st = st[np.isfinite(st)]
    return {
        "case": sc.case,
        "duration_s": _f(len(t) * Ts),
        "observer": sc.observer,
        "controller": sc.controller,
        "tuning": sc.tuning,
        "plant": sc.plant,
        "seed": sc.seed,
        "truncated": bool(getattr(log, "truncated", False)),
        "depth": {
            "settling_time_s": _f(ts),
            "overshoot_m": _f(overshoot),
            "rmse_after_settling_m": _f(rmse_after),
            "final_error_m": _f(z[-1] - z_ref) if len(z) else None,
        },
        "pitch": {
            "max_abs_deg": _f(np.degrees(np.max(np.abs(theta)))) if len(theta) else None,
            "rmse_deg": _f(np.degrees(np.sqrt(np.mean((theta - theta_ref) ** 2)))) if len(theta) else None,
        },
        "elevator": {
            "max_abs_deg": _f(np.degrees(np.max(np.abs(delta)))) if len(delta) else None,
            "saturated_fraction": _f(np.mean(np.abs(delta) >= DELTA_MAX_RAD - 1e-6)) if len(delta) else None,
            "max_rate_deg_s": _f(np.degrees(np.max(rate))) if len(rate) else 0.0,
        },
        "constraint_violations": violations,
        "estimation_rmse": est,
        "solve_time_us": {
            "median": _f(np.median(st)) if len(st) else None,
            "p99": _f(np.percentile(st, 99)) if len(st) else None,
            "max": _f(np.max(st)) if len(st) else None,
        },
        "qp": {
            "iterations_median": _f(np.median(log.qp_iterations)) if len(log.qp_iterations) else None,
            "nonconverged_steps": int(np.sum(~np.asarray(log.converged, bool))),
        },
        "fallback_steps": len(log.fallback),
        "observer_fault_steps": len(getattr(log, "observer_faults", [])),
    }
