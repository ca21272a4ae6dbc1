"""The live bridge's logic without rclpy or a socket server: checks, channels, clocks.

* ``check_port`` / ``check_host`` / ``check_rate``: the user's numbers, BadInput (one line)
  when out of range; ``check_port_free``: BadInput when something already listens there.
* ``channel_table``: one ``ChannelSpec`` per topic: schema name = the ROS type, schema
  encoding 'ros2msg', schema text = the complete message definition exactly as the bags
  carry it (``auv_dive_msgs_py.serial.msgdefs.message_definition``), message encoding 'cdr' (the
  bytes the nodes publish, passed through untouched).
* ``LogClock``: the log time of a message on the run's clock: under ``use_sim_time`` the
  latest /clock received (a lockstep run's sample instants, as the recorder logs them),
  else the system clock.
* ``Pacer``: when (wall clock) a bag message of log time t is due at R x real time.
* ``Retransmissions``: a message byte-identical to the previous one on its topic is a
  lockstep retransmission (see sim_node) and is not served twice.
* ``LIMITS_TOPIC``: one channel the bridge adds (JSON, no DDS topic): the run's elevator
  angle limit +-delta_max (deg) and its slew-rate limit, so a plot can draw them beside
  the command; sent at t = 0 and every ``LIMITS_PERIOD_NS`` of the run's clock.
"""
from __future__ import annotations

import errno
import math
import socket
from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional

from auv_dive_msgs_py.scenario.errors import BadInput

#: Foxglove's default connection string is ws://localhost:8765.
DEFAULT_PORT = 8765
#: Loopback only unless asked: the stream carries the whole run.
DEFAULT_HOST = '127.0.0.1'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'


def check_port(port, name: str = 'port') -> int:
    """``port`` as an int in 1..65535, or BadInput naming ``name`` and the value."""
    if isinstance(port, bool):
        raise BadInput(f'{name} must be an integer in 1..65535, got {port!r}')
    try:
        p = int(str(port).strip()) if isinstance(port, str) else int(port)
        if isinstance(port, float) and not port.is_integer():
            raise ValueError
    except (TypeError, ValueError, OverflowError):
        raise BadInput(f'{name} must be an integer in 1..65535, got {port!r}') from None
    if not 1 <= p <= 65535:
        raise BadInput(f'{name} {p} is out of range (1..65535)')
    return p


def check_host(host) -> str:
    """A non-empty host name or address to listen on, or BadInput."""
    h = '' if host is None else str(host).strip()
    if not h:
        raise BadInput('host must be a host name or address, got an empty string')
    return h


def check_rate(rate, name: str = '--rate') -> float:
    """A positive finite playback rate (x real time), or BadInput."""
    try:
        r = float(rate)
    except (TypeError, ValueError):
        raise BadInput(f'{name} must be a number > 0, got {rate!r}') from None
    if isinstance(rate, bool) or not math.isfinite(r) or r <= 0:
        raise BadInput(f'{name} must be a finite number > 0, got {rate!r}')
    return r


def port_in_use_line(host: str, port: int, what: str = 'port') -> str:
    return f'{what} {port} on {host} is in use (choose another, e.g. --port {port + 1 if port < 65535 else 8765})'


def check_port_free(host: str, port: int, what: str = 'port') -> None:
    """BadInput if ``host:port`` cannot be bound now (in use, or an address not of this machine).

    SO_REUSEADDR as the server's own listener: a socket in TIME_WAIT is no obstacle, a
    listening one is."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise BadInput(f'host {host!r}: {e.strerror or e}') from None
    fam, _, _, _, addr = infos[0]
    s = socket.socket(fam, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(addr)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise BadInput(port_in_use_line(host, port, what)) from None
        raise BadInput(f'cannot listen on {host}:{port}: {e.strerror or e}') from None
    finally:
        s.close()


@dataclass(frozen=True)
class ChannelSpec:
    """One served topic: what the Foxglove server advertises for it."""
    topic: str
    schema_name: str            # the ROS type, 'pkg/msg/Type'
    schema_text: str            # the complete ros2msg definition (as in the bag's Schema record)
    schema_encoding: str = SCHEMA_ENCODING
    message_encoding: str = MESSAGE_ENCODING


def channel_table(topics: Optional[Dict[str, str]] = None) -> List[ChannelSpec]:
    """ChannelSpecs of ``topics`` ({topic: ROS type}; default every SPEC s4 contract topic)."""
    from auv_dive_msgs_py.interface import contract as C
    from auv_dive_msgs_py.serial.msgdefs import message_definition

    if topics is None:
        topics = {t: spec.type for t, spec in C.TOPICS.items()}
    return [ChannelSpec(t, typ, message_definition(typ)) for t, typ in topics.items()]


#: How far ahead of the latest /clock a sample's own stamp may set its log time
#: (``LogClock.message_ns``): ten 10 ms steps; a stamp further ahead gets the clock.
STAMP_LEAD_NS = 100_000_000


class LogClock:
    """Log time (ns) of a message on the run's clock.

    ``sim_time``: the latest /clock value given to ``on_clock`` (never going back), 0
    before the first; else the system clock's ``time.time_ns()``."""

    def __init__(self, sim_time: bool):
        self.sim_time = bool(sim_time)
        self.sim_ns = 0

    def on_clock(self, t_ns: int) -> None:
        if t_ns > self.sim_ns:
            self.sim_ns = int(t_ns)

    def now_ns(self) -> int:
        if self.sim_time:
            return self.sim_ns
        import time
        return time.time_ns()

    def message_ns(self, stamp_ns: int | None) -> int:
        """Log time of a message stamped ``stamp_ns`` (None: no stamp): ``now_ns``, or under
        sim time the stamp when it is ahead by at most STAMP_LEAD_NS (a sample's message taken
        before that sample's /clock; a foreign stamp cannot move it far).  The clock is not moved."""
        now = self.now_ns()
        if self.sim_time and stamp_ns is not None and now < stamp_ns <= now + STAMP_LEAD_NS:
            return int(stamp_ns)
        return now


class Pacer:
    """Wall time (s, any monotonic clock) when a message of log time ``t_ns`` is due.

    The first message fixes the origin: due(t) = wall0 + (t - t0) / (rate * 1e9)."""

    def __init__(self, rate: float, wall0: float):
        self.rate = check_rate(rate, 'rate')
        self.wall0 = float(wall0)
        self.t0: Optional[int] = None

    def due(self, t_ns: int) -> float:
        if self.t0 is None:
            self.t0 = int(t_ns)
        return self.wall0 + (int(t_ns) - self.t0) / (self.rate * 1e9)


class Retransmissions:
    """``fresh(topic, data)``: False for a message byte-identical to the last one on its topic."""

    def __init__(self, topics: Iterable[str] = ()):
        self.last: Dict[str, bytes] = {t: b'' for t in topics}

    def fresh(self, topic: str, data: bytes) -> bool:
        if self.last.get(topic) == data:
            return False
        self.last[topic] = data
        return True


#: The bridge's own channel: the scenario's elevator limits (JSON), for the layout's elevator plot.
LIMITS_TOPIC = '/auv/live/limits'
LIMITS_PERIOD_NS = 1_000_000_000
LIMITS_SCHEMA = {
    'title': 'auv_dive/ElevatorLimits', 'type': 'object',
    'properties': {'delta_max_deg': {'type': 'number', 'description': 'elevator angle limit (+), deg'},
                   'delta_min_deg': {'type': 'number', 'description': 'elevator angle limit (-), deg'},
                   'rate_max_deg_s': {'type': 'number', 'description': 'elevator slew-rate limit, deg/s'}}}


def limits_message(delta_max_deg: float, rate_max_deg_s: float) -> bytes:
    """The JSON message of LIMITS_TOPIC."""
    import json
    return json.dumps({'delta_max_deg': float(delta_max_deg), 'delta_min_deg': -float(delta_max_deg),
                       'rate_max_deg_s': float(rate_max_deg_s)}).encode('utf-8')


class Every:
    """``due(t_ns)``: True at the first call and then once t has passed each further period."""

    def __init__(self, period_ns: int = LIMITS_PERIOD_NS):
        self.period = int(period_ns)
        self.next: Optional[int] = None

    def due(self, t_ns: int) -> bool:
        if self.next is None or t_ns >= self.next:
            self.next = (int(t_ns) // self.period + 1) * self.period
            return True
        return False
