"""sim_node: the plant, waves and sensors as a ROS 2 node, and the graph's clock.

Publishes /clock, /auv/measurement, /auv/ground_truth, /auv/wave_wrench,
/auv/sim/diagnostics and (once, latched) the scenario's /auv/reference;
subscribes /auv/elevator_cmd.  Plant and sensors come from
``runner.build_plant`` so a graph run and ``auv-dive simulate`` share them.

Lockstep (``mode:=lockstep``, the default), sample t_k = k Ts_ns:

1. ready: wait (at most ``ready_timeout_s`` wall seconds, then exit 1 naming
   what is missing) until the nodes listed in ``wait_for`` are in the graph:
   observer -> /auv/measurement (or /auv/ground_truth for observer:=truth)
   has a matched subscriber, /auv/state_estimate a publisher; mpc -> the sim's
   /auv/elevator_cmd subscription has a matched publisher and
   /auv/state_estimate a subscriber; recorder -> every sim topic has a matched
   subscriber and /auv/state_estimate, /auv/elevator_cmd, the diagnostics
   topics a subscriber each more than the loop needs.  Then ``settle_s``
   more, for the other nodes' endpoints to match each other.
2. for k = 0..K-1: publish /clock(t_k), y(k) and x(k); spin until the command
   stamped t_k arrives; step the plant with it; publish /auv/wave_wrench(t_k).
   No command within ``retry_s``: y(k) is sent again (the observer and MPC
   answer a repeated stamp from their cache, so nothing is computed twice and
   the recorder drops the byte-identical copy).  No command within
   ``cmd_timeout_s`` (wall seconds, default 0.5): hold the last command
   (zero-order hold), WARN on /auv/sim/diagnostics with the held value, go on.
   This keeps sim time moving through a dead or restarting observer / MPC
   (a node killed by fault injection rejoins by answering the retransmitted
   y(k)).
3. completion: a diagnostics status 'complete' whose values hold the expected
   message counts ('expect:<topic>') that the recorder waits for; the sim
   then waits (at most 5 s) until every reliable message it sent is
   acknowledged and exits 0.

Fault injection (``faults:="KIND@T[:DUR],..."``, see ``auv_dive_sim.faults``):
measurement faults change what /auv/measurement carries for the samples in
[T, T+DUR) (NaN, dropped, frozen, spiked; ground truth stays true); a
dropped sample is not waited for (the held command is applied).  A kill
(``kill-observer``, ``kill-controller``) is announced at the first sample
t_k >= T, before y(k) is sent, by a line ``sim_node: inject SPEC`` on stdout
and a WARN status; in lockstep the sim then pauses ``kill_pause_s`` wall
seconds so the launcher's SIGKILL lands before y(k) goes out.  The start and
end of every measurement fault are WARN statuses on /auv/sim/diagnostics.

Realtime (``mode:=realtime``): a wall-clock loop at Ts; at each tick the
plant steps with the latest command received (zero-order hold), then y(k)
is published.  The 'complete' status reports tick lateness statistics.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from auv_dive_msgs_py import node_common as nc
from auv_dive_msgs_py.ros_env import ensure_ros_env

ensure_ros_env()

from rclpy.duration import Duration  # noqa: E402
from rclpy.node import Node  # noqa: E402

from auv_dive_msgs_py import contract as C  # noqa: E402
from auv_dive_msgs_py import convert as cv  # noqa: E402
from auv_dive_msgs_py.loadmodel import load_model_for  # noqa: E402

NODE_PARAMS = {
    'ready_timeout_s': 60.0,
    'settle_s': 0.5,
    'cmd_timeout_s': 0.5,
    'retry_s': 0.1,
    'wait_for': 'observer,mpc',
    'faults': 'none',
    'kill_pause_s': 0.3,
}
ROLES = ('observer', 'mpc', 'recorder')
#: Topics whose per-step count the recorder must have before it stops.
SIM_TOPICS = (C.CLOCK, C.MEASUREMENT, C.GROUND_TRUTH, C.WAVE_WRENCH)
LOOP_TOPICS = (C.STATE_ESTIMATE, C.ELEVATOR_CMD, C.MPC_DIAGNOSTICS, C.OBSERVER_DIAGNOSTICS)


class SimNode(Node):
    def __init__(self, argv=None):
        super().__init__('sim', automatically_declare_parameters_from_overrides=False)
        p = nc.declare_params(self, NODE_PARAMS)
        self.sc = nc.scenario_from_params(p)
        self.mode = nc.check_mode(p['mode'])
        self.ready_timeout_s = nc.as_float('ready_timeout_s', p['ready_timeout_s'], positive=True)
        self.settle_s = max(0.0, nc.as_float('settle_s', p['settle_s']))
        self.cmd_timeout_s = nc.as_float('cmd_timeout_s', p['cmd_timeout_s'], positive=True)
        self.retry_s = nc.as_float('retry_s', p['retry_s'], positive=True)
        wf = p['wait_for']
        # none: start at once (a sim on its own)
        wf = '' if wf is None or str(wf).strip().lower() in ('', 'none', '[]') else str(wf)
        roles = [r.strip() for r in wf.strip('[]').split(',') if r.strip()]
        bad = [r for r in roles if r not in ROLES]
        if bad:
            raise nc.BadInput(f"wait_for: unknown node(s) {', '.join(map(repr, bad))} "
                              f"(choose from {', '.join(ROLES)})")
        self.roles = set(roles)
        self.kill_pause_s = max(0.0, nc.as_float('kill_pause_s', p['kill_pause_s']))
        from .faults import FaultSchedule
        fs = p['faults']
        fs = '' if fs is None or str(fs).strip().lower() in ('', 'none', '[]') else str(fs)
        try:
            self.faults = FaultSchedule.parse(fs.strip('[]'), duration=self.sc.duration)
        except nc.BadInput as e:
            raise nc.BadInput(f'faults: {e}') from None
        self.fault_now = None          # the measurement fault of the current sample
        self.y_good = None             # last reading published without a fault (stale source)
        self.n_pub = {t: 0 for t in SIM_TOPICS}
        self.injected = []
        from .runner import build_plant
        self.plant, self.sensors = build_plant(self.sc)
        self.Ts_ns = self.sc.Ts_ns
        self.K = self.sc.steps
        q = C.qos_profile
        self.pubs = {
            C.CLOCK: self.create_publisher(cv.Clock, C.CLOCK, q(C.CLOCK)),
            C.MEASUREMENT: self.create_publisher(cv.PoseWithCovarianceStamped, C.MEASUREMENT, q(C.MEASUREMENT)),
            C.GROUND_TRUTH: self.create_publisher(cv.Odometry, C.GROUND_TRUTH, q(C.GROUND_TRUTH)),
            C.WAVE_WRENCH: self.create_publisher(cv.WrenchStamped, C.WAVE_WRENCH, q(C.WAVE_WRENCH)),
            C.SIM_DIAGNOSTICS: self.create_publisher(cv.DiagnosticArray, C.SIM_DIAGNOSTICS, q(C.SIM_DIAGNOSTICS)),
            C.REFERENCE: self.create_publisher(cv.PoseStamped, C.REFERENCE, q(C.REFERENCE)),
        }
        self.cmd_sub = self.create_subscription(cv.JointState, C.ELEVATOR_CMD, self._on_cmd,
                                                q(C.ELEVATOR_CMD))
        self.cmds = {}            # t_ns -> delta (lockstep)
        self.u_latest = 0.0       # latest command (realtime zero-order hold)
        self.u_latest_t = -1
        self.n_cmd_stamps = set()
        self.timeouts = 0
        self.retries = 0
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self)

    # --- helpers -----------------------------------------------------------------
    def _on_cmd(self, msg):
        try:
            t_ns, u = cv.elevator_to_delta(msg)
        except nc.BadInput as e:
            self.get_logger().warn(f'ignored elevator command: {e}')
            return
        self.cmds[t_ns] = u
        self.n_cmd_stamps.add(t_ns)
        if t_ns >= self.u_latest_t:
            self.u_latest, self.u_latest_t = u, t_ns

    def _diag(self, t_ns, level, message, values=None):
        self.pubs[C.SIM_DIAGNOSTICS].publish(
            cv.diagnostics_msg(t_ns, 'auv_dive_sim', level=level, message=message, values=values))

    def missing(self) -> list:
        """What the ready condition still waits for (empty = ready)."""
        rec = 'recorder' in self.roles
        truth = self.sc.observer == 'truth'
        need = []

        def sub(topic, n, who):
            if self.pubs[topic].get_subscription_count() < n:
                need.append(f'{who} subscribed to {topic}')

        def graph(topic, pubs, subs, who):
            if self.count_publishers(topic) < pubs or self.count_subscribers(topic) < subs:
                need.append(f'{who} on {topic}')

        if 'observer' in self.roles:
            sub(C.GROUND_TRUTH if truth else C.MEASUREMENT, 1, 'observer')
        if 'mpc' in self.roles and self.cmd_sub.get_publisher_count() < 1:
            need.append(f'mpc publishing {C.ELEVATOR_CMD}')
        n_obs = int('observer' in self.roles)
        n_mpc = int('mpc' in self.roles)
        if n_obs or n_mpc:
            graph(C.STATE_ESTIMATE, n_obs, n_mpc + rec, 'observer/mpc/recorder')
            graph(C.ELEVATOR_CMD, n_mpc, 1 + n_obs + rec, 'mpc/observer/recorder')
        if rec:
            for t in SIM_TOPICS + (C.SIM_DIAGNOSTICS, C.REFERENCE):
                sub(t, 1 + (t == C.MEASUREMENT and n_obs and not truth)
                    + (t == C.GROUND_TRUTH and n_obs and truth), 'recorder')
            for t in (C.MPC_DIAGNOSTICS, C.OBSERVER_DIAGNOSTICS):
                graph(t, 0, 1, 'recorder')
        return need

    def wait_ready(self, stop) -> bool:
        if not self.roles:
            return True
        t_end = time.monotonic() + self.ready_timeout_s
        while not stop:
            need = self.missing()
            if not need:
                t_settle = time.monotonic() + self.settle_s
                while not stop and time.monotonic() < t_settle:
                    self.ex.spin_once(timeout_sec=0.05)
                return not stop
            if time.monotonic() > t_end:
                msg = f'graph not ready after {self.ready_timeout_s:g} s: waiting for ' + '; '.join(need)
                self._diag(0, cv.ERROR, msg)
                print(f'sim_node: {msg}', file=sys.stderr, flush=True)
                return False
            self.ex.spin_once(timeout_sec=0.05)
        return False

    def _faulted_y(self, t_ns, y):
        """The reading to publish at t_ns under the fault schedule (None = dropped)."""
        from .faults import apply_measurement_fault
        f = self.faults.measurement_fault(t_ns) if self.faults else None
        if f is not self.fault_now:
            if self.fault_now is not None:
                self._diag(t_ns, cv.WARN, f'fault {self.fault_now.spec()} ended at t = {t_ns / 1e9:.3f} s',
                           {'fault': self.fault_now.kind, 'spec': self.fault_now.spec(), 'phase': 'end'})
            if f is not None:
                what = {'nan-measurement': 'NaN depth and pitch', 'drop-measurement': 'nothing (dropped)',
                        'stale-measurement': 'the last good reading (frozen sensor)',
                        'spike-measurement': 'a spike (depth + 10 m, pitch + 45 deg)'}[f.kind]
                self._diag(t_ns, cv.WARN, f'fault {f.spec()} injected at t = {t_ns / 1e9:.3f} s: '
                           f'{C.MEASUREMENT} carries {what} until t = {f.t_end:g} s',
                           {'fault': f.kind, 'spec': f.spec(), 'phase': 'begin'})
                self.injected.append(f.spec())
            self.fault_now = f
        out = apply_measurement_fault(f, y, self.y_good)
        if f is None:
            self.y_good = np.array(y, float)
        return None if out is None else np.asarray(out, float)

    def _announce_kills(self, t_prev_ns, t_ns, pause: bool):
        if not self.faults:
            return
        for f in self.faults.kills_due(t_prev_ns, t_ns):
            # The launcher watches stdout for this line and sends the SIGKILL.
            print(f'sim_node: inject {f.spec()} at t = {t_ns / 1e9:.3f} s', flush=True)
            self._diag(t_ns, cv.WARN, f'fault {f.spec()} injected at t = {t_ns / 1e9:.3f} s: the launcher '
                       f'kills the {f.kind[5:]} node and restarts it {f.dur:g} s (wall) later',
                       {'fault': f.kind, 'spec': f.spec(), 'phase': 'begin'})
            self.injected.append(f.spec())
            t_end = time.monotonic() + (self.kill_pause_s if pause else 0.0)
            while time.monotonic() < t_end:
                self.ex.spin_once(timeout_sec=0.02)

    def _publish_sample(self, t_ns, x, y):
        """/clock, y(k) (unless the fault schedule drops it) and x(k); the y message or None."""
        self.pubs[C.CLOCK].publish(cv.clock_msg(t_ns))
        self.n_pub[C.CLOCK] += 1
        y = self._faulted_y(t_ns, y)
        y_msg = None
        if y is not None:
            y_msg = cv.measurement_msg(t_ns, y, self.sensors.covariance)
            self.pubs[C.MEASUREMENT].publish(y_msg)
            self.n_pub[C.MEASUREMENT] += 1
        self.pubs[C.GROUND_TRUTH].publish(cv.odometry_msg(t_ns, x))
        self.n_pub[C.GROUND_TRUTH] += 1
        return y_msg

    def _publish_wave(self, t_ns):
        w = self.plant.last_wave
        self.pubs[C.WAVE_WRENCH].publish(cv.wave_wrench_msg(t_ns, float(w[0]), float(w[1])))
        self.n_pub[C.WAVE_WRENCH] += 1

    # --- the loops ---------------------------------------------------------------
    def run(self, stop) -> int:
        if not self.wait_ready(stop):
            return 0 if stop else 1
        # The scenario's setpoint, latched (the runner records it at t = 0 too).
        self.pubs[C.REFERENCE].publish(
            cv.reference_msg(0, float(self.sc.z_ref), float(np.deg2rad(self.sc.theta_ref_deg))))
        self._diag(0, cv.OK, 'ready', {'mode': self.mode, 'steps': self.K, 'Ts': self.sc.Ts})
        t0 = time.monotonic()
        if self.mode == 'lockstep':
            done, extra = self._lockstep(stop)
        else:
            done, extra = self._realtime(stop)
        wall = time.monotonic() - t0
        expect = {f'expect:{t}': self.n_pub[t] for t in SIM_TOPICS}
        if self.mode == 'lockstep':
            n_loop = len([t for t in self.n_cmd_stamps if t < done * self.Ts_ns])
            expect.update({f'expect:{t}': n_loop for t in LOOP_TOPICS})
            if self.sc.observer not in ('truth',) and load_model_for(self.sc) is not None:
                # the observer's load topics (issue 14), one per answered sample
                expect.update({f'expect:{t}': n_loop for t in (C.WAVE_ESTIMATE, C.DISTURBANCE_STATE)})
        values = {'complete': done == self.K, 'steps': done, 'timeouts': self.timeouts,
                  'retries': self.retries, 'wall_s': wall,
                  'steps_per_s': done / wall if wall > 0 else 0.0,
                  'faults_injected': ','.join(self.injected), **extra, **expect}
        level = cv.OK if (done == self.K and not self.timeouts) else cv.WARN
        self._diag(done * self.Ts_ns, level, 'complete' if done == self.K else 'stopped', values)
        print(f"sim_node: {values['steps']} steps in {wall:.2f} s "
              f"({values['steps_per_s']:.0f} steps/s), {self.timeouts} timeouts", file=sys.stderr, flush=True)
        # Reliable delivery of the last messages before the participant goes away
        # (one 5 s budget in all: a killed node's reader may still be matched).
        t_end = time.monotonic() + 5.0
        for pub in self.pubs.values():
            pub.wait_for_all_acked(Duration(seconds=max(0.0, t_end - time.monotonic())))
        return 0

    def _lockstep(self, stop):
        u_held = 0.0
        k = 0
        while k < self.K and not stop:
            t_ns = k * self.Ts_ns
            self._announce_kills((k - 1) * self.Ts_ns if k else -1, t_ns, pause=True)
            x = self.plant.x
            y = self.sensors.measure(x)
            y_msg = self._publish_sample(t_ns, x, y)
            now = time.monotonic()
            t_retry, t_give_up = now + self.retry_s, now + self.cmd_timeout_s
            # a dropped y(k) gets no answer: apply the held command at once
            while y_msg is not None and t_ns not in self.cmds and not stop:
                self.ex.spin_once(timeout_sec=0.05)
                now = time.monotonic()
                if now > t_give_up:
                    self.timeouts += 1
                    self._diag(t_ns, cv.WARN, f'no command for t = {t_ns / 1e9:.3f} s within '
                               f'{self.cmd_timeout_s:g} s: holding {u_held!r} rad',
                               {'k': k, 'held': u_held, 'fault': 'cmd_timeout'})
                    break
                if now > t_retry:
                    self.retries += 1
                    # 'held' first: a restarting MPC takes u(k-1) from it
                    self._diag(t_ns, cv.WARN, f'no command for t = {t_ns / 1e9:.3f} s after '
                               f'{now - t_give_up + self.cmd_timeout_s:.2f} s: y(k) sent again, holding '
                               f'{u_held!r} rad meanwhile', {'k': k, 'held': u_held, 'fault': 'cmd_retry'})
                    self.pubs[C.MEASUREMENT].publish(y_msg)
                    t_retry = now + self.retry_s
            if stop:
                break
            u = self.cmds.pop(t_ns, u_held)
            self.plant.step(u)
            self._publish_wave(t_ns)
            u_held = u
            for t in [t for t in self.cmds if t < t_ns]:  # late copies of old commands
                del self.cmds[t]
            k += 1
        return k, {}

    def _realtime(self, stop):
        Ts = self.sc.Ts
        late = []
        t0 = time.monotonic()
        k = 0
        x = self.plant.x
        self._announce_kills(-1, 0, pause=False)
        self._publish_sample(0, x, self.sensors.measure(x))
        while k < self.K and not stop:
            due = t0 + (k + 1) * Ts
            while not stop:
                rem = due - time.monotonic()
                if rem <= 0:
                    break
                self.ex.spin_once(timeout_sec=rem)
            if stop:
                break
            late.append(time.monotonic() - due)
            self.plant.step(self.u_latest)   # zero-order hold of the latest command
            self._publish_wave(k * self.Ts_ns)
            k += 1
            if k < self.K:
                x = self.plant.x
                self._announce_kills((k - 1) * self.Ts_ns, k * self.Ts_ns, pause=False)
                self._publish_sample(k * self.Ts_ns, x, self.sensors.measure(x))
        lat = np.array(late) * 1e3 if late else np.zeros(1)
        return k, {'late_ms_median': float(np.median(lat)), 'late_ms_p99': float(np.percentile(lat, 99)),
                   'late_ms_max': float(lat.max()),
                   'commands_received': len(self.n_cmd_stamps)}

    def close(self):
        self.ex.shutdown(timeout_sec=0)


def main(args=None) -> int:
    return nc.node_main('sim_node', lambda argv, stop: SimNode(argv), args)


if __name__ == '__main__':
    sys.exit(main())
