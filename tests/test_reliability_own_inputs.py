"""Issue 25, the last item: the observer and the MPC hear the run's own publishers only.

Next to the item-3 tests of ``test_reliability_foreign.py`` (split off: the 500-line module
limit): ``runtime.owninputs.OwnInputs`` with a fake taker, the sessions' ``on_foreign`` and the
provenance wait, in milliseconds; a graph test (slow) with a foreign *plausible* estimate.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from conftest import isolated_env
from test_reliability_foreign import _assert_every_stamp_once, _bag_counts, _launch_beside_intruder


# --- the observer and the MPC hear the run's own publishers only (issue 25, the last item) ------
class _FakeTaker:
    """GidTaker's interface without rclpy: ``queue`` holds (topic, data, gid) to deliver."""
    gids = True

    def __init__(self):
        self.cbs, self.queue, self.timeouts, self.closed = {}, [], [], False

    def subscribe(self, msg_type, topic, qos, cb):
        self.cbs[topic] = cb
        return topic

    def spin_once(self, timeout_sec):
        self.timeouts.append(timeout_sec)
        q, self.queue = self.queue, []
        for topic, data, gid in q:
            self.cbs[topic](data, {"publisher_gid": gid})
        return len(q)

    def close(self):
        self.closed = True


def test_own_inputs_deliver_own_hold_unlisted_and_never_pass_foreign():
    """OwnInputs (the observer's and MPC's inputs): the observer's estimates reach the callback, an
    intruder's never (counted through on_foreign), an unlisted GID is held and delivered in order once
    listed, a topic with no publisher of the contract's name is the run's; a known GID is no graph query."""
    from auv_dive_msgs_py.interface import contract as C
    from auv_dive_msgs_py.interface.provenance import Pending, Provenance
    from auv_dive_msgs_py.runtime.owninputs import RETRY_S, OwnInputs

    E, M = C.STATE_ESTIMATE, C.MEASUREMENT
    graph = {E: [("observer", b"O" * 16), ("intruder", b"X" * 16)], M: [("probe", b"P" * 16)]}
    looks = []

    def lookup(topic):
        looks.append(topic)
        return list(graph.get(topic, []))
    now = [0.0]
    prov = Provenance(lookup, settle_s=0.0)
    taker, got, foreign = _FakeTaker(), [], []
    inp = OwnInputs(None, "mpc_node", foreign.append, taker=taker, pending=Pending(prov, clock=lambda: now[0]))
    inp.subscribe(None, E, None, lambda d: got.append(("est", d)))
    inp.subscribe(None, M, None, lambda d: got.append(("y", d)))
    taker.queue = [(E, b"hostile", b"X" * 16), (E, b"e0", b"O" * 16), (E, b"hostile", b"X" * 16)]
    assert inp.spin_once(0.05) == 3
    assert got == [("est", b"e0")] and foreign == [E, E]
    n = len(looks)
    taker.queue = [(E, b"e1", b"O" * 16), (E, b"hostile", b"X" * 16)]
    inp.spin_once(0.05)
    assert got[-1] == ("est", b"e1") and foreign == [E] * 3 and len(looks) == n   # cached: no graph query
    # a restarted observer, not listed yet: held (short waits), delivered in order once listed
    taker.queue = [(E, b"r0", b"R" * 16), (E, b"r1", b"R" * 16)]
    inp.spin_once(0.05)
    assert got[-1] == ("est", b"e1") and len(inp.pending) == 2
    inp.spin_once(0.05)
    assert taker.timeouts[-1] == RETRY_S
    graph[E].append(("observer", b"R" * 16))
    inp.spin_once(0.05)
    assert got[-2:] == [("est", b"r0"), ("est", b"r1")] and len(inp.pending) == 0
    # no publisher named 'sim' on the measurement topic: a test tool's measurements are the run's
    taker.queue = [(M, b"y0", b"P" * 16)]
    inp.spin_once(0.05)
    assert got[-1] == ("y", b"y0")
    # held and never listed: foreign at close, and the stderr line names the intruder
    taker.queue = [(E, b"late", b"L" * 16)]
    inp.spin_once(0.05)
    inp.close()
    assert taker.closed and foreign == [E] * 4 and ("est", b"late") not in got
    assert "mpc_node: foreign messages ignored" in inp.line() and f"{E} 4" in inp.line() and "intruder" in inp.line()


def test_provenance_waits_once_per_unlisted_publisher_when_deferred():
    """An intruder the graph names late must not stall a node settle_s per message: the wait is once per
    GID, later messages of that GID are PENDING after one look."""
    from auv_dive_msgs_py.interface.provenance import PENDING, Provenance

    slept = []
    p = Provenance(lambda t: [], owners={"/auv/state_estimate": "observer"}, settle_s=0.02, poll_s=0.005,
                   sleep=slept.append)
    assert p.classify("/auv/state_estimate", b"X", defer=True) == PENDING and len(slept) == 4
    for _ in range(5):
        assert p.classify("/auv/state_estimate", b"X", defer=True) == PENDING
    assert len(slept) == 4 and p.summary() == {}


def test_sessions_foreign_messages_change_no_answer():
    """MpcSession / ObserverSession.on_foreign between every input: the same commands and estimates as
    sessions that never heard them; counted in the status values ('foreign_messages'), said once."""
    from auv_dive_mpc import make_controller
    from auv_dive_mpc.session import Command, MpcSession
    from auv_dive_msgs_py.interface.contract import ELEVATOR_CMD, MEASUREMENT, STATE_ESTIMATE
    from auv_dive_msgs_py.vehicle.model import get_model
    from auv_dive_observer import make_observer
    from auv_dive_observer.session import Estimate, ObserverSession

    model = get_model("paper", 0.01)

    def run(foreign):
        mpc = MpcSession(make_controller("mpc-nmol", model, tuning="default"), [5.0, 0.0], 10_000_000)
        obs = ObserverSession(make_observer("nroo", model, method="paper"), model, 10_000_000)
        cmds, ests, mdiag, odiag = [], [], [], []
        x, u = np.array([0.0, 0.0, 0.5, 0.0]), 0.0
        for k in range(60):
            t = k * 10_000_000
            if foreign:
                obs.on_foreign(MEASUREMENT)
                obs.on_foreign(ELEVATOR_CMD)
            out = obs.on_measurement(t, model.C @ x, now=0.0)
            est = [o for o in out if isinstance(o, Estimate)][0]
            odiag += [o for o in out if not isinstance(o, Estimate)]
            ests.append(est.xhat.tolist())
            if foreign:
                mpc.on_foreign(STATE_ESTIMATE)
            out = mpc.on_estimate(t, est.xhat, False)
            u = [o for o in out if isinstance(o, Command)][0].delta
            mdiag += [o for o in out if not isinstance(o, Command)]
            cmds.append(u)
            obs.on_command(t, u)
            x = model.step(x, u)
        return cmds, ests, mdiag, odiag

    c0, e0, _, _ = run(False)
    c1, e1, md, od = run(True)
    assert c1 == c0 and e1 == e0                  # bit for bit
    assert md[-1].values["foreign_messages"] == 60 and od[-1].values["foreign_messages"] == 120
    assert [d.values.get("fault") for d in md].count("foreign_message") == 1   # the 1st (the 101st: none yet)
    assert sum("foreign_message" in d.values.get("fault", "") for d in od) == 2   # the 1st and the 101st


def _commands(bag):
    """{stamp: delta} of the run's own commands in a bag (one per stamp: _assert_every_stamp_once)."""
    from auv_dive_msgs_py.interface import contract as C
    _, _, values = _bag_counts(bag)
    return {t: v.pop()[0] for t, v in values[C.ELEVATOR_CMD].items()}


@pytest.mark.slow
def test_plausible_foreign_estimates_are_never_answered(tmp_path):
    """An intruder's in-envelope estimate (depth 2 m, level, at rest), stamped on every /clock from
    t = 1 s, during a 30 s launch (see the item-1 test): the MPC takes only the observer's, so its
    commands are bit for bit those of the in-process loop of the same scenario (a lockstep graph run
    equals it: test_graph), the estimates were counted as foreign by the MPC and the recorder, exit 0."""
    from auv_dive_msgs_py.interface import contract as C
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.runner import simulate

    sc = Scenario(case=1, duration=30.0)
    log = simulate(sc)
    want = {k * sc.Ts_ns: float(d) for k, d in enumerate(log.delta_cmd)}
    p, out = _launch_beside_intruder(tmp_path / "run", "plausible-estimate", from_s=1.0)
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    counts, _, values = _bag_counts(tmp_path / "run" / "bag")
    _assert_every_stamp_once(values)
    got = _commands(tmp_path / "run" / "bag")
    assert len(want) == 3000 and sorted(got) == sorted(want)
    assert max(abs(v) for v in want.values()) > 0.01      # the elevator moved: the comparison is not trivial
    differ = [t for t in want if got[t] != want[t]]
    assert not differ, (len(differ), differ[:5], m["rejected_inputs"], out)
    f = m["foreign_messages"]
    assert f.get(C.STATE_ESTIMATE, 0) > 100, (f, out, counts, p.stderr[-2000:], isolated_env()["ROS_DOMAIN_ID"])
    assert m["rejected_inputs"]["foreign_to_mpc"] > 100, (m["rejected_inputs"], out)
    assert m["rejected_inputs"]["estimates_out_of_envelope"] == 0
    logs = {f: (tmp_path / "run" / "logs" / f).read_text() for f in os.listdir(tmp_path / "run" / "logs")}
    mpc_log = "".join(v for k, v in logs.items() if "mpc" in k)
    assert f"mpc_node: foreign messages ignored (not from the run's own node): {C.STATE_ESTIMATE}" in mpc_log, logs.keys()
    assert "'intruder'" in mpc_log
