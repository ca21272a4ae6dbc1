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

Run-time faults (each reported as a WARN status on /auv/observer/diagnostics
naming what happened; the estimate is still published for the sample):

* a measurement the gate rejects (``node_common.MeasurementGate``: NaN/inf,
  out of range, frozen for ``stale_samples`` samples, or further than the
  gate from the one-step prediction) is not used: the observer predicts
  through it (the core's open-loop step with u(k-1));
* a gap in the stamps (dropped samples) is predicted through sample by
  sample with the held command; a gap over ``max_gap_s`` re-initialises;
* started (or restarted after a kill) at t > 0: the observer has no state and
  initialises from the first measurement it gets (E15: w = q = 0), said so
  in the status of that sample.

An estimate not corrected by a measurement (a prediction) carries the
unobserved variance (``convert.UNOBSERVED_VARIANCE``) on the diagonal of its
covariance; a corrected one carries none (all zero), as before.  The MPC node
counts such samples and holds its command after ``max_coast_s``.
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

NODE_PARAMS = {'u_wait_s': 2.0, 'depth_min_m': -10.0, 'depth_max_m': 1000.0,
               'gate_depth_m': 0.5, 'gate_pitch_deg': 10.0, 'stale_samples': 10,
               'reacquire_s': 0.5, 'max_gap_s': 5.0, 'expect_subscribers': 0}
NAN2 = np.array([np.nan, np.nan])
#: Covariance of an estimate that no measurement corrected (a prediction).
COAST_COV = np.eye(4) * cv.UNOBSERVED_VARIANCE


class ObserverNode(nc.AnsweringNode, Node):
    def __init__(self, argv=None):
        super().__init__('observer', automatically_declare_parameters_from_overrides=False)
        p = self._setup(NODE_PARAMS)
        self.u_wait_s = nc.as_float('u_wait_s', p['u_wait_s'], positive=True)
        self.Ts_ns = self.sc.Ts_ns
        Ts = self.sc.Ts
        gate_depth = max(nc.as_float('gate_depth_m', p['gate_depth_m'], positive=True), 6.0 * self.sc.sigma_z)
        gate_pitch = max(np.deg2rad(nc.as_float('gate_pitch_deg', p['gate_pitch_deg'], positive=True)),
                         6.0 * np.deg2rad(self.sc.sigma_theta_deg))
        reacq = nc.as_float('reacquire_s', p['reacquire_s'], positive=True)
        stale = nc.as_float('stale_samples', p['stale_samples'], positive=True)
        if stale != int(stale):
            raise nc.BadInput(f'stale_samples must be an integer >= 1, got {p["stale_samples"]!r}')
        self.gate = nc.MeasurementGate(
            depth_min=nc.as_float('depth_min_m', p['depth_min_m']),
            depth_max=nc.as_float('depth_max_m', p['depth_max_m']),
            gate_depth=float(gate_depth), gate_pitch=float(gate_pitch), stale_samples=int(stale),
            reacquire_samples=max(1, int(round(reacq / Ts))))
        self.max_gap = int(round(nc.as_float('max_gap_s', p['max_gap_s'], positive=True) / Ts))
        self.truth = self.sc.observer == 'truth'
        self.model = get_model(self.sc.plant, self.sc.Ts)
        self.load_model = None
        if not self.truth:
            from auv_dive_observer.estimators import build_estimator
            # The same call as auv_dive_sim.runner.build_observer.
            self.obs = build_estimator(self.sc)
            self.load_model = getattr(self.obs, 'load_model', None)
        self.pub = self.create_publisher(cv.Odometry, C.STATE_ESTIMATE,
                                         C.qos_profile(C.STATE_ESTIMATE))
        if self.load_model is not None:
            # The load states for the MPC (before the estimate: the MPC waits for both)
            # and the load estimate for tools (issue 14).
            self.pub_d = self.create_publisher(cv.JointState, C.DISTURBANCE_STATE,
                                               C.qos_profile(C.DISTURBANCE_STATE))
            self.pub_w = self.create_publisher(cv.WrenchStamped, C.WAVE_ESTIMATE,
                                               C.qos_profile(C.WAVE_ESTIMATE))
        self.diag = self.create_publisher(cv.DiagnosticArray, C.OBSERVER_DIAGNOSTICS,
                                          C.qos_profile(C.OBSERVER_DIAGNOSTICS))
        if self.truth:
            self.create_subscription(cv.Odometry, C.GROUND_TRUTH, self._on_truth,
                                     C.qos_profile(C.GROUND_TRUTH))
        else:
            self.create_subscription(cv.PoseWithCovarianceStamped, C.MEASUREMENT, self._on_y,
                                     C.qos_profile(C.MEASUREMENT))
        # The sim's 'cmd_timeout' status names the command it held for a sample: that
        # is u(k-1) for the next one (no waiting for an answer that will not come).
        self.create_subscription(cv.DiagnosticArray, C.SIM_DIAGNOSTICS, self._on_sim_diag,
                                 C.qos_profile(C.SIM_DIAGNOSTICS))
        # Subscribed in truth mode too, so the graph looks the same to the sim's ready check.
        self.create_subscription(cv.JointState, C.ELEVATOR_CMD, self._on_u,
                                 C.qos_profile(C.ELEVATOR_CMD))
        self.cmds = {}          # t_ns -> delta, commands not yet consumed
        self.held_stamps = set()  # samples whose command the sim held (timeout)
        self.u_last = 0.0       # latest command received (0 before any, E14)
        self.u_last_t = None
        self.pending = []       # [(t_ns, y, arrival wall time)], sorted by stamp
        self.answered = {}      # t_ns -> xhat of the last few answered samples
        self.answered_d = {}    # t_ns -> load states d of the same samples
        self.last_t = None      # stamp of the last estimate
        self.count = 0
        self.coast = 0          # estimates in a row not corrected by a measurement
        self.first = True       # nothing estimated yet by this process
        self.create_timer(0.05, self._check_wait)  # wall timer: only for the u_wait_s timeout

    # --- inputs ---------------------------------------------------------------
    def _on_u(self, msg):
        try:
            t_ns, u = cv.elevator_to_delta(msg)
        except nc.BadInput as e:
            self.get_logger().warn(f'ignored elevator command: {e}')
            return
        if t_ns in self.held_stamps:
            return   # a late answer: the sim had already held the previous command
        self.cmds[t_ns] = u
        if self.u_last_t is None or t_ns >= self.u_last_t:
            self.u_last, self.u_last_t = u, t_ns
        # keep the buffer short: only commands at or after the last answered sample matter
        if len(self.cmds) > 64:
            for t in sorted(self.cmds)[:-32]:
                del self.cmds[t]
        self._drain()

    def _on_sim_diag(self, msg):
        try:
            d = cv.diagnostics_to_dict(msg)
        except nc.BadInput:
            return
        v = d['values']
        held = v.get('held')
        if v.get('fault') == 'cmd_timeout' and isinstance(held, (int, float)):
            t_ns = cv.header_ns(msg)
            self.cmds[t_ns] = float(held)   # what the plant applied over [t_k, t_k+1)
            self.held_stamps.add(t_ns)
            if len(self.held_stamps) > 64:
                self.held_stamps = set(sorted(self.held_stamps)[-32:])
            self.u_last, self.u_last_t = float(held), t_ns
            if not self.truth:
                self._drain()

    def _on_y(self, msg):
        if getattr(self, '_drain_queue', None) is not None:
            self._drain_queue.append(msg)
            return
        t_ns = cv.header_ns(msg)
        p = msg.pose.pose
        try:
            theta = cv.quaternion_to_pitch(p.orientation.x, p.orientation.y, p.orientation.z,
                                           p.orientation.w)
        except nc.BadInput:
            theta = float('nan')  # a NaN / zero quaternion: the gate rejects the sample
        y = np.array([p.position.z, theta], float)
        if self.last_t is not None and t_ns < self.last_t and t_ns not in self.answered:
            self._publish_diag(t_ns, cv.WARN, f'old measurement t = {t_ns / 1e9:.3f} s after '
                               f't = {self.last_t / 1e9:.3f} s: ignored', {'fault': 'old_y'})
            return
        if t_ns in self.answered:  # retransmission: answer again, do not update twice
            self._publish(t_ns, self.answered[t_ns], None, resent=True)
            return
        if any(e[0] == t_ns for e in self.pending):  # retransmission of a sample still waiting
            return
        self.pending.append((t_ns, y, time.monotonic()))
        self.pending.sort(key=lambda e: e[0])
        self._drain()

    def _on_truth(self, msg):
        try:
            t_ns, x = cv.odometry_to_x(msg)
        except nc.BadInput as e:
            self._publish_diag(cv.header_ns(msg), cv.WARN, f'bad ground truth: {e}', {'fault': 'bad_truth'})
            return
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
            self._estimate(t_ns, y, u_prev, fault)

    def _estimate(self, t_ns, y, u_prev, fault):
        """One observer update for y(t_ns) (gap, gate and restart handling around the core)."""
        faults = [fault] if fault else []
        notes = []
        started = getattr(self.obs, '_started', not self.first)
        gap = 0
        if started and self.last_t is not None:
            gap = (t_ns - self.last_t) // self.Ts_ns - 1
        if gap > self.max_gap:
            faults.append('gap_reset')
            notes.append(f'{gap} samples missing (> max_gap_s): re-initialised from this measurement (E15)')
            self.obs.reset()
            self.gate.reset()
            started = False
        elif gap > 0:
            # Dropped samples: the plant ran on the held command (the answer to last_t).
            u_gap = self.cmds.get(self.last_t, self.u_last)
            for _ in range(gap):
                self.obs.update(NAN2, u_gap)
            u_prev = u_gap
            faults.append(f'gap_{gap}')
            notes.append(f'{gap} sample(s) missing before this one: predicted through with u = {u_gap:.6g} rad')
            self.coast += gap
        y_pred = None
        if started:
            x = self.obs.xhat
            if np.all(np.isfinite(x)):
                y_pred = (self.model.C @ self.model.step(x, u_prev))
        accept, reason, reinit = self.gate.check(y, y_pred)
        if reason:
            faults.append(reason)
        if not accept:
            notes.append(f'measurement {reason[:-2].replace("_", "-")} (z = {y[0]:.6g} m, theta = {y[1]:.6g} rad) '
                         'rejected: predicting through it')
        if reinit:
            notes.append('re-acquired after a run of rejections: re-initialised from this measurement (E15)')
            self.obs.reset()
        if self.first and t_ns > 0:
            faults.append('restart')
            notes.append(f'started at t = {t_ns / 1e9:.3f} s with no state: initialised from the first '
                         'measurement (E15: w = q = 0)')
        self.first = False
        xhat = self.obs.update(y if accept else NAN2, u_prev)
        obs_fault = getattr(self.obs, 'last_fault', None)
        if obs_fault and (accept or 'nonfinite_y' not in obs_fault):
            faults.append(obs_fault)
        corrected = accept and getattr(self.obs, '_started', True) and not (
            obs_fault and 'nonfinite_y' in obs_fault)
        self.coast = 0 if corrected else self.coast + 1
        self.cmds.pop(t_ns - self.Ts_ns, None)
        if self.load_model is not None:
            self.answered_d[t_ns] = self.obs.d
            if len(self.answered_d) > 16:
                del self.answered_d[min(self.answered_d)]
        self.answered[t_ns] = (xhat, None if corrected else COAST_COV)
        if len(self.answered) > 16:
            del self.answered[min(self.answered)]
        self.last_t = t_ns
        msg = '; '.join(notes) if notes else (','.join(faults) if faults else None)
        self._publish(t_ns, xhat, ','.join(faults) or None, u_prev=u_prev, message=msg,
                      cov=None if corrected else COAST_COV)

    def _check_wait(self):
        if self.pending:
            self._drain(now=time.monotonic())

    # --- outputs ------------------------------------------------------------------
    def _publish(self, t_ns, xhat, fault, u_prev=None, resent=False, message=None, cov=None):
        if resent:
            xhat, cov = xhat if isinstance(xhat, tuple) else (xhat, None)
        d = self.answered_d.get(t_ns) if self.load_model is not None else None
        if d is not None:
            self.pub_d.publish(cv.disturbance_msg(t_ns, self.load_model.names, d))
            w = self.load_model.load(d)
            self.pub_w.publish(cv.wave_wrench_msg(t_ns, float(w[0]), float(w[1])))
        self.pub.publish(cv.odometry_msg(t_ns, xhat, cov))
        if resent:
            return
        self.count += 1
        values = {'k': t_ns // self.Ts_ns, 'kind': self.sc.observer, 'fault': fault or ''}
        if u_prev is not None:
            values['u_prev'] = float(u_prev)
        if not self.truth:
            values['coast_samples'] = self.coast
        self._publish_diag(t_ns, cv.WARN if fault else cv.OK, message or fault or 'ok', values)

    def _publish_diag(self, t_ns, level, message, values):
        self.diag.publish(cv.diagnostics_msg(t_ns, 'auv_dive_observer', level=level,
                                             message=message, values=values))

    # --- lifecycle -------------------------------------------------------------
    def _answer(self, msg):
        self._on_y(msg)


def main(args=None) -> int:
    return nc.node_main('observer_node', lambda argv, stop: ObserverNode(argv), args)


if __name__ == '__main__':
    sys.exit(main())
