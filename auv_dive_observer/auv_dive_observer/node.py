"""observer_node: /auv/measurement (+ /auv/elevator_cmd) -> /auv/state_estimate.

A thin rclpy wrapper over ``make_observer`` (NROO eq. 38-39 or the FOO), built
exactly as the in-process runner builds it, so a lockstep graph run and
``auv-dive simulate`` compute the same numbers.  ``observer:=truth``
republishes /auv/ground_truth as the estimate (the runner's x^ = x).

Reacting in callbacks (SPEC s4): an estimate is computed when both y(k) and
u(k-1) are there.  Messages of different publishers arrive in any order, so
measurements wait in a buffer until the command answering the previous
sample has arrived:

* lockstep: y(k) waits for u(k-1) (the command stamped t_{k-1}) if this node
  answered t_{k-1} (so a command for it is due).  If it does not come within
  ``u_wait_s`` wall seconds (the sim gave up waiting for the MPC and held its
  last command), the last command received is used and the fault
  ``u_prev_missing`` is reported.  The first measurement (or one after a
  gap) uses the last command received, 0 before any (E14).
* realtime: no waiting; u(k-1) is the latest command received (what the
  sim's zero-order hold applies).

A measurement whose stamp was already answered (a lockstep retransmission)
is answered again with the same estimate, without updating the observer.
"""
from __future__ import annotations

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

NODE_PARAMS = {'u_wait_s': 2.0}


class ObserverNode(Node):
    def __init__(self, argv=None):
        super().__init__('observer', automatically_declare_parameters_from_overrides=False)
        p = nc.declare_params(self, NODE_PARAMS)
        self.sc = nc.scenario_from_params(p)
        self.mode = nc.check_mode(p['mode'])
        self.u_wait_s = nc.as_float('u_wait_s', p['u_wait_s'], positive=True)
        self.Ts_ns = self.sc.Ts_ns
        self.truth = self.sc.observer == 'truth'
        if not self.truth:
            from auv_dive_observer import make_observer
            # The same call as auv_dive_sim.runner.build_observer.
            self.obs = make_observer(self.sc.observer, get_model(self.sc.plant, self.sc.Ts),
                                     method=self.sc.gain_method)
        self.pub = self.create_publisher(cv.Odometry, C.STATE_ESTIMATE,
                                         C.qos_profile(C.STATE_ESTIMATE))
        self.diag = self.create_publisher(cv.DiagnosticArray, C.OBSERVER_DIAGNOSTICS,
                                          C.qos_profile(C.OBSERVER_DIAGNOSTICS))
        if self.truth:
            self.create_subscription(cv.Odometry, C.GROUND_TRUTH, self._on_truth,
                                     C.qos_profile(C.GROUND_TRUTH))
        else:
            self.create_subscription(cv.PoseWithCovarianceStamped, C.MEASUREMENT, self._on_y,
                                     C.qos_profile(C.MEASUREMENT))
        # Subscribed in truth mode too, so the graph looks the same to the sim's ready check.
        self.create_subscription(cv.JointState, C.ELEVATOR_CMD, self._on_u,
                                 C.qos_profile(C.ELEVATOR_CMD))
        self.cmds = {}          # t_ns -> delta, commands not yet consumed
        self.u_last = 0.0       # latest command received (0 before any, E14)
        self.u_last_t = None
        self.pending = []       # [(t_ns, y, arrival wall time)], sorted by stamp
        self.answered = {}      # t_ns -> xhat of the last few answered samples
        self.last_t = None      # stamp of the last estimate
        self.count = 0
        self.create_timer(0.05, self._check_wait)  # wall timer: only for the u_wait_s timeout

    # --- inputs ---------------------------------------------------------------
    def _on_u(self, msg):
        try:
            t_ns, u = cv.elevator_to_delta(msg)
        except nc.BadInput as e:
            self.get_logger().warn(f'ignored elevator command: {e}')
            return
        self.cmds[t_ns] = u
        if self.u_last_t is None or t_ns >= self.u_last_t:
            self.u_last, self.u_last_t = u, t_ns
        # keep the buffer short: only commands at or after the last answered sample matter
        if len(self.cmds) > 64:
            for t in sorted(self.cmds)[:-32]:
                del self.cmds[t]
        self._drain()

    def _on_y(self, msg):
        try:
            t_ns, y = cv.measurement_to_y(msg)
        except nc.BadInput as e:
            self._publish_diag(cv.header_ns(msg), cv.WARN, f'bad measurement: {e}', {})
            return
        if t_ns in self.answered:  # retransmission: answer again, do not update twice
            self._publish(t_ns, self.answered[t_ns], None, resent=True)
            return
        self.pending.append((t_ns, y, time.monotonic()))
        self.pending.sort(key=lambda e: e[0])
        self._drain()

    def _on_truth(self, msg):
        t_ns, x = cv.odometry_to_x(msg)
        self._publish(t_ns, x, None)

    # --- estimation ---------------------------------------------------------------
    def _u_for(self, t_ns, waited_out: bool):
        """(u(k-1), fault) for the measurement at t_ns, or None to keep waiting."""
        t_prev = t_ns - self.Ts_ns
        if t_prev in self.cmds:
            return self.cmds[t_prev], None
        if self.mode == 'realtime':
            return self.u_last, None
        if self.last_t is None or self.last_t != t_prev:
            # first sample, or a gap: no command is due for an unanswered sample
            return (0.0 if t_ns == 0 else self.u_last), None
        if waited_out:
            return self.u_last, 'u_prev_missing'
        return None

    def _drain(self, now=None):
        while self.pending:
            t_ns, y, t_arr = self.pending[0]
            waited = now is not None and now - t_arr > self.u_wait_s
            r = self._u_for(t_ns, waited)
            if r is None:
                return
            u_prev, fault = r
            self.pending.pop(0)
            xhat = self.obs.update(y, u_prev)
            obs_fault = getattr(self.obs, 'last_fault', None)
            faults = ','.join(f for f in (fault, obs_fault) if f) or None
            self.cmds.pop(t_ns - self.Ts_ns, None)
            self.answered[t_ns] = xhat
            if len(self.answered) > 16:
                del self.answered[min(self.answered)]
            self.last_t = t_ns
            self._publish(t_ns, xhat, faults, u_prev=u_prev)

    def _check_wait(self):
        if self.pending:
            self._drain(now=time.monotonic())

    # --- outputs ------------------------------------------------------------------
    def _publish(self, t_ns, xhat, fault, u_prev=None, resent=False):
        self.pub.publish(cv.odometry_msg(t_ns, xhat))
        if resent:
            return
        self.count += 1
        values = {'k': t_ns // self.Ts_ns, 'kind': self.sc.observer, 'fault': fault or ''}
        if u_prev is not None:
            values['u_prev'] = float(u_prev)
        self._publish_diag(t_ns, cv.WARN if fault else cv.OK, fault or 'ok', values)

    def _publish_diag(self, t_ns, level, message, values):
        self.diag.publish(cv.diagnostics_msg(t_ns, 'auv_dive_observer', level=level,
                                             message=message, values=values))

    # --- lifecycle -------------------------------------------------------------
    def run(self, stop) -> int:
        from rclpy.executors import SingleThreadedExecutor
        self.ex = ex = SingleThreadedExecutor()
        ex.add_node(self)
        while not stop:
            ex.spin_once(timeout_sec=0.1)
        return 0

    def close(self):
        if getattr(self, 'ex', None) is not None:
            self.ex.shutdown(timeout_sec=0)


def main(args=None) -> int:
    return nc.node_main('observer_node', lambda argv, stop: ObserverNode(argv), args)


if __name__ == '__main__':
    sys.exit(main())
