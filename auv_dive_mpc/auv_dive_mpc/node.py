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
"""
from __future__ import annotations

import math
import sys

import numpy as np

from auv_dive_msgs_py import node_common as nc
from auv_dive_msgs_py.ros_env import ensure_ros_env

ensure_ros_env()

from rclpy.node import Node  # noqa: E402

from auv_dive_msgs_py import contract as C  # noqa: E402
from auv_dive_msgs_py import convert as cv  # noqa: E402
from auv_dive_msgs_py.model import get_model  # noqa: E402


class MpcNode(Node):
    def __init__(self, argv=None):
        super().__init__('mpc', automatically_declare_parameters_from_overrides=False)
        p = nc.declare_params(self)
        self.sc = nc.scenario_from_params(p)
        self.mode = nc.check_mode(p['mode'])
        from auv_dive_mpc import make_controller
        # The same call as auv_dive_sim.runner.build_controller.
        self.ctrl = make_controller(self.sc.controller, get_model(self.sc.plant, self.sc.Ts),
                                    tuning=self.sc.tuning)
        self.ref = np.array([self.sc.z_ref, np.deg2rad(self.sc.theta_ref_deg)])
        self.pub = self.create_publisher(cv.JointState, C.ELEVATOR_CMD, C.qos_profile(C.ELEVATOR_CMD))
        self.diag = self.create_publisher(cv.DiagnosticArray, C.MPC_DIAGNOSTICS,
                                          C.qos_profile(C.MPC_DIAGNOSTICS))
        self.create_subscription(cv.Odometry, C.STATE_ESTIMATE, self._on_xhat,
                                 C.qos_profile(C.STATE_ESTIMATE))
        self.create_subscription(cv.PoseStamped, C.REFERENCE, self._on_ref, C.qos_profile(C.REFERENCE))
        self.answered = {}   # t_ns -> delta of the last few samples
        self.count = 0

    def _on_ref(self, msg):
        try:
            _, r = cv.reference_to_r(msg)
        except nc.BadInput as e:
            self.get_logger().warn(f'ignored reference: {e}')
            return
        if not np.all(np.isfinite(r)):
            self.get_logger().warn(f'ignored non-finite reference {r.tolist()}')
            return
        self.ref = r

    def _on_xhat(self, msg):
        t_ns, xhat = cv.odometry_to_x(msg)
        if t_ns in self.answered:
            self.pub.publish(cv.elevator_msg(t_ns, self.answered[t_ns]))
            return
        res = self.ctrl.step(xhat, self.ref)
        u = float(res.delta)
        self.pub.publish(cv.elevator_msg(t_ns, u))
        self.answered[t_ns] = u
        if len(self.answered) > 16:
            del self.answered[min(self.answered)]
        self.count += 1
        values = nc.controller_diag_values(res)
        values['z_ref'] = float(self.ref[0])
        values['theta_ref'] = float(self.ref[1])
        level = cv.OK if not res.fallback and math.isfinite(u) else cv.WARN
        self.diag.publish(cv.diagnostics_msg(t_ns, 'auv_dive_mpc', level=level,
                                             message=str(res.status), values=values))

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
    return nc.node_main('mpc_node', lambda argv, stop: MpcNode(argv), args)


if __name__ == '__main__':
    sys.exit(main())
