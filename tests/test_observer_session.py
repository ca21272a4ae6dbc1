"""ObserverSession (the observer node's protocol) without ROS: command matching, waits,
retransmissions, gaps, the gate and restarts, against an observer fed by hand."""
from __future__ import annotations

import numpy as np
import pytest

from auv_dive_msgs_py.vehicle.actuator import ActuatorGuard
from auv_dive_msgs_py.interface.contract import DIAG_OK, DIAG_WARN, Diagnostic
from auv_dive_msgs_py.vehicle.model import get_model
from auv_dive_observer import MeasurementGate, make_observer
from auv_dive_observer.session import COAST_COV, Estimate, ObserverSession

TS_NS = 10_000_000
MODEL = get_model("paper", 0.01)


def t(k):
    return k * TS_NS


def y_of(k):
    """A smooth, plausible measurement sequence [z, theta]."""
    return np.array([5.0 + 0.01 * k, 0.02 * np.sin(0.1 * k)])


def fresh():
    return make_observer("nroo", MODEL, method="paper")


def session(**kw):
    kw.setdefault("gate", MeasurementGate())
    # The protocol tests feed arbitrary commands (0.05 rad in one step): an actuator that
    # follows anything; the actuator model itself is tested in test_reliability2.py.
    kw.setdefault("actuator", ActuatorGuard(0.01, max_angle_rad=10.0, max_rate_rad_s=1e9))
    return ObserverSession(fresh(), MODEL, TS_NS, **kw)


def split(out):
    est = [o for o in out if isinstance(o, Estimate)]
    diag = [o for o in out if isinstance(o, Diagnostic)]
    return est, diag


def test_first_sample_is_answered_at_once_with_u_zero():
    s = session()
    est, diag = split(s.on_measurement(0, y_of(0), now=0.0))
    ref = fresh()
    assert len(est) == 1 and len(diag) == 1
    np.testing.assert_array_equal(est[0].xhat, ref.update(y_of(0), 0.0))
    assert est[0].cov is None                       # corrected by y(0)
    assert diag[0].level == DIAG_OK and diag[0].message == "ok"
    assert diag[0].values == {"k": 0, "kind": "nroo", "fault": "", "u_prev": 0.0, "coast_samples": 0}


def test_lockstep_measurement_waits_for_the_command_answering_the_previous_sample():
    s = session()
    s.on_measurement(t(0), y_of(0), now=0.0)
    assert s.on_measurement(t(1), y_of(1), now=0.1) == []          # u(0) not there yet
    assert s.on_command(t(0), 0.05) != []                           # now it is
    ref = fresh()
    ref.update(y_of(0), 0.0)
    x1 = ref.update(y_of(1), 0.05)
    np.testing.assert_array_equal(s.answered[t(1)][0], x1)
    assert s.count == 2


def test_command_arriving_first_is_matched_when_the_measurement_comes():
    s = session()
    s.on_measurement(t(0), y_of(0), now=0.0)
    assert s.on_command(t(0), -0.02) == []                          # nothing pending
    est, diag = split(s.on_measurement(t(1), y_of(1), now=0.0))
    assert diag[0].values["u_prev"] == -0.02
    assert t(0) not in s.cmds                                        # consumed


def test_wait_timeout_uses_the_last_command_and_says_so():
    s = session(u_wait_s=0.5)
    s.on_measurement(t(0), y_of(0), now=0.0)
    s.on_command(t(0), 0.03)
    s.on_measurement(t(1), y_of(1), now=1.0)
    assert s.on_measurement(t(2), y_of(2), now=2.0) == []
    assert s.on_tick(now=2.4) == []                                  # 0.4 s < u_wait_s
    est, diag = split(s.on_tick(now=2.6))
    assert [e.t_ns for e in est] == [t(2)]
    assert diag[0].values["fault"] == "u_prev_missing" and diag[0].level == DIAG_WARN
    assert diag[0].values["u_prev"] == 0.03                           # the latest command


def test_realtime_does_not_wait():
    s = session(mode="realtime")
    s.on_measurement(t(0), y_of(0), now=0.0)
    s.on_command(t(0), 0.01)
    s.on_measurement(t(1), y_of(1), now=0.0)
    est, diag = split(s.on_measurement(t(2), y_of(2), now=0.0))    # no u(1): latest is used
    assert diag[0].values["u_prev"] == 0.01 and diag[0].values["fault"] == ""


def test_retransmission_is_answered_again_without_a_second_update():
    s = session()
    s.on_measurement(t(0), y_of(0), now=0.0)
    before = s.obs.xhat
    out = s.on_measurement(t(0), y_of(0) + 1.0, now=0.0)             # different data, same stamp
    assert len(out) == 1 and isinstance(out[0], Estimate)            # estimate only, no diagnostics
    np.testing.assert_array_equal(out[0].xhat, before)
    np.testing.assert_array_equal(s.obs.xhat, before)
    assert s.count == 1
    # a retransmission of a sample still waiting is dropped
    s.on_measurement(t(1), y_of(1), now=0.0)
    assert s.on_measurement(t(1), y_of(1), now=0.0) == [] and len(s.pending) == 1


def test_old_measurement_is_ignored_with_a_warning():
    s = session(mode="realtime")
    for k in range(20):
        s.on_measurement(t(k), y_of(k), now=0.0)
    out = s.on_measurement(t(1), y_of(1), now=0.0)                   # answered long ago, forgotten
    assert len(out) == 1 and out[0].values == {"fault": "old_y"} and out[0].level == DIAG_WARN
    assert "old measurement t = 0.010 s after t = 0.190 s" in out[0].message


def test_gap_is_predicted_through_with_the_held_command():
    s = session()
    s.on_measurement(t(0), y_of(0), now=0.0)
    s.on_command(t(0), 0.02)
    s.on_measurement(t(1), y_of(1), now=0.0)
    s.on_command(t(1), 0.04)
    est, diag = split(s.on_measurement(t(5), y_of(5), now=0.0))    # samples 2-4 dropped
    ref = fresh()
    ref.update(y_of(0), 0.0)
    ref.update(y_of(1), 0.02)
    for _ in range(3):
        ref.update([np.nan, np.nan], 0.04)
    np.testing.assert_array_equal(est[0].xhat, ref.update(y_of(5), 0.04))
    assert diag[0].values["fault"] == "gap_3" and diag[0].values["u_prev"] == 0.04
    assert "3 sample(s) missing before this one" in diag[0].message
    assert diag[0].values["coast_samples"] == 0                      # y(5) corrected it


def test_gap_over_max_gap_reinitialises_from_the_measurement():
    s = session(max_gap=10)
    s.on_measurement(t(0), y_of(0), now=0.0)
    s.on_command(t(0), 0.02)
    s.on_measurement(t(1), y_of(1), now=0.0)
    est, diag = split(s.on_measurement(t(40), y_of(40), now=0.0))
    assert diag[0].values["fault"] == "gap_reset"
    np.testing.assert_array_equal(est[0].xhat, [0.0, 0.0, *y_of(40)])   # E15: T = I, w = q = 0


def test_restart_at_t_positive_initialises_with_zero_rates():
    s = session()
    est, diag = split(s.on_measurement(t(700), y_of(700), now=0.0))
    assert diag[0].values["fault"] == "restart"
    assert "started at t = 7.000 s with no state" in diag[0].message
    np.testing.assert_array_equal(est[0].xhat, [0.0, 0.0, *y_of(700)])


def test_spike_is_rejected_and_predicted_through_as_a_coast():
    s = session(mode="realtime", gate=MeasurementGate(gate_depth=0.5))
    for k in range(3):
        s.on_measurement(t(k), y_of(k), now=0.0)
    x2 = s.obs.xhat
    bad = y_of(3) + np.array([3.0, 0.0])
    est, diag = split(s.on_measurement(t(3), bad, now=0.0))
    assert diag[0].values["fault"] == "spike_y" and diag[0].values["coast_samples"] == 1
    assert "measurement spike (z = " in diag[0].message
    np.testing.assert_array_equal(est[0].cov, COAST_COV)
    np.testing.assert_allclose(est[0].xhat, MODEL.step(x2, 0.0), rtol=0, atol=1e-12)  # open-loop prediction
    est, diag = split(s.on_measurement(t(4), y_of(4), now=0.0))
    assert est[0].cov is None and diag[0].values["coast_samples"] == 0


def test_nan_measurement_is_rejected_by_the_gate():
    s = session(mode="realtime")
    s.on_measurement(t(0), y_of(0), now=0.0)
    est, diag = split(s.on_measurement(t(1), [np.nan, 0.0], now=0.0))
    assert diag[0].values["fault"] == "nonfinite_y"
    assert np.all(np.isfinite(est[0].xhat)) and est[0].cov is not None


def test_sim_held_command_is_u_prev_and_a_late_answer_is_ignored():
    s = session()
    s.on_measurement(t(0), y_of(0), now=0.0)
    assert s.on_measurement(t(1), y_of(1), now=0.0) == []           # waiting for u(0)
    out = s.on_sim_status(t(0), {"fault": "cmd_timeout", "held": 0.07})
    est, diag = split(out)
    assert diag[0].values["u_prev"] == 0.07
    s.on_command(t(0), 0.5)                                          # the late answer
    assert s.cmds.get(t(0)) is None and s.u_last == 0.07
    assert s.on_sim_status(t(1), {"fault": "other", "held": 1.0}) == []


def test_truth_mode_republishes_the_state():
    s = ObserverSession(None, MODEL, TS_NS, kind="truth")
    x = np.array([0.1, -0.01, 4.0, 0.02])
    est, diag = split(s.on_truth(t(3), x))
    np.testing.assert_array_equal(est[0].xhat, x)
    assert diag[0].values == {"k": 3, "kind": "truth", "fault": ""}
    assert s.on_sim_status(t(3), {"fault": "cmd_timeout", "held": 0.1}) == []
    (d,) = s.bad_truth(t(4), "not finite")
    assert d.values == {"fault": "bad_truth"} and d.message == "bad ground truth: not finite"


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_clean_lockstep_sequence_equals_the_bare_observer(mode):
    """Answering every y(k) after u(k-1) gives exactly the in-process observer's numbers."""
    s = session(mode=mode)
    ref = fresh()
    u = 0.0
    for k in range(50):
        est, _ = split(s.on_measurement(t(k), y_of(k), now=0.0))
        np.testing.assert_array_equal(est[0].xhat, ref.update(y_of(k), u))
        u = 0.01 * np.cos(0.2 * k)
        s.on_command(t(k), u)


def _frozen_run(stale_samples=4, frozen=(10, 20)):
    """Realtime session over y_of(k), the reading frozen (repeated) for k in [frozen), commands
    u(k) = 0.01 cos(0.2 k); returns (session, estimates, diagnostics per k)."""
    s = session(mode="realtime", gate=MeasurementGate(stale_samples=stale_samples, gate_depth=10.0))
    out = []
    for k in range(30):
        y = y_of(frozen[0] - 1) if frozen[0] <= k < frozen[1] else y_of(k)
        out.append(split(s.on_measurement(t(k), y, now=0.0)))
        s.on_command(t(k), 0.01 * np.cos(0.2 * k))
    return s, out


def test_a_frozen_reading_is_undone_when_the_gate_calls_it_stale():
    """The gate uses the first stale_samples - 1 exact repeats; when it rejects the next one,
    the observer is put back to where it was before them and predicts through them: from then
    on the estimate is the one of an observer that never used any repeat."""
    s, out = _frozen_run(stale_samples=4)
    ref = fresh()
    first_bad = 10
    for k in range(30):
        y = y_of(k)
        if first_bad <= k < 20:                      # the reference sees no repeat at all
            y = np.array([np.nan, np.nan])
        xr = ref.update(y, 0.01 * np.cos(0.2 * (k - 1)) if k else 0.0)
        est, diag = out[k]
        fault = diag[0].values["fault"]
        if k < first_bad or k >= first_bad + 2:       # samples 10-11: the two repeats used
            np.testing.assert_allclose(est[0].xhat, xr, rtol=0, atol=1e-12, err_msg=f"k = {k}")
        if k == first_bad + 2:                        # the 4th in a row (y(9) + 3 repeats)
            assert fault == "stale_y,stale_rollback", fault
            assert "the 2 repeats of this reading used before it were undone" in diag[0].message
        elif first_bad + 2 < k < 20:
            assert fault == "stale_y"
    assert s._frozen is None


def test_repeats_that_stop_before_the_gate_keep_their_update():
    """A reading repeated fewer times than stale_samples is a good reading: nothing undone."""
    s, out = _frozen_run(stale_samples=10, frozen=(10, 14))
    ref = fresh()
    for k in range(30):
        y = y_of(9) if 10 <= k < 14 else y_of(k)
        xr = ref.update(y, 0.01 * np.cos(0.2 * (k - 1)) if k else 0.0)
        np.testing.assert_allclose(out[k][0][0].xhat, xr, rtol=0, atol=1e-12)
        assert "stale" not in out[k][1][0].values["fault"]
    assert s._frozen is None


@pytest.mark.parametrize("kind", ["kf-wave", "nroo", "foo", "nroo-wave"])
def test_every_builtin_observer_can_be_copied_for_the_rollback(kind):
    import copy

    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_observer import build_estimator

    o = build_estimator(Scenario(case=2, observer=kind))
    o.update(np.array([0.1, 0.0]), 0.0)
    c = copy.deepcopy(o)
    y, u = np.array([0.12, 0.01]), 0.01
    np.testing.assert_array_equal(o.update(y, u), c.update(y, u))
