"""The controller factories: ``make_controller`` (a kind on a design model) and
``build_controller`` (a scenario's controller with its load model and, for observer truth,
its state-bias estimator): the one builder of the in-process runner and mpc_node."""
from __future__ import annotations

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.vehicle.loadmodel import load_model_for
from auv_dive_msgs_py.vehicle.model import get_model

from .disturbance import StateBiasEstimator
from .mpc import MpcNmol
from .nmpc import Nmpc
from .tuning import for_sea, resolve_tuning

__all__ = ['KINDS', 'make_controller', 'build_controller']

KINDS = ("mpc-nmol", "nmpc")


def make_controller(kind: str, model, tuning="default", **overrides):
    """A controller of ``kind`` ("mpc-nmol" | "nmpc") on the design ``model``.

    ``tuning`` is a name in ``TUNINGS`` ("default", "guided", "paper") or an MpcConfig;
    ``overrides`` replace fields of it (validated, BadInput on bad values).
    """
    cfg = resolve_tuning(tuning)
    if kind == "nmpc" and cfg.guidance_on:
        raise BadInput("the depth guidance (--tuning guided) is MPC-NMOL's only; use --tuning default with nmpc")
    if overrides:
        cfg = cfg.with_overrides(**overrides)
    if kind == "mpc-nmol":
        return MpcNmol(model, cfg)
    if kind == "nmpc":
        return Nmpc(model, cfg)
    raise BadInput(f"unknown controller {kind!r} (choose from {', '.join(KINDS)})")


def build_controller(sc, **overrides):
    """(controller, StateBiasEstimator or None) of a scenario: the one builder of the
    in-process runner and mpc_node.  The scenario's offset-free, forecast and
    fin-estimate choices override the tuning's (``--tuning paper`` defaults to none); MPC-NMOL's
    ``--tuning default`` follows the design sea (``tuning.for_sea``: the guidance in waves, with
    the forecast ``WAVES_FORECAST``)."""
    model = get_model(sc.plant, sc.Ts)
    over = {}
    tuning = sc.tuning
    if sc.controller == "mpc-nmol":
        over = {"offset_free": sc.offset_free_on, "disturbance_forecast": sc.forecast_on,
                "fin_estimate": sc.fin_estimate_on}
        tuning = for_sea(sc.tuning, sc.design_sea_calm, sc.forecast_on)
    ctrl = make_controller(sc.controller, model, tuning=tuning, **{**over, **overrides})
    load = load_model_for(sc)
    state_bias = None
    if load is not None and hasattr(ctrl, "attach_load_model"):
        ctrl.attach_load_model(load)
        if sc.observer == "truth" and load.bias:
            state_bias = StateBiasEstimator(model)
    return ctrl, state_bias
