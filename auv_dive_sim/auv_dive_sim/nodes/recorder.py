"""recorder: every SPEC s4 topic into a rosbag2 MCAP bag (SPEC s5), without deserialising.

Raw (``raw=True``) subscriptions with each topic's contract QoS hand over the
CDR bytes, written by ``BagWriter``.  log_time = receive time on this node's
clock: under ``use_sim_time`` that is the latest /clock this node received
(so /clock(t_k) is logged at t_k), else the system clock.  publish_time =
the DDS source timestamp rclpy reports in the MessageInfo (send time), else
the log time.  The recorder always takes the MessageInfo, never through the
EventsExecutor (it lost samples in a loaded run, issue 16): the topics are taken
by a ``node.gidtake.GidTaker`` (the SingleThreadedExecutor's order without its Python
overhead), the executor serves the rest; in real time the source timestamps
matter (the deadline misses are read from them).

A message byte-identical to the previous one on the same topic is a lockstep
retransmission (see sim_node) and is not written twice.

Stopping, whichever comes first:
* SIGINT / SIGTERM: the bag is closed (metadata.yaml, MCAP summary) and the
  node exits 0;
* ``stop_on_complete`` (default true): after the sim's 'complete' status,
  once every topic named 'expect:<topic>' in it has at least that many
  messages, or ``complete_grace_s`` wall seconds later (missing counts are
  then reported on stderr).

Exit status: 0 for a whole recording; 1 when it missed the start of the run
(the first ground truth is stamped after t = 0: started after the sim, which
was not told to wait for it, ``-p wait_for:=observer,mpc,recorder``), said in
one line with the first sample's time, or when after the sim's 'complete'
status some topic holds fewer messages than the sim counted (one line
``recorder: run complete but messages missing: TOPIC have/want, ...``; the
bag is closed and kept); 2 when a foreign participant (a second
sim or a bag player: more than one publisher on a topic only the sim
publishes, polled every 0.5 s) was in the ROS domain during the recording:
the bag mixes two runs (issue 12 items 1, 4).

Integrity: an unwritable bag location, a bag directory in use, or less free
space than ``min_free_mb`` (default -1 = auto: max(8 MB, 0.5 MB per minute of
the scenario's duration, ~10x the measured 51 kB/s)) is an error at start
(exit 2, one line).  A write that fails during the run (disk full) stops the
recorder with one line on stderr and exit 1 (``recorder: disk full: ...;
recording stopped after N messages; kept the partial bag ...``), after
closing what can be closed and re-indexing what was written
(``partial_bag``); it is never silent.  SIGKILL leaves every complete chunk
readable (see ``auv_dive_msgs_py.bag``; ``auv-dive launch`` re-indexes it).
The scenario is stored in the bag (metadata record ``auv_dive_scenario``) so
``auv-dive report`` knows what ran: the scenario the sim announces on
``contract.SCENARIO_TOPIC`` (latched), not this node's own parameters; when they
differ the recorder says so on stderr and in the record ('recorder_differs').
A bag closed before any announcement carries the recorder's own parameters,
marked so ('source', see ``announce``).

Foreign messages (issue 25 item 1): each message is taken with its publisher's
GID (``auv_dive_msgs_py.runtime.gidtake``) and classified by ``auv_dive_msgs_py.interface.provenance``: only
the contract's publishing node ('sim', 'observer', 'mpc') counts for the run.
A foreign message is never counted towards the sim's expected counts (it can
neither fill a quota nor stop the recording early), never enters the
retransmission check, and is written under ``/foreign<topic>`` (kept for
inspection, out of every topic the analysis reads); the counts go into the
metadata record ``auv_dive_foreign`` at close and one stderr line.  Foreign
traffic alone does not change the exit status.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import replace

from auv_dive_msgs_py.runtime import node as nc
from auv_dive_msgs_py.runtime.ros_env import ensure_ros_env

ensure_ros_env()

from rclpy.node import Node  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from auv_dive_msgs_py.interface import contract as C  # noqa: E402
from auv_dive_msgs_py.interface import convert as cv  # noqa: E402
from auv_dive_msgs_py.serial import fastcdr as fc  # noqa: E402

from auv_dive_msgs_py.runtime.gidtake import GidTaker  # noqa: E402
from auv_dive_msgs_py.interface.provenance import FOREIGN, PENDING, PROVENANCE_SETTLE_S, Pending, Provenance  # noqa: E402

from . import announce as A  # noqa: E402
from .quota import Quota  # noqa: E402
from .sim_session import OWNED_TOPICS, foreign_line  # noqa: E402

NODE_PARAMS = {'bag': 'none', 'stop_on_complete': True, 'complete_grace_s': 10.0, 'min_free_mb': -1.0}
from auv_dive_msgs_py.interface.contract import SCENARIO_RECORD  # noqa: E402
#: Reader queue depth per topic (50 s of a 100 Hz topic).
RECORDER_DEPTH = 5000
#: The topics the sim's 'expect:' counts cover (one message per stamp), by their message class.
STAMPED = {t: C.type_class(C.TOPICS[t].type) for t in C.STAMPED_TOPICS}


class RecorderNode(Node):
    def __init__(self, argv=None):
        super().__init__('recorder', automatically_declare_parameters_from_overrides=False)
        self.sc, self.mode, p = nc.setup_params(self, NODE_PARAMS)
        # The recorder always spins the SingleThreadedExecutor (callbacks with MessageInfo):
        # on the EventsExecutor a lockstep fault run under load lost 8 consecutive samples of
        # every topic (t = 15.63-15.70 s, reliable QoS, history 5000), and the recorder,
        # unlike the observer and MPC, has no retransmission to recover them.
        self.message_info = True
        bag = '' if p['bag'] is None else str(p['bag'])
        if bag.strip().lower() in ('', 'none'):
            raise nc.BadInput('bag: give the bag directory (-p bag:=DIR)')
        self.stop_on_complete = nc.as_bool('stop_on_complete', p['stop_on_complete'])
        self.grace_s = nc.as_float('complete_grace_s', p['complete_grace_s'], positive=True)
        min_free = nc.as_float('min_free_mb', p['min_free_mb'])
        if min_free < 0:
            min_free = max(8.0, 0.5 * self.sc.duration / 60.0)
        self.sim_time = bool(self.get_parameter('use_sim_time').value)
        self.write_error = None
        self.incomplete = None   # the line naming what the sim sent and this bag lacks
        from auv_dive_msgs_py.bag import BagWriter
        # Messages are canonicalised here (before the retransmission check), so the
        # writer need not do it again.  BadInput for an unwritable / occupied location.
        self.writer = BagWriter(bag, canonicalize=False, fault_site='recorder')
        try:
            check_free_space(bag, min_free)
        except nc.BadInput:
            import shutil
            self.writer.close()
            shutil.rmtree(bag, ignore_errors=True)   # nothing recorded: leave nothing behind
            raise
        self.scenario_recorded = False   # the record is written once: the sim's, or ours at close
        self.last = {}
        self.types = {t: spec.type for t, spec in C.TOPICS.items()}
        self.counts = {t: 0 for t in C.TOPICS}
        self.quota = Quota()   # distinct stamps of the run's own messages: what the sim's counts mean
        self.sim_ns = 0
        self.expect = None
        self.complete_at = None
        self.first_sample_ns = None   # stamp of the first ground truth recorded (did we miss the start?)
        self.foreign = None           # a line naming a foreign participant seen on the sim's topics
        # a new publisher's first message may come before the graph lists it: wait up to
        # PROVENANCE_SETTLE_S for discovery (once per publisher) rather than call it foreign
        self.prov = Provenance(lambda t: [(e.node_name, bytes(e.endpoint_gid))
                                          for e in self.get_publishers_info_by_topic(t)],
                               settle_s=PROVENANCE_SETTLE_S)
        # still unlisted after that: held (with its receive time) until the graph lists it, then
        # recorded as its publisher's (a loaded machine listed a restarted MPC after > 0.25 s)
        self.pending = Pending(self.prov)
        # Taken with their publisher GIDs, outside the executor (which serves the rest).
        self.taker = GidTaker(self)
        if not self.taker.gids:
            print(f'recorder: publisher GIDs unavailable ({self.taker.why_no_gids}): foreign messages '
                  'cannot be told from the run\'s own', file=sys.stderr, flush=True)
        self.taker.subscribe(C.type_class(C.SCENARIO_TYPE), C.SCENARIO_TOPIC, C.qos_profile(C.SCENARIO_QOS),
                             self._on_scenario)
        for name, spec in C.TOPICS.items():
            self.writer.add_topic(name, spec.type, spec.qos)
            # The contract QoS with a deep reader queue: DDS acknowledges a sample
            # once it is in the reader history, so while Python writes a chunk
            # the writers' keep_last 10 histories are never overrun (with depth
            # 10 here, 3 % of a 200-step lockstep run was lost in a stall).
            qos = replace(spec.qos, depth=max(spec.qos.depth, RECORDER_DEPTH))
            self.taker.subscribe(C.type_class(spec.type), name, C.qos_profile(qos), self._cb(name))

    def _cb(self, topic):
        def on_msg(data, info):
            self._record(topic, data, info)
        return on_msg

    def _on_scenario(self, data, info):
        """The sim's announced scenario: recorded (once), and compared with this node's parameters."""
        if self.writer.closed or self.scenario_recorded:
            return
        if self.prov.classify(C.SCENARIO_TOPIC, info.get('publisher_gid')) == FOREIGN:
            return
        try:
            sim_sc = A.parse_announcement(deserialize_message(data, C.type_class(C.SCENARIO_TYPE)).data)
        except nc.BadInput as e:
            print(f'recorder: ignored the scenario announcement: {e}', file=sys.stderr, flush=True)
            return
        differs = A.differences(self.sc, sim_sc)
        self._write_scenario(A.scenario_record(sim_sc, A.SOURCE_SIM, differs))
        line = A.differs_line(differs)
        if line:
            print(line, file=sys.stderr, flush=True)

    def _write_scenario(self, record: dict) -> None:
        try:
            self.writer.add_metadata(SCENARIO_RECORD, record)
        except OSError as e:   # disk full, file system gone: stop, loudly
            self.write_error = f'{e.strerror or e} writing {self.writer.mcap_path}'
            return
        self.scenario_recorded = True

    def _record(self, topic, data, info):
        if self.writer.closed or self.write_error is not None:   # after a failed write nothing more is written
            return
        recv = self.sim_ns if self.sim_time else self.get_clock().now().nanoseconds
        gid = info.get('publisher_gid')
        verdict = self.prov.classify(topic, gid, defer=True)
        if verdict == PENDING:
            self.pending.add(topic, gid, (data, info, recv))
        elif verdict == FOREIGN:
            self._record_foreign(topic, data, info, recv)
        else:
            self._record_own(topic, data, info, recv)

    def _decide_pending(self, final: bool = False) -> None:
        """The held messages whose publisher the graph lists now (all of them when ``final``)."""
        for verdict, topic, (data, info, recv) in self.pending.retry(final=final):
            if self.write_error is not None:
                return
            if verdict == FOREIGN:
                self._record_foreign(topic, data, info, recv)
            else:
                self._record_own(topic, data, info, recv)

    def _record_own(self, topic, data, info, recv):
        if topic == C.CLOCK and self.sim_time:
            try:
                t_clock = fc.clock_from_cdr(data)
            except nc.BadInput as e:
                print(f'recorder: dropped a malformed message on {topic}: {e}', file=sys.stderr)
                return
            self.sim_ns = max(self.sim_ns, t_clock)
            recv = max(recv, t_clock)   # a clock message is received at its own time
        try:
            # rclpy leaves CDR padding uninitialised: compare and store canonical bytes,
            # so a retransmitted sample is recognised as the copy it is.  What the
            # graph's nodes send (fastcdr) is canonical already: then a few slice compares.
            data = fc.canonical(self.types[topic], data)
        except nc.BadInput as e:
            print(f'recorder: dropped a malformed message on {topic}: {e}', file=sys.stderr)
            return
        if self.last.get(topic) == data:
            return  # lockstep retransmission
        self.last[topic] = data
        src = info.get('source_timestamp') if isinstance(info, dict) else None
        try:
            self.writer.write(topic, data, recv, src if src else recv)
        except OSError as e:   # disk full, file system gone: stop, loudly
            from auv_dive_msgs_py.bag.diskfull import is_disk_full
            how = 'disk full' if is_disk_full(e) else 'write failed'
            self.write_error = f'{how}: {e.strerror or e} writing {self.writer.mcap_path}'
            return
        self.counts[topic] += 1
        if topic in STAMPED:
            try:
                stamp = fc.clock_from_cdr(data) if topic == C.CLOCK else fc.stamp_from_cdr(data, STAMPED[topic])
            except nc.BadInput:
                stamp = None
            self.quota.add(topic, stamp)
        if topic == C.GROUND_TRUTH and self.first_sample_ns is None:
            self.first_sample_ns = cv.header_ns(deserialize_message(data, cv.Odometry))
        if topic == C.SIM_DIAGNOSTICS and self.stop_on_complete:
            d = cv.diagnostics_to_dict(deserialize_message(data, cv.DiagnosticArray))
            if d['message'] in ('complete', 'stopped'):
                self.expect = {k[len('expect:'):]: int(v) for k, v in d['values'].items()
                               if k.startswith('expect:')}
                self.complete_at = time.monotonic()

    def _record_foreign(self, topic, data, info, recv):
        """A foreign message: kept under /foreign<topic>, counted apart (Provenance), nothing else."""
        src = info.get('source_timestamp')
        name = C.FOREIGN_PREFIX + topic
        try:
            self.writer.add_topic(name, self.types[topic], C.TOPICS[topic].qos)
            self.writer.write(name, data, recv, src if src else recv)
        except nc.BadInput:
            pass   # malformed as well: counted as foreign, not kept
        except OSError as e:
            self.write_error = f'{e.strerror or e} writing {self.writer.mcap_path}'

    def shortfall(self) -> dict:
        return self.quota.shortfall(self.expect)

    def run(self, stop) -> int:
        self.ex = ex = nc.make_executor(self, 'recorder', message_info=self.message_info)
        # The topics are taken by the GidTaker (the executor's order, without its Python
        # overhead, issue 16; with publisher GIDs, issue 25); the executor serves the rest
        # (parameter services, the sim-time clock) every 0.5 s.
        spin = self.taker.spin_once
        t_graph = 0.0
        while not stop and self.write_error is None:
            spin(0.05)
            if len(self.pending):
                self._decide_pending()
            if time.monotonic() > t_graph:
                t_graph = time.monotonic() + 0.5
                ex.spin_once(timeout_sec=0)
                if self.foreign is None:   # a second sim or player?
                    self.foreign = foreign_line({t: self.count_publishers(t) for t in OWNED_TOPICS},
                                                'the bag mixes two runs')
            if self.complete_at is not None:
                short = self.shortfall()
                if not short:
                    break
                if time.monotonic() - self.complete_at > self.grace_s:
                    self.incomplete = 'recorder: run complete but messages missing: ' + ', '.join(
                        f'{t} {have}/{want}' for t, (have, want) in short.items())
                    break
        self.close()
        if self.write_error is not None:
            from ..partial_bag import keep_partial_bag
            kept = keep_partial_bag(self.writer.bag_dir)
            print(f'recorder: {self.write_error}; recording stopped after {sum(self.counts.values())} '
                  f'messages; {kept}', file=sys.stderr, flush=True)
            return 1
        n = sum(self.counts.values())
        print(f'recorder: {n} messages in {self.writer.bag_dir}', file=sys.stderr, flush=True)
        foreign = self.prov.line('recorder')
        if foreign:
            print(foreign, file=sys.stderr, flush=True)
        if self.foreign:
            print(f'recorder: {self.foreign}', file=sys.stderr, flush=True)
            return 2
        if self.incomplete:
            print(self.incomplete, file=sys.stderr, flush=True)
            return 1
        missed = missed_start(self.first_sample_ns, n)
        if missed:
            print(missed, file=sys.stderr, flush=True)
            return 1
        return 0

    def close(self):
        if not self.writer.closed:
            if len(self.pending) and self.write_error is None:
                self._decide_pending(final=True)
            if not self.scenario_recorded:   # no announcement came: our own parameters, marked so
                self._write_scenario(A.scenario_record(self.sc, A.SOURCE_RECORDER))
            if self.prov.summary():
                try:
                    self.writer.add_metadata(C.FOREIGN_RECORD, {'foreign_messages': json.dumps(self.prov.summary())})
                except OSError as e:
                    self.write_error = self.write_error or f'{e.strerror or e} writing {self.writer.mcap_path}'
        try:
            self.writer.close()
        except OSError as e:
            from auv_dive_msgs_py.bag.diskfull import is_disk_full
            how = 'disk full' if is_disk_full(e) else 'write failed'
            self.write_error = self.write_error or f'{how}: {e.strerror or e} closing {self.writer.bag_dir}'
        if getattr(self, 'taker', None) is not None:
            self.taker.close()
            self.taker = None


def check_free_space(bag: str, min_free_mb: float) -> None:
    """BadInput unless the file system that will hold ``bag`` has min_free_mb MB free."""
    import os
    import shutil

    d = os.path.abspath(bag)
    while d and not os.path.exists(d):
        d = os.path.dirname(d)
    try:
        free = shutil.disk_usage(d).free / 1e6
    except OSError as e:
        raise nc.BadInput(f'bag {bag!r}: cannot check free space: {e.strerror or e}') from None
    if free < min_free_mb:
        raise nc.BadInput(f'bag {bag!r}: only {free:.1f} MB free, need {min_free_mb:g} MB (min_free_mb)')


def missed_start(first_sample_ns, n_messages: int) -> str | None:
    """The line for a recording that missed the start of its run, or None.

    The first ground-truth sample is not t = 0; or messages of a run were recorded but
    no sample at all (the recorder joined as the run ended: a bag with a status or two
    is not a recording of the run).  Nothing recorded at all is a whole, empty bag."""
    how = '(start the recorder before the sim, or give the sim -p wait_for:=observer,mpc,recorder)'
    if first_sample_ns is None:
        if n_messages > 0:
            return (f'recorder: missed the start of the run: {n_messages} messages but no sample '
                    f'({C.GROUND_TRUTH}) in the bag {how}')
        return None
    if first_sample_ns > 0:
        return (f'recorder: missed the start of the run: the first sample in the bag is t = '
                f'{first_sample_ns / 1e9:.3f} s, not 0 {how}')
    return None


def main(args=None) -> int:
    return nc.node_main('recorder', lambda argv, stop: RecorderNode(argv), args)


if __name__ == '__main__':
    sys.exit(main())
