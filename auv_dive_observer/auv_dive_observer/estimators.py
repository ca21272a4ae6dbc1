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

The fin-effectiveness estimate F^ (``fin_effectiveness``, issue 17) is this side's,
computed once per loop for every observer kind when the scenario has it on: an
observer whose x^[z, theta] is y (the NROO and its augmentations) or that has load
states (kf-wave) is wrapped in ``FinScaledInput`` (F^ from y(k), u(k-1)); the
full-order observer (foo: no load states, its own z^, theta^) in ``FinOnEstimate``
(F^ from its x^(k), u(k-1)); ``--observer truth`` gets a ``TruthFin`` (F^ from x(k),
u(k-1)).  ``fin_source`` names
the object whose ``fin_gain`` the runner and the observer session send to the
controller (contract.FIN_GAIN); the controller only takes it (``set_fin_gain``).
"""
from __future__ import annotations

import numpy as np

from auv_dive_msgs_py.interface.pitch import transported_float
from auv_dive_msgs_py.vehicle.loadmodel import load_model_for
from auv_dive_msgs_py.vehicle.model import get_model

from .fin_effectiveness import FinEffectivenessEstimator


class _FinWrapper:
    """An observer wrapped with a fin-effectiveness estimator: every member is the inner
    observer's but ``fin_gain`` (the F^ sent to the controller) and ``reset``."""

    def __init__(self, inner, model):
        self.inner = inner
        self.fin = FinEffectivenessEstimator(model)

    def __getattr__(self, name):
        # only once ``inner`` is set: copy.deepcopy builds the object without __init__ and looks
        # up __setstate__ first (the observer session's frozen-sensor rollback copies observers)
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    # read every step (runner, observer session): explicit, not through __getattr__,
    # whose failed normal lookup first costs ~1 us
    @property
    def last_fault(self):
        return self.inner.last_fault

    @property
    def d(self):
        return self.inner.d

    @property
    def fin_gain(self) -> float:
        """F^ for the controller (contract.FIN_GAIN on /auv/disturbance_state)."""
        return self.fin.F

    def reset(self, x0=None) -> None:
        self.fin.reset()
        self.inner.reset(x0)


class FinScaledInput(_FinWrapper):
    """An observer whose design model has the input matrix F^ B (issue 17; the estimate
    F^ of ``fin_effectiveness`` from y(k) and u(k-1), the loop's one F^, sent to the
    controller; around the foo, ``FinOnEstimate`` sends its own F^ on x^ instead):
    B enters eq. (5) only as B u, so the observer is fed F^ u(k-1).  Its bias
    then carries the constant rest, not the fin error at the present elevator.
    Everything else is the wrapped observer's."""

    def update(self, y_k, u_prev=None):
        if u_prev is None:
            return self.inner.update(y_k, u_prev)
        y = np.asarray(y_k, float).reshape(-1)
        F = self.fin.update((0.0, 0.0, y[0], y[1]), float(u_prev)) if y.shape == (2,) else self.fin.F
        return self.inner.update(y_k, F * float(u_prev))


class FinOnEstimate(_FinWrapper):
    """A full-order observer (foo) with the fin estimate: the F^ sent to the controller
    (contract.FIN_GAIN) is that of ``fin_effectiveness`` on the observer's own x^(k) (its
    z^, theta^, the pitch as it travels to the controller) and u(k-1), updated after the
    observer's step.  ``inner`` is the ``FinScaledInput`` around the FOO: the observer
    itself is still fed F^_y u(k-1) with F^_y from y, so the F^ sent never feeds back into
    the x^ it is estimated from.  This is the loop as it ran before F^ moved to the
    estimation side (the MPC ran the x^ estimate for every observer without load states;
    the NROO's x^[z, theta] is y, so there the two are one): on the FOO loop's y the gate
    passes late or not at all (Case 1, fin x 0.5, F^_y alone: rho^2 0.74 < 0.9, F^ = 1
    throughout, z(60) - 5 = -0.43 m), on its x^ it does (docs/architecture.md)."""

    def update(self, y_k, u_prev=None):
        xhat = self.inner.update(y_k, u_prev)
        if u_prev is not None:
            x = np.asarray(xhat, float).reshape(-1)
            if x.shape == (4,):       # the x^ the controller gets: pitch as it travels (quaternion)
                self.fin.update((0.0, 0.0, float(x[2]), transported_float(float(x[3]))), float(u_prev))
        return xhat


class TruthFin:
    """``--observer truth`` with the fin estimate: x^ = x (the runner's and the observer
    node's true state), and F^ of ``fin_effectiveness`` from x^(k) and u(k-1), the loop's
    one F^, sent to the controller as an observer's is."""

    def __init__(self, model):
        self.fin = FinEffectivenessEstimator(model)

    @property
    def fin_gain(self) -> float:
        return self.fin.F

    def reset(self) -> None:
        self.fin.reset()

    def forget_history(self) -> None:
        """A sample without a usable truth: the next one does not follow the last."""
        self.fin.forget_history()

    def update(self, x_k, u_prev) -> float:
        """F^ after the true state x(k) (4 numbers; z, theta are read) and u(k-1)."""
        return self.fin.update(x_k, float(u_prev))


def sends_fin_gain(obs) -> bool:
    """Whether ``obs`` (an observer, a ``TruthFin`` or None) has F^ for the controller
    (contract.FIN_GAIN): with the fin estimate on, every observer kind has.  The runner
    and the observer session both ask this."""
    return getattr(obs, "fin_gain", None) is not None


def fin_source(sc, obs):
    """What computes the loop's F^ (an object with ``fin_gain``): the observer ``obs``
    (``build_estimator(sc)``) when it has the fin estimate, a new ``TruthFin`` for truth,
    else None (F^ not sent: the controller predicts with 1)."""
    if sends_fin_gain(obs):
        return obs
    if obs is None and sc.observer == "truth" and getattr(sc, "fin_estimate_on", False):
        return TruthFin(get_model(sc.plant, sc.Ts))
    return None


def build_estimator(sc):
    obs = _build_estimator(sc)
    if obs is not None and getattr(sc, "fin_estimate_on", False):
        model = get_model(sc.plant, sc.Ts)
        obs = FinScaledInput(obs, model)
        if getattr(obs, "kind", None) == "foo":   # full order: F^ for the controller from its x^ (FinOnEstimate)
            obs = FinOnEstimate(obs, model)
    return obs


def _build_estimator(sc):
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
    from .factory import make_observer
    return make_observer(sc.observer, model, method=sc.gain_method)
