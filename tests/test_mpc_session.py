"""MpcSession (the MPC node's protocol) without ROS: retransmissions, stale holds, gaps,
restarts with u(k-1), failing steps and references, against a controller driven by hand."""
from __future__ import annotations

import math

import numpy as np

from auv_dive_msgs_py.interface.contract import (CONTROLLER_DIAG_KEYS, DIAG_ERROR, DIAG_OK, DIAG_WARN,
                                       Diagnostic)
from auv_dive_msgs_py.vehicle.model import DELTA_MAX_RAD, get_model
from auv_dive_mpc import make_controller
from auv_dive_mpc.session import Command, MpcSession, is_uncorrected

TS_NS = 10_000_000
MODEL = get_model("paper", 0.01)
REF = [5.0, 0.0]
X0 = np.array([0.0, 0.0, 0.0, 0.0])


def t(k):
    return k * TS_NS


def ctrl():
    return make_controller("mpc-nmol", MODEL, tuning="default")


def session(**kw):
    return MpcSession(ctrl(), REF, TS_NS, **kw)


def split(out):
    cmd = [o for o in out if isinstance(o, Command)]
    diag = [o for o in out if isinstance(o, Diagnostic)]
    return cmd, diag


def x_at(k):
    return np.array([0.01, 0.0, 0.02 * k, 0.001 * k])


def test_each_estimate_gets_the_controllers_step():
    s = session()
    ref = ctrl()
    for k in range(5):
        cmd, diag = split(s.on_estimate(t(k), x_at(k), uncorrected=False))
        assert cmd[0].delta == ref.step(x_at(k), REF).delta
        assert diag[0].level == DIAG_OK and "fault" not in diag[0].values
        assert list(diag[0].values) == [*CONTROLLER_DIAG_KEYS, "z_ref", "theta_ref"]
    assert s.count == 5


def test_retransmission_gets_the_same_command_without_a_solve():
    s = session()
    (c0,), _ = split(s.on_estimate(t(0), x_at(0), False))
    u_prev = s.ctrl.u_prev
    out = s.on_estimate(t(0), x_at(0) + 1.0, False)
    assert out == [Command(t(0), c0.delta)]
    assert s.ctrl.u_prev == u_prev and s.count == 1


def test_stale_estimate_holds_after_max_coast():
    s = session(max_coast_ns=t(3))
    for k in range(3):
        s.on_estimate(t(k), x_at(k), False)
    held = s.ctrl.u_prev
    assert held != 0.0
    for k in range(3, 6):                          # coasting since t(3): solved while < 3 samples
        cmd, diag = split(s.on_estimate(t(k), x_at(k), True))
        assert "fault" not in diag[0].values
    held = cmd[0].delta
    cmd, diag = split(s.on_estimate(t(6), x_at(6), True))
    assert cmd[0].delta == held
    assert diag[0].values["fault"] == "stale_estimate" and diag[0].values["fallback"] == "hold"
    assert diag[0].values["qp_iterations"] == 0 and diag[0].level == DIAG_WARN
    assert "not corrected by a measurement for 0.030 s" in diag[0].message
    cmd, diag = split(s.on_estimate(t(7), x_at(7), False))  # corrected again: solves
    assert "fault" not in diag[0].values


def test_restart_takes_u_prev_from_the_sim_and_clips_it():
    s = session()
    s.on_sim_status({"held": 0.2, "fault": "cmd_timeout"})
    cmd, diag = split(s.on_estimate(t(500), x_at(5), False))
    rate = s.ctrl.du_max_ctrl
    assert abs(cmd[0].delta - 0.2) <= rate + 1e-15            # one rate-limited step from 0.2
    assert diag[0].values["fault"].split(",")[0] == "restart"   # (+ the QP's own status)
    assert "u(k-1) = 0.2 rad, the command the sim holds" in diag[0].message
    s = session()
    s.on_sim_status({"held": 2.0})                           # outside the 30 deg box
    s.on_estimate(t(500), x_at(5), False)
    assert abs(s.ctrl.u_prev - DELTA_MAX_RAD) <= s.ctrl.du_max_ctrl + 1e-15
    s = session()
    s.on_sim_status({"held": float("nan")})                  # ignored
    _, diag = split(s.on_estimate(t(500), x_at(5), False))
    assert "u(k-1) unknown, taken as 0 (E14)" in diag[0].message


def test_joining_lockstep_waits_for_the_sims_held_command():
    s = session(join_wait=True, t_start=100.0, join_wait_s=2.0)
    assert s.on_estimate(t(500), x_at(5), False, now=101.0) == []
    cmd, diag = split(s.on_estimate(t(501), x_at(5), False, now=102.5))   # waited long enough
    assert diag[0].values["fault"] == "restart"
    s = session(join_wait=True, t_start=100.0)
    s.on_sim_status({"held": 0.1})
    assert s.on_estimate(t(500), x_at(5), False, now=100.1) != []
    # the wait counts from when the node starts answering (its writers matched), not from its build
    s = session(join_wait=True, t_start=100.0, join_wait_s=2.0)
    s.restart_join_wait(130.0)
    assert s.on_estimate(t(500), x_at(5), False, now=131.0) == []
    s.on_sim_status({"held": 0.1})
    _, diag = split(s.on_estimate(t(501), x_at(5), False, now=131.5))
    assert "the command the sim holds" in diag[0].message


def test_gap_is_reported_then_controlled():
    s = session()
    s.on_estimate(t(0), x_at(0), False)
    cmd, diag = split(s.on_estimate(t(3), x_at(3), False))
    assert diag[0].values["fault"] == "estimate_gap_2" and diag[0].level == DIAG_WARN
    assert diag[0].values["qp_iterations"] > 0


def test_nonfinite_estimate_holds():
    s = session()
    s.on_estimate(t(0), x_at(0), False)
    u0 = s.ctrl.u_prev
    cmd, diag = split(s.on_estimate(t(1), [np.nan, 0, 5, 0], False))
    assert diag[0].values["fault"] == "nonfinite_estimate"
    assert cmd[0].delta == u0                                  # _apply(0): no move


def test_a_failing_step_holds_with_an_error_status():
    s = session()
    s.on_estimate(t(0), x_at(0), False)
    u0 = s.ctrl.u_prev

    def boom(*a, **k):
        raise RuntimeError("solver exploded")
    s.ctrl.step = boom
    cmd, diag = split(s.on_estimate(t(1), x_at(1), False))
    assert cmd[0].delta == u0 and math.isfinite(cmd[0].delta)
    assert diag[0].level == DIAG_ERROR and diag[0].values["fault"] == "controller_error"
    assert "controller step failed (RuntimeError: solver exploded)" in diag[0].message


def test_reference_changes_and_rejections():
    s = session()
    assert s.set_reference([6.0, 0.01]) is None
    _, diag = split(s.on_estimate(t(0), x_at(0), False))
    assert diag[0].values["z_ref"] == 6.0 and diag[0].values["theta_ref"] == 0.01
    assert s.set_reference([np.nan, 0.0]) == "ignored non-finite reference [nan, 0.0]"
    msg = s.set_reference([5.0, 3.0])
    assert msg.startswith("ignored reference: theta_ref 3 rad outside the pitch bounds")
    np.testing.assert_array_equal(s.ref, [6.0, 0.01])


def test_uncorrected_marker():
    assert is_uncorrected(1.0e6) and is_uncorrected(0.5e6) and not is_uncorrected(0.0)


def test_join_wait_outlasts_the_provenance_hold():
    """A restarted node's wait for the sim's 'held' must outlast Pending's hold of that status
    (issue 25's provenance): with 2 s against 5 s, a restart under load started from 0."""
    from auv_dive_msgs_py.interface.provenance import PENDING_MAX_WAIT_S, Pending, Provenance
    from auv_dive_mpc.session import JOIN_WAIT_S

    assert JOIN_WAIT_S > PENDING_MAX_WAIT_S
    assert Pending(Provenance(lambda topic: [])).max_wait_s == PENDING_MAX_WAIT_S
    s = session(join_wait=True, t_start=100.0)
    assert s.on_estimate(t(500), x_at(5), False, now=100.0 + PENDING_MAX_WAIT_S) == []   # still waiting
