"""Issue 16, second pass: the float paths of the in-process loop against their references.

* ``pitch.transported_float`` is ``quaternion_to_pitch(*pitch_to_quaternion(.))`` bit for bit;
* the NROO's float update (``NROO._update_floats``) gives the estimates of
  ``NROO.update_reference`` (numpy, the code it replaced) to rounding on a
  recorded Case 2 run, and hands faults (NaN, out-of-range y, non-finite u) to it.
"""
import math

import numpy as np
import pytest

from auv_dive_msgs_py.interface.pitch import pitch_to_quaternion, quaternion_to_pitch, transported_float
from auv_dive_msgs_py.scenario.scenario import Scenario


def _bits(v: float) -> int:
    return int(np.float64(v).view(np.int64))


def test_transported_float_is_the_quaternion_round_trip_bit_for_bit():
    rng = np.random.default_rng(2)
    vals = np.concatenate([rng.uniform(-4, 4, 20000), rng.normal(0, 1e-6, 2000),
                           [0.0, -0.0, math.pi, -math.pi, math.nextafter(math.pi, 0), 2 * math.pi, 1e300, -1e300,
                            5e-324, 3.0, -3.1415, 100.0]])
    fell_back = 0
    for v in vals.tolist():
        ref = quaternion_to_pitch(*pitch_to_quaternion(v))
        assert _bits(transported_float(v)) == _bits(ref), v
        fell_back += abs(ref - v) > 1e-9     # wrapped angles took the general decoder
    assert fell_back > 0


def test_transported_float_rejects_what_the_decoder_rejects():
    from auv_dive_msgs_py.scenario.errors import BadInput

    for v in (math.nan, math.inf, -math.inf):
        with pytest.raises((BadInput, ValueError)):
            quaternion_to_pitch(*pitch_to_quaternion(v))
        with pytest.raises((BadInput, ValueError)):
            transported_float(v)


def _recorded(duration=8.0, observer="nroo"):
    from auv_dive_sim.runner import simulate

    return simulate(Scenario(case=2, observer=observer, duration=duration))


def test_nroo_float_update_equals_the_numpy_reference():
    from auv_dive_observer import build_estimator as build_observer

    sc = Scenario(case=2, observer="nroo", duration=8.0)
    log = _recorded()
    fast, ref = build_observer(sc), build_observer(sc)
    n_float = 0
    orig = fast.core._update_floats

    def counted(y, u):
        nonlocal n_float
        out = orig(y, u)
        n_float += out is not None
        return out

    fast.core._update_floats = counted
    scale = np.max(np.abs(log.xhat), axis=0) + 1.0
    for k in range(len(log.t)):
        u = float(log.delta_cmd[k - 1]) if k else 0.0
        a = fast.update(log.y[k], u)
        b = ref.core.update_reference(log.y[k], u)[ref.aug.ib]
        assert np.all(np.abs(a - b) <= 1e-12 * scale)
        assert np.all(np.abs(fast.d - ref.d) <= 1e-9 * (1.0 + np.abs(ref.d)))
    assert n_float == len(log.t) - 1          # every sample after the first took the float path
    assert np.max(np.abs(fast.core.chi - ref.core._chi)) <= 1e-9


@pytest.mark.parametrize("bad", ["nan_y", "big_y", "nan_u", "none_u"])
def test_nroo_float_update_hands_faults_to_the_reference(bad):
    from auv_dive_observer import build_estimator as build_observer

    sc = Scenario(case=2, observer="nroo", duration=1.0)
    log = _recorded(1.0)
    fast, ref = build_observer(sc), build_observer(sc)
    for k in range(len(log.t)):
        y, u = log.y[k].copy(), float(log.delta_cmd[k - 1]) if k else 0.0
        if k == 50:
            if bad == "nan_y":
                y[0] = math.nan
            elif bad == "big_y":
                y[1] = 1e7
            elif bad == "nan_u":
                u = math.nan
            else:
                u = None
        a = fast.update(y, u)
        b = ref.core.update_reference(y, u)[ref.aug.ib]
        assert fast.last_fault == ref.core.last_fault
        assert np.max(np.abs(a - b)) <= 1e-11
    assert fast.core.n_faults == ref.core.n_faults == (0 if bad == "none_u" else 1)


def test_mpc_warm_start_from_the_kept_rows_equals_the_full_multiplier_vector():
    """The fast path keeps its rows' multipliers as a list (lam_full formed when read): a
    controller whose lam_full is read (formed) after every step must give the same
    commands and sweeps bit for bit."""
    from auv_dive_mpc import build_controller

    sc = Scenario(case=2, duration=4.0)           # the default loop (kf-wave + forecast in waves)
    log = _recorded(4.0, observer="auto")
    ref = np.array([sc.z_ref, np.deg2rad(sc.theta_ref_deg)])
    lazy, formed = build_controller(sc)[0], build_controller(sc)[0]
    warm = 0
    for k in range(len(log.t)):
        out = []
        for c in (lazy, formed):
            c.set_past(float(log.delta_cmd[k - 1]) if k else 0.0, np.array(log.xhat[k - 1]) if k else None)
            c.set_disturbance(log.dist[k])
            r = c.step(log.xhat[k], ref)
            out.append((r.delta, r.iterations, r.active_constraints))
        lf = formed.lam_full                     # forms the full vector every step
        warm += bool(np.any(lf > 0))
        assert out[0] == out[1]
    assert warm > 0.3 * len(log.t)               # warm starts with active rows were exercised
    np.testing.assert_array_equal(lazy.lam_full, formed.lam_full)
