"""live_bridge: every SPEC s4 topic served over the Foxglove WebSocket protocol while the graph runs.

``ros2 run auv_dive_sim live_bridge [--ros-args -p port:=8765 -p host:=127.0.0.1
-p use_sim_time:=true]``; ``auv-dive launch --live [PORT]`` starts it with the graph.
Then in Foxglove: Open connection, ws://localhost:8765, and the layout
docs/foxglove_layout.json (docs/live.md).

Raw (``raw=True``) subscriptions with each topic's contract QoS hand over the CDR bytes
the nodes published; they go to the clients untouched (channel message encoding 'cdr',
schema 'ros2msg' = the definition the bags carry, ``live.core.channel_table``).  Log
time = the run's clock (``live.core.LogClock``): under ``use_sim_time`` the latest
/clock (a lockstep run's sample instants, as the recorder logs them), else the system
clock; each /clock is also broadcast as the server time.  A sample's message can be taken
before that sample's /clock (seen once in a CI run: an estimate 10 ms ahead of the latest
/clock); it is logged at its own stamp when that is at most ``live.core.STAMP_LEAD_NS``
ahead (``LogClock.message_ns``).  A byte-identical copy (a lockstep retransmission) is not served twice.  Messages are taken as the recorder takes
them (``node.RawTaker``); the WebSocket side runs in the SDK's own threads and queues
per client, so a slow, vanished or absent client never holds the node up, and the node
never holds the graph up (it only reads).

One channel more than the topics: /auv/live/limits (JSON), the scenario's elevator
limits (from the params file; Scenario defaults without one), at t = 0 and every second
of the run's clock, for the layout's elevator plot.

Parameters: ``port`` (default 8765, 1..65535), ``host`` (default 127.0.0.1: this
machine only; 0.0.0.0 to serve the network).  The graph's params file is accepted (its
scenario values are not used).  Exit 0 on SIGINT / SIGTERM; 2 with one line for a bad
parameter or a port in use.
"""
from __future__ import annotations

import sys
import time

from auv_dive_msgs_py.runtime import node as nc
from auv_dive_msgs_py.runtime.ros_env import ensure_ros_env

ensure_ros_env()

from rclpy.node import Node  # noqa: E402

from auv_dive_msgs_py.interface import contract as C  # noqa: E402
from auv_dive_msgs_py.serial import fastcdr as fc  # noqa: E402

from ..live.core import (DEFAULT_HOST, DEFAULT_PORT, LIMITS_SCHEMA, LIMITS_TOPIC, Every, LogClock,  # noqa: E402
                         Retransmissions, channel_table, check_host, check_port, limits_message)

NODE_PARAMS = {'port': DEFAULT_PORT, 'host': DEFAULT_HOST}


class LiveBridgeNode(Node):
    def __init__(self, argv=None):
        super().__init__('live_bridge', automatically_declare_parameters_from_overrides=False)
        p = nc.declare_params(self, NODE_PARAMS)
        port = check_port(p['port'])
        host = check_host(p['host'])
        self.clock = LogClock(bool(self.get_parameter('use_sim_time').value))
        self.fresh = Retransmissions(C.TOPICS).fresh
        from ..live.server import LiveServer
        self.server = LiveServer(channel_table(), host, port, name='auv-dive live_bridge')
        # the elevator limits of the scenario in the params file (the graph's: launch passes it)
        self.server.add_json_channel(LIMITS_TOPIC, LIMITS_SCHEMA)
        self.limits = limits_message(nc.as_float('delta_max_deg', p['delta_max_deg']),
                                     nc.as_float('rate_max_deg_s', p['rate_max_deg_s']))
        self.limits_due = Every().due
        self.subs = []
        for name, spec in C.TOPICS.items():
            cb = self._cb(name)
            self.subs.append((self.create_subscription(C.type_class(spec.type), name, cb,
                                                       C.qos_profile(spec.qos), raw=True), cb))
        print(f'live_bridge: serving {len(self.subs)} topics on {self.server.url} '
              f'({"sim" if self.clock.sim_time else "system"} time)', file=sys.stderr, flush=True)

    def _cb(self, topic):
        server, clock, fresh = self.server, self.clock, self.fresh
        if topic == C.CLOCK:
            limits, limits_due = self.limits, self.limits_due

            def on_clock(data, info=None):
                if not fresh(topic, data):
                    return
                try:
                    t = fc.clock_from_cdr(data)
                except nc.BadInput:
                    return   # not ours to judge: the recorder reports malformed messages
                clock.on_clock(t)
                now = clock.now_ns()
                server.log(topic, data, now)
                server.time(now)
                if limits_due(now):
                    server.log(LIMITS_TOPIC, limits, now)
            return on_clock

        cls = C.type_class(C.TOPICS[topic].type) if topic in C.STAMPED_TOPICS else None

        def on_msg(data, info=None):
            if fresh(topic, data):
                stamp = None
                if cls is not None and clock.sim_time:     # the stamp only matters under sim time
                    try:
                        stamp = fc.stamp_from_cdr(data, cls)
                    except nc.BadInput:
                        pass   # not ours to judge: the recorder reports malformed messages
                server.log(topic, data, clock.message_ns(stamp))
        return on_msg

    def run(self, stop) -> int:
        self.ex = ex = nc.make_executor(self, 'live_bridge', message_info=True)
        try:
            self.taker = nc.RawTaker(self, self.subs)
        except (ImportError, AttributeError, TypeError, RuntimeError) as e:
            print(f'live_bridge: taking messages through the executor ({type(e).__name__}: {e})',
                  file=sys.stderr, flush=True)
            self.taker = None
        spin = ex.spin_once if self.taker is None else self.taker.spin_once
        t_exec = 0.0
        while not stop:
            spin(0.05)
            if self.taker is not None and time.monotonic() > t_exec:
                t_exec = time.monotonic() + 0.5   # parameter services, the sim-time clock
                ex.spin_once(timeout_sec=0)
        n = sum(self.server.sent.values())
        print(f'live_bridge: served {n} messages', file=sys.stderr, flush=True)
        return 0

    def close(self):
        if getattr(self, 'taker', None) is not None:
            self.taker.close()
            self.taker = None
        if getattr(self, 'server', None) is not None:
            self.server.stop()
            self.server = None


def main(args=None) -> int:
    return nc.node_main('live_bridge', lambda argv, stop: LiveBridgeNode(argv), args)


if __name__ == '__main__':
    sys.exit(main())
