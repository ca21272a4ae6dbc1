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
from auv_dive_msgs_py.contract import SCENARIO_RECORD, controller_diag_values  # noqa: F401 (SCENARIO_RECORD: callers)
from auv_dive_msgs_py.ros_env import ensure_ros_env
from auv_dive_msgs_py.scenario import Scenario

#: The topics an in-process run records (the graph records the same).
RECORDED = (C.CLOCK, C.MEASUREMENT, C.GROUND_TRUTH, C.STATE_ESTIMATE, C.ELEVATOR_CMD,
            C.WAVE_WRENCH, C.REFERENCE, C.MPC_DIAGNOSTICS, C.SEA_SURFACE, C.WAVE_ESTIMATE,
            C.DISTURBANCE_STATE)
#: Recorded topics only some runs have (observers with a load model): added at first write.
LAZY = (C.WAVE_ESTIMATE, C.DISTURBANCE_STATE)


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
            if topic not in LAZY:
                self._w.add_topic(topic, C.topic_type(topic), C.qos_spec(topic))
        self._lazy = set(LAZY)
        self._w.add_metadata(SCENARIO_RECORD, {"scenario": json.dumps(scenario.to_dict())})

    def _put(self, topic, msg, t_ns):
        if topic in self._lazy:   # a topic only some observers publish: listed once it has data
            self._w.add_topic(topic, C.topic_type(topic), C.qos_spec(topic))
            self._lazy.discard(topic)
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

    def sea_surface(self, t_ns, z_surface):
        self._put(C.SEA_SURFACE, self._cv.sea_surface_msg(t_ns, z_surface), t_ns)

    def wave_estimate(self, t_ns, w):
        self._put(C.WAVE_ESTIMATE, self._cv.wave_wrench_msg(t_ns, float(w[0]), float(w[1])), t_ns)

    def disturbance_state(self, t_ns, names, d):
        self._put(C.DISTURBANCE_STATE, self._cv.disturbance_msg(t_ns, names, d), t_ns)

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


def scenario_from_summary(summary: dict):
    """(Scenario or None, note) from a bag's ``auv_dive_scenario`` metadata record.

    None means the record is absent or unusable and the note says why; a
    usable record from a newer version with options this code does not know
    gives the Scenario of the known ones and a note naming the others.
    """
    from dataclasses import fields

    meta = (summary.get("metadata_records") or {}).get(SCENARIO_RECORD)
    if not meta or "scenario" not in meta:
        return None, f"the bag has no {SCENARIO_RECORD} record"
    try:
        d = json.loads(meta["scenario"])
    except ValueError:
        return None, f"the bag's {SCENARIO_RECORD} record is not JSON"
    if not isinstance(d, dict):
        return None, f"the bag's {SCENARIO_RECORD} record is not a JSON object"
    names = {f.name for f in fields(Scenario)}
    unknown = sorted(set(d) - names)
    try:
        sc = Scenario(**{k: v for k, v in d.items() if k in names})
    except (BadInput, TypeError) as e:
        return None, f"the bag's {SCENARIO_RECORD} record is invalid ({e})"
    return sc, (f"ignored unknown scenario option(s) {', '.join(unknown)}" if unknown else "")


def check_topic_types(summary: dict, topics, bag_dir) -> None:
    """BadInput if a contract topic in the bag has another type than SPEC s4 says."""
    for t in topics:
        have = (summary["topics"].get(t) or {}).get("type")
        if have and have != C.topic_type(t):
            raise BadInput(f"bag {bag_dir}: {t} is {have}, the contract (SPEC s4) says {C.topic_type(t)}")


def _grid_ns(stamps) -> int | None:
    """The sample period of a set of stamps (smallest positive spacing), or None."""
    s = np.unique(np.asarray(sorted(stamps), dtype=np.int64))
    d = np.diff(s)
    d = d[d > 0]
    return int(d.min()) if len(d) else None


def log_from_bag(bag_dir: str, scenario: Scenario | None = None):
    """A RunLog from a bag with the SPEC s4 topics.

    Hardened for what a crash or a foreign tool leaves behind:
    * a bag cut short (an .mcap without summary, no metadata.yaml) is read up
      to its last complete chunk, and ``truncated`` is set;
    * without a usable ``auv_dive_scenario`` record (another recorder, a bag
      rewritten by a tool) the defaults are used, with the sample period taken
      from the stamps and the duration from the samples found; the RunLog then
      says so in ``scenario_note`` (``scenario_from_bag`` False) and
      ``truncated`` only reflects the file's state;
    * missing topics or topics of the wrong type raise BadInput naming them.
    """
    ensure_ros_env()
    from auv_dive_msgs_py import bag as B

    summary = B.bag_summary(bag_dir)
    have = set(summary["topics"])
    needed = (C.GROUND_TRUTH, C.STATE_ESTIMATE, C.ELEVATOR_CMD)
    missing = [t for t in needed if t not in have]
    if missing:
        cut = " (it was cut short before any complete sample)" if summary.get("truncated") else ""
        raise BadInput(f"bag {bag_dir} lacks topic(s) {', '.join(missing)}{cut}")
    check_topic_types(summary, [t for t in RECORDED if t in have], bag_dir)
    note, from_bag = "", scenario is not None
    if scenario is None:
        scenario, note = scenario_from_summary(summary)
        from_bag = scenario is not None
    # Messages by stamp first; the sample grid needs the scenario's Ts, which
    # a bag without a scenario record only tells through its stamps.
    raw = _values_by_stamp(bag_dir, [t for t in RECORDED if t in have])
    if scenario is None:
        scenario = _scenario_from_stamps(raw)
        note = f"{note}: using the defaults"
    log = _runlog(raw, scenario, bag_dir, summary, from_bag)
    # Where the scenario came from, for `report` to say (RunLog has no field for it).
    log.scenario_from_bag = from_bag
    log.scenario_note = note
    return log


def _values_by_stamp(bag_dir: str, topics) -> dict:
    """{topic: {t_ns: value}} of the recorded topics, the first copy of each stamp."""
    from auv_dive_msgs_py import bag as B
    from auv_dive_msgs_py import convert as cv

    raw: dict[str, dict[int, object]] = {t: {} for t in RECORDED}
    for topic, _type, _log_ns, _pub_ns, msg in B.read_messages(bag_dir, topics=topics):
        if topic == C.GROUND_TRUTH or topic == C.STATE_ESTIMATE:
            t_ns, v = cv.odometry_to_x(msg)
        elif topic == C.MEASUREMENT:
            try:
                t_ns, v = cv.measurement_to_y(msg)
            except BadInput:  # an injected or failed sensor: NaN pitch quaternion
                t_ns, v = cv.header_ns(msg), np.array([msg.pose.pose.position.z, np.nan])
        elif topic == C.ELEVATOR_CMD:
            t_ns, v = cv.elevator_to_delta(msg)
        elif topic == C.WAVE_WRENCH or topic == C.WAVE_ESTIMATE:
            t_ns, v = cv.wave_wrench_to_w(msg)
        elif topic == C.SEA_SURFACE:
            t_ns, v = cv.sea_surface_to_z(msg)
        elif topic == C.MPC_DIAGNOSTICS:
            t_ns = cv.header_ns(msg)
            v = cv.diagnostics_to_dict(msg)
        else:
            continue
        raw[topic].setdefault(t_ns, v)  # the first copy of a stamp (a retransmission repeats it)
    return raw


def _scenario_from_stamps(raw: dict) -> Scenario:
    """The default Scenario with the sample period of the stamps and the duration of the samples found."""
    grid = _grid_ns(raw[C.GROUND_TRUTH])
    Ts = grid / 1e9 if grid else Scenario.Ts
    n = len(set(raw[C.GROUND_TRUTH]) & set(raw[C.STATE_ESTIMATE]) & set(raw[C.ELEVATOR_CMD]))
    try:
        return Scenario(Ts=Ts, duration=max(n, 1) * Ts)
    except BadInput:
        return Scenario(duration=max(n, 1) * Scenario.Ts)


def _runlog(raw: dict, scenario: Scenario, bag_dir: str, summary: dict, from_bag: bool):
    """The RunLog of the samples present on ground truth, estimate and command, in order."""
    from .runner import RunLog

    Ts_ns = scenario.Ts_ns
    rows: dict[str, dict[int, object]] = {
        t: {C.sample_index(t_ns, Ts_ns): v for t_ns, v in raw[t].items()} for t in RECORDED}
    # Samples present on all three essential topics, in order.
    ks = sorted(set(rows[C.GROUND_TRUTH]) & set(rows[C.STATE_ESTIMATE]) & set(rows[C.ELEVATOR_CMD]))
    if not ks:
        cut = " (it was cut short before any complete sample)" if summary.get("truncated") else ""
        raise BadInput(f"bag {bag_dir} holds no complete sample{cut}")
    K = len(ks)
    x = np.array([rows[C.GROUND_TRUTH][k] for k in ks])
    xhat = np.array([rows[C.STATE_ESTIMATE][k] for k in ks])
    cmd = np.array([rows[C.ELEVATOR_CMD][k] for k in ks], float)
    y = np.array([rows[C.MEASUREMENT].get(k, x[i, 2:]) for i, k in enumerate(ks)])
    wave = np.array([rows[C.WAVE_WRENCH].get(k, (0.0, 0.0)) for k in ks], float)
    # /auv/sea_surface (older bags have none: None, the figures then draw the mean surface only)
    sea = (np.array([rows[C.SEA_SURFACE].get(k, np.nan) for k in ks], float)
           if rows[C.SEA_SURFACE] else None)
    wave_hat = None
    if rows[C.WAVE_ESTIMATE]:
        wave_hat = np.array([rows[C.WAVE_ESTIMATE].get(k, (np.nan, np.nan)) for k in ks], float)
    diags = [rows[C.MPC_DIAGNOSTICS].get(k, {}) for k in ks]
    values = [d.get("values", d) if isinstance(d, dict) else {} for d in diags]
    # The applied angle is the plant's rate-limited response to the commands.
    delta = applied_elevator(cmd, scenario)
    truncated = bool(summary.get("truncated")) or (from_bag and K < scenario.steps)
    return RunLog(
        scenario=scenario, t=np.array(ks) * scenario.Ts, x=x, y=y, xhat=xhat, delta_cmd=cmd,
        delta=delta, wave=wave, wave_hat=wave_hat,
        solve_time_us=np.array([float(v.get("solve_time_us", np.nan)) for v in values]),
        qp_iterations=np.array([int(v.get("qp_iterations", 0)) for v in values]),
        converged=np.array([bool(v.get("converged", True)) for v in values]),
        max_violation=np.array([float(v.get("max_violation", 0.0)) for v in values]),
        fallback=[(k, v["fallback"]) for k, v in zip(ks, values) if v.get("fallback")],
        truncated=truncated, sea_surface=sea,
    )


def applied_elevator(cmd: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Replay the plant's actuator limits on the commands (as plant.py applies them)."""
    from .physics.plant import make_plant

    plant = make_plant(scenario.plant, Ts=scenario.Ts, max_angle_rad=scenario.delta_max_rad,
                       max_rate_rad_s=scenario.rate_max_rad_s)
    out = np.empty(len(cmd))
    for i, u in enumerate(cmd):
        plant.step(u)  # calm water: only the actuator state matters here
        out[i] = plant.delta
    return out
