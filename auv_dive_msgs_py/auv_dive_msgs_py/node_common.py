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

import os
import signal
import sys
from dataclasses import fields
from typing import Any, Callable, Dict, Optional

from .errors import BadInput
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
    desc = ParameterDescriptor(dynamic_typing=True)
    out = {}
    for name, default in spec.items():
        p = node.declare_parameter(name, default, desc)
        out[name] = p.value
    return out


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
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise BadInput(f'{name} must be a number, got {v!r}') from None
    if f != f or (positive and f <= 0):
        raise BadInput(f'{name} must be {"> 0" if positive else "a number"}, got {v!r}')
    return f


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
    """Parameter overrides given to the node that it did not declare (typos)."""
    over = getattr(node, '_parameter_overrides', {}) or {}
    return sorted(n for n in over if n not in known and n != 'use_sim_time')


def env_flag(name: str) -> bool:
    return os.environ.get(name, '') not in ('', '0', 'false', 'False')
