"""mpc_node: /auv/state_estimate (+ /auv/reference) -> /auv/elevator_cmd.

A thin rclpy wrapper over ``make_controller`` (MPC-NMOL or NMPC), built exactly
as the in-process runner builds it.  Each estimate is answered in its
callback by one controller step; the command carries the estimate's stamp
(SPEC s4) and /auv/mpc/diagnostics the solver figures of that step (solve
time, QP iterations, converged, active constraints, violation, fallback).

The setpoint starts at the parameters (z_ref m, theta_ref_deg deg) and follows
/auv/reference (latched, so a setpoint published before this node started is
received too).  An estimate whose stamp was already answered (a lockstep
retransmission) gets the same command again without a new solve: the
controller is stateful (u(k-1), warm start), so solving twice would change it.

Run-time faults (WARN on /auv/mpc/diagnostics, message naming what happened;
a command is published for every estimate):

* non-finite estimate: the command is held (the core's 'nonfinite-state'
  fallback: delta(k) = delta(k-1), within the limits);
* stale estimate: an estimate the observer marks as a prediction (the
  unobserved variance on its covariance diagonal, see observer_node) for
  longer than ``max_coast_s`` of sample time in a row: the command is held
  (delta(k) = delta(k-1), no solve) until a corrected estimate arrives;
* a gap in the estimate stamps (dropped measurements, a dead observer): the
  sim held the last command meanwhile; reported, then controlled as usual;
* a QP that did not converge or whose result violates the constraints: the
  core's fallback (clip to the input and rate box), reported with its status;
* any other exception in the controller step: ERROR status, command held;
* started (or restarted after a kill) at t > 0: u(k-1) is taken from the
  sim's last 'holding' status on /auv/sim/diagnostics (the command the plant
  is holding), else 0 (E14), and said so.
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np

from auv_dive_msgs_py import node_common as nc
from auv_dive_msgs_py.ros_env import ensure_ros_env

ensure_ros_env()

from rclpy.node import Node  # noqa: E402

from auv_dive_msgs_py import contract as C  # noqa: E402
from auv_dive_msgs_py import convert as cv  # noqa: E402
from auv_dive_msgs_py.model import get_model  # noqa: E402

NODE_PARAMS = {'max_coast_s': 0.25, 'expect_subscribers': 0}


class MpcNode(nc.AnsweringNode, Node):
    def __init__(self, argv=None):
        super().__init__('mpc', automatically_declare_parameters_from_overrides=False)
        p = self._setup(NODE_PARAMS)
        max_coast = p['max_coast_s']
        self.max_coast_ns = int(round(1e9 * max(0.0, nc.as_float('max_coast_s', max_coast))))
        from auv_dive_mpc.disturbance import build_controller
        # The same call as auv_dive_sim.runner.build_control.
        self.ctrl, self.state_bias = build_controller(self.sc)
        load = getattr(self.ctrl.disturbance, 'load', None) if hasattr(self.ctrl, 'disturbance') else None
        # The observer's load states arrive on their own topic: an estimate waits for
        # the load states of its stamp (messages of two topics arrive in any order).
        self.load_names = load.names if (load is not None and self.sc.observer != 'truth') else None
        self.dist = {}       # t_ns -> d
        self.waiting = {}    # t_ns -> state estimate waiting for its d
        self.ref = np.array([self.sc.z_ref, np.deg2rad(self.sc.theta_ref_deg)])
        self.pub = self.create_publisher(cv.JointState, C.ELEVATOR_CMD, C.qos_profile(C.ELEVATOR_CMD))
        self.diag = self.create_publisher(cv.DiagnosticArray, C.MPC_DIAGNOSTICS,
                                          C.qos_profile(C.MPC_DIAGNOSTICS))
        self.create_subscription(cv.Odometry, C.STATE_ESTIMATE, self._on_xhat,
                                 C.qos_profile(C.STATE_ESTIMATE))
        self.create_subscription(cv.PoseStamped, C.REFERENCE, self._on_ref, C.qos_profile(C.REFERENCE))
        if self.load_names is not None:
            self.create_subscription(cv.JointState, C.DISTURBANCE_STATE, self._on_dist,
                                     C.qos_profile(C.DISTURBANCE_STATE))
        self.create_subscription(cv.DiagnosticArray, C.SIM_DIAGNOSTICS, self._on_sim_diag,
                                 C.qos_profile(C.SIM_DIAGNOSTICS))
        self.answered = {}   # t_ns -> delta of the last few samples
        self.count = 0
        self.last_t = None        # stamp of the last estimate answered
        self.coast_since = None   # stamp of the first of a run of uncorrected estimates
        self.sim_held = None      # the command the sim last said it holds (rad)
        self.t_start = time.monotonic()

    def _on_sim_diag(self, msg):
        try:
            d = cv.diagnostics_to_dict(msg)
        except nc.BadInput:
            return
        held = d['values'].get('held')
        if isinstance(held, (int, float)) and math.isfinite(held):
            self.sim_held = float(held)

    def _on_dist(self, msg):
        try:
            t_ns, d = cv.disturbance_to_d(msg, self.load_names)
        except nc.BadInput as e:
            self.get_logger().warn(f'ignored disturbance state: {e}')
            return
        self.dist[t_ns] = d
        if len(self.dist) > 64:
            for t in sorted(self.dist)[:-32]:
                del self.dist[t]
        waiting = self.waiting.pop(t_ns, None)
        if waiting is not None:
            self._on_xhat(waiting)

    def _on_ref(self, msg):
        try:
            _, r = cv.reference_to_r(msg)
        except nc.BadInput as e:
            self.get_logger().warn(f'ignored reference: {e}')
            return
        if not np.all(np.isfinite(r)):
            self.get_logger().warn(f'ignored non-finite reference {r.tolist()}')
            return
        try:
            r = self.ctrl._check_ref(r)   # the bounds of this controller's tuning
        except nc.BadInput as e:
            self.get_logger().warn(f'ignored reference: {e}')
            return
        self.ref = r

    def _on_xhat(self, msg):
        if getattr(self, '_drain_queue', None) is not None:
            self._drain_queue.append(msg)
            return
        t_ns = cv.header_ns(msg)
        if t_ns in self.answered:
            self.pub.publish(cv.elevator_msg(t_ns, self.answered[t_ns]))
            return
        if self.load_names is not None and t_ns not in self.dist:
            self.waiting[t_ns] = msg
            if len(self.waiting) > 16:
                del self.waiting[min(self.waiting)]
            return
        p, v = msg.pose.pose, msg.twist.twist
        try:
            theta = cv.quaternion_to_pitch(p.orientation.x, p.orientation.y, p.orientation.z,
                                           p.orientation.w)
        except nc.BadInput:
            theta = float('nan')  # the core holds on a non-finite estimate
        xhat = np.array([v.linear.z, v.angular.y, p.position.z, theta], float)
        uncorrected = msg.pose.covariance[14] >= 0.5 * cv.UNOBSERVED_VARIANCE  # [z, z] entry
        notes, faults = [], []
        if (self.last_t is None and t_ns > 0 and self.sim_held is None and self.mode == 'lockstep'
                and self.expect_subscribers > 0 and time.monotonic() < self.t_start + 2.0):
            # Joined a running lockstep graph without knowing the command the plant
            # holds: let the sim retransmit (its retry status carries 'held') first.
            return
        if self.last_t is None and t_ns > 0:
            faults.append('restart')
            if self.sim_held is not None:
                self.ctrl.u_prev = min(max(self.sim_held, self.ctrl.u_min), self.ctrl.u_max)
                notes.append(f'started at t = {t_ns / 1e9:.3f} s: u(k-1) = {self.ctrl.u_prev:.6g} rad, '
                             "the command the sim holds")
            else:
                notes.append(f'started at t = {t_ns / 1e9:.3f} s: u(k-1) unknown, taken as 0 (E14)')
        elif self.last_t is not None and t_ns - self.last_t > self.sc.Ts_ns:
            n = (t_ns - self.last_t) // self.sc.Ts_ns - 1
            faults.append(f'estimate_gap_{n}')
            notes.append(f'{n} sample(s) without an estimate before this one (the sim held the command)')
        if uncorrected:
            self.coast_since = t_ns if self.coast_since is None else self.coast_since
        else:
            self.coast_since = None
        stale = uncorrected and t_ns - self.coast_since >= self.max_coast_ns
        level = cv.OK
        if stale:
            values, u, status = self._hold(t_ns)
            faults.append('stale_estimate')
            notes.append(f'estimate not corrected by a measurement for {(t_ns - self.coast_since) / 1e9:.3f} s '
                         f'(> max_coast_s): holding {u:.6g} rad')
        else:
            try:
                d = self.dist.pop(t_ns, None) if self.load_names is not None else None
                if self.state_bias is not None:
                    d = self.state_bias.update(xhat, self.ctrl.u_prev)
                if hasattr(self.ctrl, 'set_disturbance'):
                    self.ctrl.set_disturbance(d)
                res = self.ctrl.step(xhat, self.ref)
                u = float(res.delta)
                values = nc.controller_diag_values(res)
                status = str(res.status)
                if res.fallback == 'nonfinite-state':
                    faults.append('nonfinite_estimate')
                    notes.append(f'non-finite estimate {xhat.tolist()}: holding {u:.6g} rad')
                elif res.fallback:
                    faults.append(res.fallback)
                    notes.append(f'QP {res.status}: fallback {res.fallback}, command {u:.6g} rad')
                if not math.isfinite(u):   # never sent: hold instead
                    raise ValueError(f'controller returned {u!r}')
            except Exception as e:  # noqa: BLE001 - a node must keep answering
                values, u, status = self._hold(t_ns)
                faults.append('controller_error')
                notes.append(f'controller step failed ({type(e).__name__}: {e}): holding {u:.6g} rad')
                level = cv.ERROR
        self.pub.publish(cv.elevator_msg(t_ns, u))
        self.answered[t_ns] = u
        if len(self.answered) > 16:
            del self.answered[min(self.answered)]
        self.last_t = t_ns
        self.count += 1
        values['z_ref'] = float(self.ref[0])
        values['theta_ref'] = float(self.ref[1])
        if faults:
            values['fault'] = ','.join(faults)
            level = max(level, cv.WARN)
            status = '; '.join(notes) if notes else status
        self.diag.publish(cv.diagnostics_msg(t_ns, 'auv_dive_mpc', level=level,
                                             message=status, values=values))

    def _hold(self, t_ns):
        """delta(k) = delta(k-1), inside the input box; no solve (diag values, u, status)."""
        c = self.ctrl
        u = float(min(max(c.u_prev, c.u_min), c.u_max)) if math.isfinite(c.u_prev) else 0.0
        c.u_prev = u
        if hasattr(c, 'x_prev'):
            c.x_prev = None   # the disturbance estimate would span the gap
        values = {'solve_time_us': 0.0, 'qp_iterations': 0, 'converged': False, 'active_constraints': 0,
                  'max_violation': 0.0, 'fallback': 'hold'}
        return values, u, "hold"

    def _answer(self, msg):
        self._on_xhat(msg)


def main(args=None) -> int:
    return nc.node_main('mpc_node', lambda argv, stop: MpcNode(argv), args)


if __name__ == '__main__':
    sys.exit(main())
