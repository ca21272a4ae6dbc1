"""Runs <-> bags: record an in-process run with the graph's topics, read any bag back.

``BagSink`` turns the runner's numpy values into the SPEC s4 messages with the
same builders the nodes use, so an in-process bag and a graph bag hold the same
bytes.  ``log_from_bag`` rebuilds a RunLog from any bag with the SPEC s4
topics, for `auv-dive report` and for comparing runs.
"""
from __future__ import annotations

import json

import numpy as np

from auv_dive_msgs_py import contract as C
from auv_dive_msgs_py.errors import BadInput
from auv_dive_msgs_py.node_common import controller_diag_values
from auv_dive_msgs_py.ros_env import ensure_ros_env
from auv_dive_msgs_py.scenario import Scenario

#: The topics an in-process run records (the graph records the same).
RECORDED = (C.CLOCK, C.MEASUREMENT, C.GROUND_TRUTH, C.STATE_ESTIMATE, C.ELEVATOR_CMD,
            C.WAVE_WRENCH, C.REFERENCE, C.MPC_DIAGNOSTICS)
#: Metadata record holding the scenario of the run, so `report` knows what ran.
SCENARIO_RECORD = "auv_dive_scenario"


class BagSink:
    """Serialise and write one run's messages (log_time = publish_time = t_k)."""

    def __init__(self, bag_dir: str, scenario: Scenario):
        ensure_ros_env()
        from rclpy.serialization import serialize_message

        from auv_dive_msgs_py import convert
        from auv_dive_msgs_py.bag import BagWriter

        self._ser = serialize_message
        self._cv = convert
        self._w = BagWriter(bag_dir)
        for topic in RECORDED:
            self._w.add_topic(topic, C.topic_type(topic), C.qos_spec(topic))
        self._w.add_metadata(SCENARIO_RECORD, {"scenario": json.dumps(scenario.to_dict())})

    def _put(self, topic, msg, t_ns):
        self._w.write(topic, self._ser(msg), t_ns, t_ns)

    def clock(self, t_ns):
        self._put(C.CLOCK, self._cv.clock_msg(t_ns), t_ns)

    def measurement(self, t_ns, y, cov):
        self._put(C.MEASUREMENT, self._cv.measurement_msg(t_ns, y, cov), t_ns)

    def ground_truth(self, t_ns, x):
        self._put(C.GROUND_TRUTH, self._cv.odometry_msg(t_ns, x), t_ns)

    def state_estimate(self, t_ns, xhat):
        self._put(C.STATE_ESTIMATE, self._cv.odometry_msg(t_ns, xhat), t_ns)

    def elevator_cmd(self, t_ns, delta):
        self._put(C.ELEVATOR_CMD, self._cv.elevator_msg(t_ns, delta), t_ns)

    def wave_wrench(self, t_ns, w):
        self._put(C.WAVE_WRENCH, self._cv.wave_wrench_msg(t_ns, float(w[0]), float(w[1])), t_ns)

    def reference(self, t_ns, ref):
        self._put(C.REFERENCE, self._cv.reference_msg(t_ns, float(ref[0]), float(ref[1])), t_ns)

    def mpc_diagnostics(self, t_ns, res):
        self._put(C.MPC_DIAGNOSTICS, self._cv.diagnostics_msg(
            t_ns, "auv_dive_mpc", level=0 if not res.fallback else 1,
            message=str(res.status), values=controller_diag_values(res)), t_ns)

    def close(self):
        self._w.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def log_from_bag(bag_dir: str, scenario: Scenario | None = None):
    """A RunLog from a bag with the SPEC s4 topics (a bag cut short is read up to its end)."""
    ensure_ros_env()
    from auv_dive_msgs_py import bag as B
    from auv_dive_msgs_py import convert as cv

    from .runner import RunLog

    summary = B.bag_summary(bag_dir)
    if scenario is None:
        meta = summary.get("metadata_records", {}).get(SCENARIO_RECORD)
        scenario = Scenario.from_dict(json.loads(meta["scenario"])) if meta else Scenario()
    have = set(summary["topics"])
    needed = (C.GROUND_TRUTH, C.STATE_ESTIMATE, C.ELEVATOR_CMD)
    missing = [t for t in needed if t not in have]
    if missing:
        raise BadInput(f"bag {bag_dir} lacks topic(s) {', '.join(missing)}")
    Ts_ns = scenario.Ts_ns
    rows: dict[str, dict[int, object]] = {t: {} for t in RECORDED}
    for topic, _type, _log_ns, _pub_ns, msg in B.read_messages(bag_dir, topics=[t for t in RECORDED if t in have]):
        if topic == C.GROUND_TRUTH or topic == C.STATE_ESTIMATE:
            t_ns, v = cv.odometry_to_x(msg)
        elif topic == C.MEASUREMENT:
            t_ns, v = cv.measurement_to_y(msg)
        elif topic == C.ELEVATOR_CMD:
            t_ns, v = cv.elevator_to_delta(msg)
        elif topic == C.WAVE_WRENCH:
            t_ns, v = cv.wave_wrench_to_w(msg)
        elif topic == C.MPC_DIAGNOSTICS:
            t_ns = cv.header_ns(msg)
            v = cv.diagnostics_to_dict(msg)
        else:
            continue
        rows[topic][C.sample_index(t_ns, Ts_ns)] = v
    # Samples present on all three essential topics, in order.
    ks = sorted(set(rows[C.GROUND_TRUTH]) & set(rows[C.STATE_ESTIMATE]) & set(rows[C.ELEVATOR_CMD]))
    if not ks:
        raise BadInput(f"bag {bag_dir} holds no complete sample")
    K = len(ks)
    x = np.array([rows[C.GROUND_TRUTH][k] for k in ks])
    xhat = np.array([rows[C.STATE_ESTIMATE][k] for k in ks])
    cmd = np.array([rows[C.ELEVATOR_CMD][k] for k in ks], float)
    y = np.array([rows[C.MEASUREMENT].get(k, x[i, 2:]) for i, k in enumerate(ks)])
    wave = np.array([rows[C.WAVE_WRENCH].get(k, (0.0, 0.0)) for k in ks], float)
    diags = [rows[C.MPC_DIAGNOSTICS].get(k, {}) for k in ks]
    values = [d.get("values", d) if isinstance(d, dict) else {} for d in diags]
    # The applied angle is the plant's rate-limited response to the commands.
    delta = applied_elevator(cmd, scenario)
    truncated = bool(summary.get("truncated")) or K < scenario.steps
    return RunLog(
        scenario=scenario, t=np.array(ks) * scenario.Ts, x=x, y=y, xhat=xhat, delta_cmd=cmd,
        delta=delta, wave=wave,
        solve_time_us=np.array([float(v.get("solve_time_us", np.nan)) for v in values]),
        qp_iterations=np.array([int(v.get("qp_iterations", 0)) for v in values]),
        converged=np.array([bool(v.get("converged", True)) for v in values]),
        max_violation=np.array([float(v.get("max_violation", 0.0)) for v in values]),
        fallback=[(k, v["fallback"]) for k, v in zip(ks, values) if v.get("fallback")],
        truncated=truncated,
    )


def applied_elevator(cmd: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Replay the plant's actuator limits on the commands (as plant.py applies them)."""
    from .plant import make_plant

    plant = make_plant(scenario.plant, Ts=scenario.Ts)
    out = np.empty(len(cmd))
    for i, u in enumerate(cmd):
        plant.step(u)  # calm water: only the actuator state matters here
        out[i] = plant.delta
    return out
