"""The estimator of a scenario: one builder for the in-process runner and observer_node.

* nroo: the paper's NROO (printed or synthesised G); offset-free (issue 17):
  the NROO augmented with the bias (``nroo_aug``);
* foo: the full-order observer (no load model);
* kf-wave: the Kalman filter with the wave-load oscillators (+ bias when
  offset-free; ``kf_wave``);
* nroo-wave: the NROO augmented with the oscillators (+ bias);
* truth: None (the runner and the sim pass the true state; the controller
  estimates the bias itself, ``auv_dive_mpc.disturbance.StateBiasEstimator``).
Observers with a load model have ``d`` (load states), ``load_model`` and
``load_estimate()``.
"""
from __future__ import annotations

import numpy as np

from auv_dive_msgs_py.loadmodel import load_model_for
from auv_dive_msgs_py.model import get_model


def build_estimator(sc):
    if sc.observer == "truth":
        return None
    model = get_model(sc.plant, sc.Ts)
    load = load_model_for(sc)
    sz, st = sc.sigma_z, np.deg2rad(sc.sigma_theta_deg)
    if sc.observer == "kf-wave":
        from .kf_wave import KfWave
        return KfWave(model, load, sz, st)
    if sc.observer == "nroo-wave" or (sc.observer == "nroo" and load is not None):
        from .nroo_aug import AugmentedNroo
        return AugmentedNroo(model, load, sz, st)
    from . import make_observer
    return make_observer(sc.observer, model, method=sc.gain_method)
