"""The ROS 2 topic contract of the AUV diving SIL (SPEC s4).

Pure data plus lazy helpers: importable without rclpy.  Topic names, their
standard message types, who publishes them, their QoS, the frame ids, and the
integer-nanosecond time base every node shares.

Time: the sample instant t_k = k Ts is carried as the integer ``k * Ts_ns``
(``Ts_ns`` an integer number of nanoseconds), never as ``k * Ts`` in floating
point, so a stamp copied from a message and one computed from k compare equal.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Tuple, Union

from auv_dive_msgs_py.scenario.errors import BadInput

# --- frames (REP-103/105 variants for marine vehicles, REP-156 draft) -------
WORLD_FRAME = 'odom_ned'       # world, NED: depth is +z
BODY_FRAME = 'base_link_frd'   # body, forward-right-down: heave w is +z, pitch rate q about +y

# --- topics ------------------------------------------------------------------
CLOCK = '/clock'
MEASUREMENT = '/auv/measurement'
STATE_ESTIMATE = '/auv/state_estimate'
ELEVATOR_CMD = '/auv/elevator_cmd'
GROUND_TRUTH = '/auv/ground_truth'
WAVE_WRENCH = '/auv/wave_wrench'
SEA_SURFACE = '/auv/sea_surface'
REFERENCE = '/auv/reference'
WAVE_ESTIMATE = '/auv/wave_estimate'
DISTURBANCE_STATE = '/auv/disturbance_state'
MPC_DIAGNOSTICS = '/auv/mpc/diagnostics'
OBSERVER_DIAGNOSTICS = '/auv/observer/diagnostics'
SIM_DIAGNOSTICS = '/auv/sim/diagnostics'
#: The topics with one message per sample, stamped with the sample's time (/clock: its own
#: value; the others: their header stamp).
STAMPED_TOPICS = (CLOCK, MEASUREMENT, GROUND_TRUTH, WAVE_WRENCH, SEA_SURFACE, STATE_ESTIMATE, ELEVATOR_CMD,
                  WAVE_ESTIMATE, DISTURBANCE_STATE)

ELEVATOR_JOINT = 'elevator'
#: The fin-effectiveness estimate F^ (auv_dive_observer.fin_effectiveness), the last joint of
#: DISTURBANCE_STATE when the fin estimate is on, sent by every observer kind (truth too):
#: the MPC predicts with it and has no estimate of its own (one F^ per loop).  A bag
#: recorded before (no such joint, or no DISTURBANCE_STATE without load states): F^ = 1.
FIN_GAIN = 'fin_gain'


def disturbance_layout(sc):
    """(load-state names, F^ sent) of DISTURBANCE_STATE in the loop of scenario ``sc``, or
    None when the observer does not publish it.  Load states: an observer with a load model
    (``load_model_for``; not ``truth``, whose bias the controller estimates from the state);
    F^: the fin estimate on (``sc.fin_estimate_on``), for every observer kind."""
    from auv_dive_msgs_py.vehicle.loadmodel import load_model_for

    load = load_model_for(sc) if sc.observer != 'truth' else None
    names = () if load is None else tuple(load.names)
    fin = bool(sc.fin_estimate_on)
    return (names, fin) if (names or fin) else None


def disturbance_names(names, fin: bool) -> tuple:
    """The joint names of DISTURBANCE_STATE: the load states' ``names``, then FIN_GAIN when
    the observer sends F^ (its last position)."""
    return tuple(names) + ((FIN_GAIN,) if fin else ())


def disturbance_joints(names, d, fin=None) -> tuple:
    """(joint names, positions) of DISTURBANCE_STATE for the load states d in ``names`` order
    and F^ = ``fin`` (None: not sent)."""
    values = [float(v) for v in d]
    return disturbance_names(names, fin is not None), values if fin is None else values + [float(fin)]
HARDWARE_ID = 'auv_dive'

#: Variance (m^2 or rad^2) put on the covariance diagonal for degrees of freedom
#: nobody estimates; on an estimate's [z, z] entry it marks a prediction that no
#: measurement corrected (observer -> MPC, see convert).
UNOBSERVED_VARIANCE = 1.0e6

# DiagnosticStatus levels (the message's byte constants, as ints)
DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3

# --- QoS ----------------------------------------------------------------------
RELIABLE = 'reliable'
BEST_EFFORT = 'best_effort'
VOLATILE = 'volatile'
TRANSIENT_LOCAL = 'transient_local'
KEEP_LAST = 'keep_last'
KEEP_ALL = 'keep_all'


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data (the strings are rmw's policy names, as
    rosbag2 Jazzy writes them in offered_qos_profiles).

    deadline, lifespan and liveliness are left at their defaults (unspecified,
    i.e. infinite / automatic): the lockstep protocol needs none of them.
    """
    reliability: str = RELIABLE
    durability: str = VOLATILE
    history: str = KEEP_LAST
    depth: int = 10


#: The 100 Hz topics (lockstep and real time): reliable, volatile, keep_last 1000
#: (SPEC s4: depth >= 10).  A reliable writer resends a lost sample only while it is
#: in its history, and Fast DDS asks its readers what they miss every 3 s (its default
#: heartbeat period): with depth 10 (0.1 s) a datagram lost under load was gone for
#: good, with 1000 (10 s) it is repaired.  The same depth on a reader lets a node
#: stalled for up to 10 s catch up instead of overwriting its queue.
STREAM_DEPTH = 1000
LOCKSTEP_QOS = QosSpec(RELIABLE, VOLATILE, KEEP_LAST, STREAM_DEPTH)
#: The setpoint is latched: a subscriber that starts late still gets the last one.
LATCHED_QOS = QosSpec(RELIABLE, TRANSIENT_LOCAL, KEEP_LAST, 1)


@dataclass(frozen=True)
class TopicSpec:
    """One row of the SPEC s4 table."""
    name: str
    type: str            # ROS type string, 'pkg/msg/Type'
    publisher: str       # node that publishes it
    subscribers: Tuple[str, ...]
    qos: QosSpec
    content: str


TOPICS: Dict[str, TopicSpec] = {t.name: t for t in (
    TopicSpec(CLOCK, 'rosgraph_msgs/msg/Clock', 'sim', ('observer', 'mpc', 'recorder'),
              LOCKSTEP_QOS, 'sim time, lockstep mode'),
    TopicSpec(MEASUREMENT, 'geometry_msgs/msg/PoseWithCovarianceStamped', 'sim',
              ('observer', 'recorder'), LOCKSTEP_QOS,
              'position.z = depth, orientation = pitch quaternion, covariance = sensor noise'),
    TopicSpec(STATE_ESTIMATE, 'nav_msgs/msg/Odometry', 'observer', ('mpc', 'recorder'),
              LOCKSTEP_QOS, 'pose: depth, pitch; twist (body): linear.z = w, angular.y = q'),
    TopicSpec(ELEVATOR_CMD, 'sensor_msgs/msg/JointState', 'mpc', ('sim', 'recorder'),
              LOCKSTEP_QOS, "name ['elevator'], position [rad], stamp = the estimate it answers"),
    TopicSpec(GROUND_TRUTH, 'nav_msgs/msg/Odometry', 'sim', ('recorder',),
              LOCKSTEP_QOS, 'true state'),
    TopicSpec(WAVE_WRENCH, 'geometry_msgs/msg/WrenchStamped', 'sim', ('recorder',),
              LOCKSTEP_QOS, 'force.z = Z_wave, torque.y = M_wave'),
    TopicSpec(SEA_SURFACE, 'geometry_msgs/msg/PointStamped', 'sim', ('recorder',),
              LOCKSTEP_QOS, "point.z = the free surface's z in odom_ned over the vehicle's CB "
              '(a crest is negative)'),
    TopicSpec(WAVE_ESTIMATE, 'geometry_msgs/msg/WrenchStamped', 'observer', ('recorder',),
              LOCKSTEP_QOS, 'estimated force.z = Z_wave, torque.y = M_wave (observers with a load model)'),
    TopicSpec(DISTURBANCE_STATE, 'sensor_msgs/msg/JointState', 'observer', ('mpc', 'recorder'),
              LOCKSTEP_QOS, "the observer's load states d: name = LoadModel.names (Z_wave, Z_wave_rate, "
              "M_wave, M_wave_rate, Z_bias, M_bias), position = value; stamp = the estimate's; with the "
              "fin estimate on, one more joint fin_gain = F^ (the MPC's input gain), sent by every "
              "observer kind (only that joint without load states)"),
    TopicSpec(REFERENCE, 'geometry_msgs/msg/PoseStamped', 'user', ('mpc', 'recorder'),
              LATCHED_QOS, 'depth and pitch setpoint, changeable at run time'),
    TopicSpec(MPC_DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray', 'mpc', ('recorder',),
              LOCKSTEP_QOS, 'solve time, QP iterations, active constraints, faults'),
    TopicSpec(OBSERVER_DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray', 'observer',
              ('recorder',), LOCKSTEP_QOS, 'observer status and faults'),
    TopicSpec(SIM_DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray', 'sim', ('recorder',),
              LOCKSTEP_QOS, 'plant status, lockstep waits, faults'),
)}


def topic_spec(topic: str) -> TopicSpec:
    """The TOPICS row of ``topic``; BadInput for a topic outside the contract."""
    try:
        return TOPICS[topic]
    except KeyError:
        raise BadInput(f'unknown topic {topic!r} (not in the SPEC s4 contract)') from None


def topic_type(topic: str) -> str:
    return topic_spec(topic).type


def qos_spec(topic: str) -> QosSpec:
    return topic_spec(topic).qos


def qos_profile(topic_or_spec: Union[str, QosSpec]):
    """An ``rclpy.qos.QoSProfile`` for a contract topic (or a QosSpec).

    rclpy is imported here, not at module import, so the contract stays
    usable where rclpy is absent.
    """
    spec = topic_or_spec if isinstance(topic_or_spec, QosSpec) else qos_spec(topic_or_spec)
    from auv_dive_msgs_py.runtime.ros_env import ensure_ros_env
    ensure_ros_env()
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                           ReliabilityPolicy)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST if spec.history == KEEP_LAST else HistoryPolicy.KEEP_ALL,
        depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == RELIABLE
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == TRANSIENT_LOCAL
                    else DurabilityPolicy.VOLATILE),
    )


def split_type(type_str: str) -> Tuple[str, str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'msg', 'Type')."""
    parts = type_str.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] not in ('msg', 'srv', 'action'):
        raise BadInput(f'message type {type_str!r} is not of the form pkg/msg/Type')
    return parts[0], parts[1], parts[2]


def type_class(type_str: str):
    """The Python message class of a ROS type string, imported lazily."""
    pkg, kind, name = split_type(type_str)
    from auv_dive_msgs_py.runtime.ros_env import ensure_ros_env
    ensure_ros_env()
    try:
        mod = importlib.import_module(f'{pkg}.{kind}')
        return getattr(mod, name)
    except (ImportError, AttributeError):
        raise BadInput(f'message type {type_str!r} is not installed') from None


# --- graph mode, bag records, diagnostic keys ----------------------------------
#: How the graph advances: the sim waits for each answer (lockstep) or runs on the wall clock.
MODES = ('lockstep', 'realtime')

#: Readiness statuses (observer and MPC, before their first input): the values
#: 'matched:<topic>' = how many subscriptions each of the node's writers has
#: matched.  The sim starts a run only when every writer of a node it waits for
#: has matched at least as many readers as the sim sees in the graph: a
#: subscriber the sim can see but the observer's writer has not matched yet
#: (discovery is pairwise) would lose the first estimates.
MATCHED_PREFIX = 'matched:'
WAITING_MESSAGE = 'waiting for input'


def matched_counts(values: Mapping[str, Any]) -> Optional[Dict[str, int]]:
    """{topic: matched readers} of a readiness status's values, None for any other status."""
    out = {k[len(MATCHED_PREFIX):]: int(v) for k, v in values.items() if str(k).startswith(MATCHED_PREFIX)}
    return out or None
#: Name of the MCAP metadata record that holds the run's Scenario (JSON).
SCENARIO_RECORD = 'auv_dive_scenario'
#: The sim announces the scenario it runs here, once and latched (std_msgs/String holding
#: the JSON of Scenario.to_dict()): the recorder records that one, not its own parameters
#: (issue 25 item 2).  Not a SPEC s4 topic and not recorded as one.
SCENARIO_TOPIC = '/auv/sim/scenario'
SCENARIO_TYPE = 'std_msgs/msg/String'
SCENARIO_QOS = LATCHED_QOS
#: MCAP metadata record of the foreign messages a recorder saw and kept out of the run
#: ({'foreign_messages': JSON {topic: count}}, issue 25 item 1).
FOREIGN_RECORD = 'auv_dive_foreign'
#: Bag topic prefix under which a recorder keeps foreign messages ('/foreign/auv/elevator_cmd'):
#: kept for inspection, out of every contract topic the analysis reads.
FOREIGN_PREFIX = '/foreign'
#: Per-step controller figures on /auv/mpc/diagnostics (the same keys in process and in the node).
CONTROLLER_DIAG_KEYS = ('solve_time_us', 'qp_iterations', 'converged', 'active_constraints',
                        'max_violation', 'fallback')


@dataclass(frozen=True)
class Diagnostic:
    """One DiagnosticStatus as plain data (what a node session asks its node to publish)."""
    t_ns: int
    level: int
    message: str
    values: dict


def check_mode(mode) -> str:
    if mode not in MODES:
        raise BadInput(f"unknown mode {mode!r} (choose from {', '.join(MODES)})")
    return mode


def controller_diag_values(res) -> dict:
    """CONTROLLER_DIAG_KEYS of a controller StepResult, as plain python values."""
    return {
        'solve_time_us': float(res.solve_time_us),
        'qp_iterations': int(res.iterations),
        'converged': bool(res.converged),
        'active_constraints': int(res.active_constraints),
        'max_violation': float(res.max_violation),
        'fallback': res.fallback or '',
    }


# --- time -------------------------------------------------------------------
NS_PER_S = 1_000_000_000


def ts_to_ns(Ts: float) -> int:
    """Sample period in integer nanoseconds; BadInput unless Ts is a positive
    whole number of nanoseconds (to 1e-3 ns, so 0.01 -> 10_000_000 exactly)."""
    try:
        Ts = float(Ts)
    except (TypeError, ValueError):
        raise BadInput(f'sample period {Ts!r} is not a number') from None
    if not (0 < Ts < 1e9):  # also rejects nan and inf
        raise BadInput(f'sample period {Ts!r} s is not a positive finite number')
    ns = round(Ts * NS_PER_S)
    if ns <= 0 or abs(Ts * NS_PER_S - ns) > 1e-3:
        raise BadInput(f'sample period {Ts!r} s is not a positive whole number of nanoseconds')
    return int(ns)


def sample_ns(k: int, Ts_ns: int) -> int:
    """t_k = k Ts in integer nanoseconds (exact)."""
    return int(k) * int(Ts_ns)


def sample_index(t_ns: int, Ts_ns: int) -> int:
    """k such that t_ns = k Ts_ns; BadInput if t_ns is not on the sample grid."""
    k, r = divmod(int(t_ns), int(Ts_ns))
    if r:
        raise BadInput(f'stamp {t_ns} ns is not a multiple of Ts = {Ts_ns} ns')
    return k


def ns_from_seconds(t: float) -> int:
    """Seconds (float) -> integer nanoseconds, rounded to nearest."""
    return int(round(float(t) * NS_PER_S))


def seconds_from_ns(t_ns: int) -> float:
    return int(t_ns) / NS_PER_S


def stamp_from_ns(t_ns: int) -> Tuple[int, int]:
    """Integer ns -> (sec, nanosec) with 0 <= nanosec < 1e9 (builtin_interfaces/Time)."""
    sec, nsec = divmod(int(t_ns), NS_PER_S)
    if not (-2**31 <= sec < 2**31):
        raise BadInput(f'time {t_ns} ns does not fit builtin_interfaces/Time (int32 sec)')
    return sec, nsec


def ns_from_stamp(stamp) -> int:
    """Anything with ``sec`` and ``nanosec`` (builtin_interfaces/Time) -> integer ns."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)
