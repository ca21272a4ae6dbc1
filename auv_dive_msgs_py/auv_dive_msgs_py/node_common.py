"""What every node of the graph shares: scenario parameters, the entry-point
wrapper (BadInput -> exit 2, clean SIGINT/SIGTERM), and the lockstep helpers.

Lives in the contract package because the observer and MPC nodes cannot
import ``auv_dive_sim`` (colcon dependencies point one way, SPEC s8).

Parameters: every node declares every :class:`~auv_dive_msgs_py.scenario.Scenario`
field under the same name (plus the graph-wide ``mode``), so one YAML params
file (``/**: ros__parameters: ...``) configures the whole graph.  They are
declared with dynamic typing and validated by ``Scenario`` itself, so
``-p duration:=10`` (an integer) works and ``-p case:=7`` fails with the
Scenario's one-line message.
"""
from __future__ import annotations

import math
import os
import re
import signal
import sys
import time
from dataclasses import fields
from typing import Any, Callable, Dict, Optional

from .errors import BadInput, as_number
from .ros_env import ensure_ros_env
from .scenario import Scenario

#: Graph-wide parameters every node declares besides the Scenario fields.
MODES = ('lockstep', 'realtime')
GRAPH_PARAMS: Dict[str, Any] = {'mode': 'lockstep'}


def scenario_defaults() -> Dict[str, Any]:
    """{field name: default} of every Scenario field (the parameter list of every node)."""
    return {f.name: f.default for f in fields(Scenario)}


def declare_params(node, extra: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """Declare scenario + graph + node-specific (``extra``) parameters; return their values."""
    from rcl_interfaces.msg import ParameterDescriptor

    spec = {**scenario_defaults(), **GRAPH_PARAMS, **(extra or {})}
    unknown = unknown_override_names(node, spec)
    if unknown:
        raise BadInput(f"unknown parameter {unknown[0]!r} for node '{node.get_name()}'"
                       + (f" (and {', '.join(map(repr, unknown[1:]))})" if unknown[1:] else ''))
    desc = ParameterDescriptor(dynamic_typing=True)
    out = {}
    for name, default in spec.items():
        try:
            p = node.declare_parameter(name, default, desc)
        except Exception as e:  # rclpy's own rejection of an override
            raise parameter_error(e) from None
        out[name] = p.value
    return out


#: Parameters ROS itself gives every node (never "unknown").
ROS_OWN_PARAMS = ('use_sim_time', 'start_type_description_service')
ROS_OWN_PREFIXES = ('qos_overrides.',)
_PARAM_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_./]*$')


def check_ros_args(argv) -> None:
    """Validate the ``--ros-args`` part of argv before rcl sees it.

    rcl prints its own ``[ERROR] ... Failed to parse global arguments`` line
    for a malformed rule (``-p name:=`` with an empty value, ``-p name``), so
    a user would get two lines; this check names the bad argument in one.
    A ``--params-file`` must be a readable YAML mapping.
    """
    argv = list(argv or [])
    in_ros = False
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == '--ros-args':
            in_ros = True
        elif a == '--' and in_ros:
            in_ros = False
        elif in_ros and a in ('-p', '--param'):
            rule = argv[i + 1] if i + 1 < len(argv) else None
            name, sep, value = (rule or '').partition(':=')
            if rule is None or not sep or not _PARAM_NAME.match(name.split(':')[-1]) or value.strip() == '':
                raise BadInput(f"bad parameter argument {a} {rule!r}: expected name:=value "
                               f"with a non-empty value")
            i += 1
        elif in_ros and a == '--params-file':
            path = argv[i + 1] if i + 1 < len(argv) else None
            if path is None:
                raise BadInput('--params-file needs a file name')
            try:
                import yaml
                with open(path, encoding='utf-8') as f:
                    doc = yaml.safe_load(f)
            except OSError as e:
                raise BadInput(f'cannot read params file {path!r}: {e.strerror or e}') from None
            except Exception as e:  # yaml.YAMLError and friends
                raise BadInput(f'params file {path!r} is not YAML: {type(e).__name__}') from None
            if not isinstance(doc, dict):
                raise BadInput(f'params file {path!r} is not a mapping of node names')
            i += 1
        i += 1


def scenario_from_params(values: Dict[str, Any]) -> Scenario:
    """Scenario from parameter values (BadInput with one line on a bad value)."""
    names = {f.name for f in fields(Scenario)}
    return Scenario(**{k: v for k, v in values.items() if k in names})


def check_mode(mode) -> str:
    if mode not in MODES:
        raise BadInput(f"unknown mode {mode!r} (choose from {', '.join(MODES)})")
    return mode


def as_bool(name: str, v) -> bool:
    if isinstance(v, bool):
        return v
    if isinstance(v, str) and v.lower() in ('true', 'false', '1', '0', 'yes', 'no'):
        return v.lower() in ('true', '1', 'yes')
    if isinstance(v, int) and v in (0, 1):
        return bool(v)
    raise BadInput(f'{name} must be true or false, got {v!r}')


def as_float(name: str, v, *, positive=False) -> float:
    """A parameter as a float (infinity allowed: e.g. "never time out")."""
    return as_number(name, v, positive=positive, allow_inf=True)


def controller_diag_values(res) -> dict:
    """Per-step controller diagnostics (the same keys in process and in the MPC node)."""
    return {
        'solve_time_us': float(res.solve_time_us),
        'qp_iterations': int(res.iterations),
        'converged': bool(res.converged),
        'active_constraints': int(res.active_constraints),
        'max_violation': float(res.max_violation),
        'fallback': res.fallback or '',
    }


class Shutdown(Exception):
    """Raised inside the spin loop when SIGINT/SIGTERM arrived."""


class StopFlag:
    """SIGINT/SIGTERM set a flag instead of raising KeyboardInterrupt anywhere,
    so a node can finish what it is doing (close a bag, flush) and exit 0."""

    def __init__(self):
        self.signum: Optional[int] = None
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._handler)

    def _handler(self, signum, frame):
        self.signum = signum

    def __bool__(self):
        return self.signum is not None


def node_main(prog: str, build: Callable, args=None) -> int:
    """Run a node: ``build(rclpy_args, stop) -> node`` with ``node.run(stop) -> int``.

    Exit 2 with one line ``prog: reason`` on stderr for BadInput (bad
    parameter values included); 0 after a clean stop by SIGINT/SIGTERM.
    rclpy's own signal handlers are not installed: the node decides when to
    stop (the recorder must close its bag first).
    """
    ensure_ros_env()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv if args is None else args
    stop = StopFlag()
    node = None
    try:
        check_ros_args(argv)
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except Exception as e:  # malformed --ros-args
            raise BadInput(f'bad ROS arguments: {str(e).splitlines()[0] if str(e) else e}') from None
        node = build(argv, stop)
        return int(node.run(stop) or 0)
    except BadInput as e:
        print(f'{prog}: {e}', file=sys.stderr, flush=True)
        return 2
    finally:
        if node is not None:
            try:
                node.close()
            except Exception:  # pragma: no cover - best effort at exit
                pass
            try:
                node.destroy_node()
            except Exception:  # pragma: no cover
                pass
        try:
            rclpy.try_shutdown()
        except Exception:  # pragma: no cover
            pass


def parameter_error(e: Exception) -> BadInput:
    """rclpy's parameter exceptions (e.g. an override of the wrong type) as one line."""
    return BadInput(str(e).splitlines()[0] if str(e) else type(e).__name__)


def unknown_override_names(node, known) -> list:
    """Parameter overrides given to the node that it does not declare (typos)."""
    over = getattr(node, '_parameter_overrides', {}) or {}
    return sorted(n for n in over if n not in known and n not in ROS_OWN_PARAMS
                  and not n.startswith(ROS_OWN_PREFIXES))


def env_flag(name: str) -> bool:
    return os.environ.get(name, '') not in ('', '0', 'false', 'False')


class MeasurementGate:
    """Which measurements y = [z, theta] the observer node lets through (pure python).

    ``check(y, y_pred)`` -> (accept, reason, reinit):

    * non-finite entry -> reject, 'nonfinite_y';
    * depth outside [depth_min, depth_max] m or |pitch| > pitch_max rad ->
      reject, 'out_of_range_y' (a reading no vehicle state explains);
    * the same reading, bit for bit, ``stale_samples`` times in a row ->
      reject, 'stale_y' (a frozen sensor; a moving vehicle's noise-free or
      noisy reading never repeats exactly) until the value changes;
    * |y - y_pred| above (gate_depth, gate_pitch) -> reject, 'spike_y', where
      y_pred is the observer's one-step prediction (None: no prediction yet,
      e.g. right after a start); after ``reacquire_samples`` such rejections in
      a row the reading is accepted with reinit = True (the prediction, not the
      sensor, is what went wrong: the observer starts again from y, E15).
    """

    def __init__(self, depth_min=-10.0, depth_max=1000.0, pitch_max=math.pi / 2,
                 gate_depth=0.5, gate_pitch=math.radians(10.0), stale_samples=10,
                 reacquire_samples=50):
        if not depth_min < depth_max:
            raise BadInput(f'depth range: min {depth_min!r} must be < max {depth_max!r}')
        for name, v in (('pitch_max', pitch_max), ('gate_depth', gate_depth), ('gate_pitch', gate_pitch)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise BadInput(f'{name} must be > 0, got {v!r}')
        for name, v in (('stale_samples', stale_samples), ('reacquire_samples', reacquire_samples)):
            if int(v) != v or v < 1:
                raise BadInput(f'{name} must be an integer >= 1, got {v!r}')
        self.depth_min, self.depth_max, self.pitch_max = float(depth_min), float(depth_max), float(pitch_max)
        self.gate = (float(gate_depth), float(gate_pitch))
        self.stale_samples = int(stale_samples)
        self.reacquire_samples = int(reacquire_samples)
        self.reset()

    def reset(self):
        self._last_raw = None
        self._repeats = 0
        self._spikes = 0

    def check(self, y, y_pred=None):
        z, th = float(y[0]), float(y[1])
        if not (math.isfinite(z) and math.isfinite(th)):
            return False, 'nonfinite_y', False
        if not (self.depth_min <= z <= self.depth_max) or abs(th) > self.pitch_max:
            return False, 'out_of_range_y', False
        raw = (z, th)
        self._repeats = self._repeats + 1 if raw == self._last_raw else 1
        self._last_raw = raw
        if self._repeats >= self.stale_samples:
            return False, 'stale_y', False
        if y_pred is not None and all(math.isfinite(float(v)) for v in y_pred):
            if abs(z - float(y_pred[0])) > self.gate[0] or abs(th - float(y_pred[1])) > self.gate[1]:
                self._spikes += 1
                if self._spikes < self.reacquire_samples:
                    return False, 'spike_y', False
                self._spikes = 0
                return True, 'reacquired', True
        self._spikes = 0
        return True, None, False


def wait_matched(pubs, n: int, timeout_s: float, stop) -> list:
    """Wait (wall, at most timeout_s) until each publisher in ``pubs`` has ``n`` matched
    subscriptions (the first of them) or 1 (the others, e.g. diagnostics).

    A node restarted in a running lockstep graph calls this before it answers
    anything: its new writers are matched by each reader independently, and an
    answer sent before the recorder matched would be missing from the bag.
    Returns what was still missing at the timeout (empty = all matched).
    """
    import time as _t
    t_end = _t.monotonic() + timeout_s
    while True:
        need = [(p.topic_name, p.get_subscription_count(), n if i == 0 else 1)
                for i, p in enumerate(pubs)]
        need = [x for x in need if x[1] < x[2]]
        if not need or stop or _t.monotonic() > t_end:
            return need
        _t.sleep(0.02)


class AnsweringNode:
    """Run loop shared by the observer and MPC nodes (mixin for an rclpy Node).

    The node answers each input sample with an output stamped like it.  In a
    lockstep graph it first waits until its outputs are matched (so a restarted
    node loses nothing from the bag), then answers only the newest of the samples
    queued while it was starting: the sim gave up on the older ones.
    Needs ``self.pub``, ``self.diag``, ``self.expect_subscribers``, ``self.mode``
    and ``self._answer(msg)``; the input callback must append to
    ``self._drain_queue`` while it is a list.
    """

    _drain_queue = None

    def _setup(self, node_params: Dict[str, Any]) -> Dict[str, Any]:
        """Declare and read the parameters common to answering nodes; returns all of them."""
        p = declare_params(self, node_params)
        self.sc = scenario_from_params(p)
        self.mode = check_mode(p['mode'])
        # > 0: before answering, wait until the output topic has this many matched
        # subscribers (the launcher sets it, so a restarted node loses nothing)
        es = as_float('expect_subscribers', p['expect_subscribers'])
        if es < 0 or es != int(es):
            raise BadInput(f"expect_subscribers must be an integer >= 0, got {p['expect_subscribers']!r}")
        self.expect_subscribers = int(es)
        return p

    def run(self, stop) -> int:
        from rclpy.executors import SingleThreadedExecutor
        self.ex = ex = SingleThreadedExecutor()
        ex.add_node(self)
        if self.expect_subscribers > 0 and self.mode == 'lockstep':
            missing = wait_matched([self.pub, self.diag], self.expect_subscribers, 30.0, stop)
            if missing:
                print(f'{self.get_name()}: answering although not matched yet: ' + ', '.join(
                    f'{t} {have}/{want} subscribers' for t, have, want in missing), file=sys.stderr, flush=True)
            self._drain_queue, t_end = [], time.monotonic() + 0.2
            while not stop and time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.02)
            queued, self._drain_queue = self._drain_queue, None
            if queued:
                from . import convert as cv
                self._answer(max(queued, key=cv.header_ns))
        while not stop:
            ex.spin_once(timeout_sec=0.1)
        return 0

    def close(self):
        if getattr(self, 'ex', None) is not None:
            self.ex.shutdown(timeout_sec=0)
