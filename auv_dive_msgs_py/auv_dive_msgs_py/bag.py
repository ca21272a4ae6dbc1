"""rosbag2-layout MCAP bags (SPEC s5), written with the ``mcap`` library.

Layout, as rosbag2 Jazzy with the MCAP storage plugin writes it::

    <bag>/metadata.yaml        rosbag2_bagfile_information, version 9
    <bag>/<bag>_0.mcap         profile 'ros2'

Each topic has a Schema (name = ROS type, encoding 'ros2msg', data = the
complete message definition assembled exactly as rosbag2's
LocalMessageDefinitionSource does) and a Channel (message_encoding 'cdr',
metadata 'offered_qos_profiles' = the YAML rosbag2 writes, 'topic_type_hash'
= the RIHS01 hash).  log_time is the receive time (sim time under lockstep),
publish_time the send time.  At close an MCAP Metadata record 'rosbag2' with
key 'serialized_metadata' (the bag metadata as YAML, as
rosbag2_storage_mcap's update_metadata writes it) is added, then the summary
and footer, then metadata.yaml.

Crash safety: messages go into zstd-compressed chunks of ``chunk_size``
uncompressed bytes (default 128 KiB).  A chunk is on disk as soon as it is
full, so a process killed without close() loses at most the open chunk:
about 0.5 s of a 100 Hz run with all SPEC s4 topics (~250 kB/s of CDR).
Smaller chunks lose less but compress worse and add per-chunk index records;
measured on a 60 s, 100 Hz run: 57 kB/s at 32 KiB, 51 kB/s at 128 KiB,
50.6 kB/s at 1 MiB (the uncompressed message index, 16 B per message, is
~14 kB/s of that).  Readers here fall back to a linear scan that stops at the
first incomplete record, so such a file still gives every complete chunk.

Message bytes are stored as canonical CDR (:func:`canonical_cdr`): rclpy's
serialize_message leaves padding uninitialised and can overstate the length.
"""
from __future__ import annotations

import json
import os
import re
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterable, Iterator, List, Optional, Sequence, Tuple, Union

from .contract import LOCKSTEP_QOS, TOPICS, QosSpec, split_type, type_class
from .errors import BadInput

MCAP_MAGIC = b'\x89MCAP0\r\n'
ROS_DISTRO = 'jazzy'
METADATA_VERSION = 9
DEFAULT_CHUNK_SIZE = 128 * 1024
_DELIM = '=' * 80 + '\n'
_MAX_DEPTH = 50  # rosbag2's recursion limit for definition dependencies

# RMW_DURATION_INFINITE as rosbag2 writes it (what Fast DDS reports for an
# unset deadline / lifespan / lease duration).
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}


def _version() -> str:
    try:
        from importlib.metadata import version
        return version('auv_dive_msgs_py')
    except Exception:  # pragma: no cover - not installed as a distribution
        return '0.1.0'


def library_string() -> str:
    from mcap.writer import LIBRARY_IDENTIFIER
    return f'auv_dive_msgs_py/{_version()} (AUV dive SIL recorder); {LIBRARY_IDENTIFIER}'


# --- message definitions and type hashes --------------------------------------
def _share_dirs(pkg: str) -> List[Path]:
    """share/<pkg> under every AMENT_PREFIX_PATH entry (ament index order), venv last."""
    from .ros_env import ensure_ros_env
    ensure_ros_env()
    out = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]:
        if prefix:
            d = Path(prefix) / 'share' / pkg
            if d.is_dir() and d not in out:
                out.append(d)
    return out


_PKG_TYPE_RE = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$')
# Field types in .msg text, the regex rosbag2 uses ("foo_msgs/Bar" in "foo_msgs/Bar[] bar").
_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset(('bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8',
                         'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'))


def _msg_file(type_name: str, ext: str) -> Path:
    m = _PKG_TYPE_RE.match(type_name)
    if not m:
        raise BadInput(f'message type {type_name!r} is not of the form pkg/msg/Type')
    pkg, name = m.group(1), m.group(2)
    for share in _share_dirs(pkg):
        p = share / 'msg' / f'{name}{ext}'
        if p.is_file():
            return p
    raise BadInput(f'no {ext} definition of {type_name!r} under AMENT_PREFIX_PATH')


def _msg_dependencies(text: str, pkg: str) -> List[str]:
    deps = set()
    for m in _FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if '/' in t else f'{pkg}/{t}')
    return sorted(deps)  # rosbag2 keeps them in a std::set: byte-wise sorted


_DEF_CACHE: Dict[str, str] = {}


def message_definition(type_str: str) -> str:
    """Complete 'ros2msg' definition of ``type_str`` as rosbag2 Jazzy stores it.

    The type's .msg text, then depth-first for each dependency (sorted by
    name, each once per definition) a newline, a line of 80 '=', a line
    'MSG: <dependency as written in the field, e.g. std_msgs/Header>' and the
    dependency's own text, recursively.
    """
    if type_str in _DEF_CACHE:
        return _DEF_CACHE[type_str]
    seen = set()
    texts: Dict[str, Tuple[str, str]] = {}

    def load(name: str) -> Tuple[str, List[str]]:
        if name not in texts:
            text = _msg_file(name, '.msg').read_text(encoding='utf-8')
            texts[name] = (text, _msg_dependencies(text, _PKG_TYPE_RE.match(name).group(1)))
        return texts[name]

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BadInput(f'definition of {type_str!r} nests deeper than {_MAX_DEPTH}')
        text, deps = load(name)
        out = [text]
        for d in deps:
            if d not in seen:
                seen.add(d)
                out.append('\n' + _DELIM + f'MSG: {d}\n' + append(d, depth - 1))
        return ''.join(out)

    split_type(type_str)
    full = append(type_str, _MAX_DEPTH)
    _DEF_CACHE[type_str] = full
    return full


def type_hash(type_str: str) -> str:
    """'RIHS01_...' of ``type_str`` from share/<pkg>/msg/<Type>.json (rosidl's type description)."""
    pkg, kind, name = split_type(type_str)
    full = f'{pkg}/{kind}/{name}'
    p = _msg_file(full, '.json')
    data = json.loads(p.read_text(encoding='utf-8'))
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == full:
            return entry['hash_string']
    raise BadInput(f'{p} has no type hash for {full}')


# --- canonical CDR ---------------------------------------------------------------
# rclpy.serialization.serialize_message (rmw_fastrtps rmw_serialize) sizes the
# buffer by Fast CDR's *estimate*, leaves alignment padding uninitialised and
# reports the estimate as the length: a JointState with empty velocity/effort
# comes out 8 bytes long of garbage (rosbags then refuses it: "CDR message size
# mismatch"), and padding bytes differ from run to run.  canonical_cdr walks
# the bytes with the .msg definition and returns the same values with zero
# padding and the true length, so bags are readable everywhere and
# byte-identical for identical data.

_PRIM_SIZE = {'bool': 1, 'byte': 1, 'char': 1, 'int8': 1, 'uint8': 1, 'int16': 2, 'uint16': 2,
              'int32': 4, 'uint32': 4, 'float32': 4, 'int64': 8, 'uint64': 8, 'float64': 8}
_ARRAY_RE = re.compile(r'^([^\[]+)(?:\[(<=)?(\d*)\])?$')
_PLAN_CACHE: Dict[str, list] = {}


def _parse_fields(type_name: str) -> List[Tuple[str, Optional[str], int]]:
    """(base type, array kind None|'fixed'|'seq', fixed length) per field of a .msg."""
    text = _msg_file(type_name, '.msg').read_text(encoding='utf-8')
    pkg = _PKG_TYPE_RE.match(type_name).group(1)
    fields = []
    for line in text.splitlines():
        tokens = line.split('#', 1)[0].split()
        if len(tokens) < 2 or '=' in tokens[1] or (len(tokens) > 2 and tokens[2].startswith('=')):
            continue  # blank, comment or constant
        m = _ARRAY_RE.match(tokens[0])
        if not m:
            raise BadInput(f'cannot parse field type {tokens[0]!r} in {type_name}')
        base = re.sub(r'<=\d+$', '', m.group(1))  # bounded string
        if m.group(0).endswith(']'):
            kind = 'seq' if (m.group(2) or not m.group(3)) else 'fixed'
        else:
            kind = None
        if base not in _PRIM_SIZE and base != 'string':
            if base == 'wstring':
                raise BadInput(f'{type_name}: wstring fields are not supported')
            base = base if '/' in base else f'{pkg}/{base}'
        fields.append((base, kind, int(m.group(3) or 0)))
    return fields


def _plan(type_name: str) -> list:
    """Flat ops for one message: ('p', align, nbytes) | ('s',) | ('q', elem_plan_or_prim)."""
    if type_name in _PLAN_CACHE:
        return _PLAN_CACHE[type_name]
    ops: list = []

    def prim(size: int, n: int):
        if n:
            _extend_prim(ops, ('p', size, size * n))

    fields = _parse_fields(type_name)
    if not fields:
        prim(1, 1)  # ROS 2 serialises an empty message as one uint8
    for base, kind, n in fields:
        if kind == 'seq':
            elem = ('prim', _PRIM_SIZE[base]) if base in _PRIM_SIZE else (
                ('str',) if base == 'string' else ('msg', _plan(base)))
            ops.append(('q', elem))
            continue
        count = n if kind == 'fixed' else 1
        if base in _PRIM_SIZE:
            prim(_PRIM_SIZE[base], count)
        elif base == 'string':
            ops.extend([('s',)] * count)
        else:
            sub = _plan(base)
            for _ in range(count):
                for op in sub:
                    if op[0] == 'p':
                        _extend_prim(ops, op)
                    else:
                        ops.append(op)
    _PLAN_CACHE[type_name] = ops
    return ops


def _extend_prim(ops: list, op) -> None:
    """Append a primitive block, merged into the previous one when it is sure
    to start aligned (its alignment divides the previous block's alignment and
    length), so there can be no padding between them."""
    _, a2, n2 = op
    if ops and ops[-1][0] == 'p':
        _, a1, n1 = ops[-1]
        if a2 <= a1 and n1 % a2 == 0:
            ops[-1] = ('p', a1, n1 + n2)
            return
    ops.append(op)


class _CdrWalk:
    __slots__ = ('src', 'pos', 'out', 'u32')

    def __init__(self, src: bytes, little: bool):
        import struct
        self.src, self.pos, self.out = src, 0, bytearray()
        self.u32 = struct.Struct('<I' if little else '>I').unpack_from

    def align(self, a: int) -> None:
        pad = (-self.pos) % a
        if pad:
            self.pos += pad
            self.out += b'\0' * pad

    def copy(self, n: int) -> None:
        end = self.pos + n
        if end > len(self.src):
            raise IndexError
        self.out += self.src[self.pos:end]
        self.pos = end

    def count(self) -> int:
        self.align(4)
        (n,) = self.u32(self.src, self.pos)
        self.copy(4)
        return n

    def run(self, ops: list) -> None:
        for op in ops:
            kind = op[0]
            if kind == 'p':
                self.align(op[1])
                self.copy(op[2])
            elif kind == 's':
                self.copy(self.count())
            else:
                n = self.count()
                elem = op[1]
                if n > len(self.src):
                    raise IndexError
                if elem[0] == 'prim':
                    if n:
                        self.align(elem[1])
                        self.copy(elem[1] * n)
                elif elem[0] == 'str':
                    for _ in range(n):
                        self.copy(self.count())
                else:
                    for _ in range(n):
                        self.run(elem[1])


def canonical_cdr(type_str: str, data) -> bytes:
    """``data`` (CDR of ``type_str``) with zeroed padding and its true length."""
    pkg, kind, name = split_type(type_str)
    ops = _plan(f'{pkg}/{kind}/{name}')
    raw = bytes(data)
    if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
        raise BadInput(f'{type_str} message is not plain CDR (encapsulation {raw[:4].hex()})')
    w = _CdrWalk(raw[4:], little=raw[1] == 1)
    try:
        w.run(ops)
    except Exception as e:  # IndexError / struct.error on a short or corrupt buffer
        raise BadInput(f'{type_str} message of {len(raw)} bytes is malformed CDR '
                       f'({type(e).__name__})') from None
    return raw[:2] + b'\0\0' + bytes(w.out)


# --- YAML in the layout yaml-cpp (rosbag2) emits -----------------------------------
_PLAIN_RE = re.compile(r'^[A-Za-z_/][A-Za-z0-9_/.\-]*$')
_YAML_WORDS = frozenset(('true', 'false', 'yes', 'no', 'on', 'off', 'null', 'y', 'n', '~'))


def _scalar(v) -> str:
    if v is None:
        return '~'
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    s = str(v)
    if _PLAIN_RE.match(s) and s.lower() not in _YAML_WORDS:
        return s
    return json.dumps(s)  # a double-quoted JSON string is a valid YAML scalar


def _emit(node, indent: int) -> List[str]:
    """Block-style lines of a dict/list at ``indent`` spaces (yaml-cpp layout:
    nested maps and sequences indented by 2, first key of a sequence item on
    the dash line)."""
    pad = ' ' * indent
    lines: List[str] = []
    if isinstance(node, dict):
        for key, v in node.items():
            k = _scalar(str(key))
            if isinstance(v, (dict, list)) and v:
                lines.append(f'{pad}{k}:')
                lines.extend(_emit(v, indent + 2))
            elif isinstance(v, dict):
                lines.append(f'{pad}{k}: ~')        # yaml-cpp: empty map node is null
            elif isinstance(v, list):
                lines.append(f'{pad}{k}: []')
            else:
                lines.append(f'{pad}{k}: {_scalar(v)}')
    else:
        for item in node:
            if isinstance(item, (dict, list)) and item:
                sub = _emit(item, indent + 2)
                sub[0] = pad + '- ' + sub[0][indent + 2:]
                lines.extend(sub)
            else:
                lines.append(f'{pad}- {_scalar(item)}')
    return lines


def dump_yaml(node) -> str:
    """YAML text of ``node`` without trailing newline (like YAML::Dump)."""
    return '\n'.join(_emit(node, 0))


def qos_dict(q: QosSpec) -> dict:
    """One offered QoS profile in rosbag2 metadata v9 form (policy names as strings)."""
    return {
        'history': q.history,
        'depth': int(q.depth),
        'reliability': q.reliability,
        'durability': q.durability,
        'deadline': dict(_INFINITE),
        'lifespan': dict(_INFINITE),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(_INFINITE),
        'avoid_ros_namespace_conventions': False,
    }


def offered_qos_profiles_yaml(qos: Sequence[QosSpec]) -> str:
    """The channel metadata string rosbag2_storage_mcap writes (serialize_rclcpp_qos_vector, v9)."""
    return dump_yaml([qos_dict(q) for q in qos])


# --- writer ----------------------------------------------------------------------------
@dataclass
class _Topic:
    name: str
    type: str
    qos: List[QosSpec]
    hash: str
    channel_id: int
    count: int = 0
    seq: int = 0


@dataclass
class _Stats:
    count: int = 0
    start: Optional[int] = None
    end: Optional[int] = None
    topics: Dict[str, _Topic] = field(default_factory=dict)


def _compression(name: str):
    from mcap.writer import CompressionType
    table = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
             'none': CompressionType.NONE, '': CompressionType.NONE}
    try:
        return table[str(name).lower()]
    except KeyError:
        raise BadInput(f'compression {name!r} is not one of zstd, lz4, none') from None


class BagWriter:
    """Write a rosbag2 (Jazzy, metadata v9) bag with one MCAP file.

    ``BagWriter(bag_dir)`` creates ``bag_dir`` (parents too) or uses it if it
    exists and is empty; an existing non-empty directory, a file in the way
    or an unwritable location raise BadInput here, not at close.
    Messages are stored as canonical CDR (zero padding, true length) unless
    ``canonicalize=False``.  Thread-safe; ``close()`` is idempotent and safe
    to call from a signal handler (if the signal lands inside ``write()`` on
    the same thread, the close runs as soon as that write returns, also when
    the handler then raises SystemExit).  ``fsync`` makes flush() and close()
    wait for the disk.
    """

    def __init__(self, bag_dir: Union[str, os.PathLike], compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 custom_data: Optional[Dict[str, str]] = None, fsync: bool = True,
                 canonicalize: bool = True):
        from mcap.writer import Writer
        self.bag_dir = Path(bag_dir)
        comp = _compression(compression)
        if int(chunk_size) < 1024:
            raise BadInput(f'chunk_size {chunk_size!r} is below 1024 bytes')
        name = self.bag_dir.name
        if not name or name in ('.', '..'):
            raise BadInput(f'bag directory {str(bag_dir)!r} has no usable name')
        created = False
        if self.bag_dir.exists() or self.bag_dir.is_symlink():
            if not self.bag_dir.is_dir():
                raise BadInput(f'bag path {str(self.bag_dir)!r} exists and is not a directory')
            if any(self.bag_dir.iterdir()):
                raise BadInput(f'bag directory {str(self.bag_dir)!r} exists and is not empty')
        else:
            try:
                self.bag_dir.mkdir(parents=True)
                created = True
            except OSError as e:
                raise BadInput(f'cannot create bag directory {str(self.bag_dir)!r}: '
                               f'{e.strerror or e}') from None
        self.file_name = f'{name}_0.mcap'
        self.mcap_path = self.bag_dir / self.file_name
        try:
            self._f = open(self.mcap_path, 'xb')
        except OSError as e:
            if created:
                _rmdir_quiet(self.bag_dir)
            raise BadInput(f'cannot write {str(self.mcap_path)!r}: {e.strerror or e}') from None
        self._writer = Writer(self._f, chunk_size=int(chunk_size), compression=comp)
        self._writer.start(profile='ros2', library=library_string())
        self._f.flush()
        self._flushed_pos = self._f.tell()
        self._schemas: Dict[str, int] = {}
        self._stats = _Stats()
        self._custom = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._fsync = fsync
        self._canonical = canonicalize
        self._lock = threading.RLock()
        self._busy = 0              # write() nesting on the lock-owning thread
        self._close_pending = False
        self.closed = False

    # -- context manager
    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- topics
    def add_topic(self, name: str, type_str: Optional[str] = None,
                  qos: Union[None, QosSpec, Sequence[QosSpec]] = None) -> int:
        """Register a topic (schema once per type, one channel per topic).

        type_str and qos default to the SPEC s4 contract for contract topics.
        Re-adding a topic with the same type is a no-op.
        """
        with self._lock:
            self._check_open()
            if type_str is None:
                if name not in TOPICS:
                    raise BadInput(f'topic {name!r} is not in the contract: give its type')
                type_str = TOPICS[name].type
            pkg, kind, tname = split_type(type_str)
            type_str = f'{pkg}/{kind}/{tname}'
            old = self._stats.topics.get(name)
            if old is not None:
                if old.type != type_str:
                    raise BadInput(f'topic {name!r} already recorded as {old.type}, not {type_str}')
                return old.channel_id
            if qos is None:
                qos_list = [TOPICS[name].qos if name in TOPICS else LOCKSTEP_QOS]
            elif isinstance(qos, QosSpec):
                qos_list = [qos]
            else:
                qos_list = list(qos)
            thash = type_hash(type_str)
            if type_str not in self._schemas:
                self._schemas[type_str] = self._writer.register_schema(
                    name=type_str, encoding='ros2msg',
                    data=message_definition(type_str).encode('utf-8'))
            cid = self._writer.register_channel(
                topic=name, message_encoding='cdr', schema_id=self._schemas[type_str],
                metadata={'offered_qos_profiles': offered_qos_profiles_yaml(qos_list),
                          'topic_type_hash': thash})
            self._stats.topics[name] = _Topic(name, type_str, qos_list, thash, cid)
            return cid

    # -- messages
    def write(self, topic: str, cdr_bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """Append one CDR-serialised message (raw bytes from rclpy's
        serialize_message or a ``raw=True`` subscription).

        The bytes are stored canonicalised (see :func:`canonical_cdr`; BadInput
        if they do not parse as the topic's type).  A contract topic not yet
        added is added with its contract type and QoS.
        """
        with self._lock:
            self._check_open()
            self._busy += 1
            try:
                t = self._stats.topics.get(topic)
                if t is None:
                    self.add_topic(topic)
                    t = self._stats.topics[topic]
                log_time_ns = int(log_time_ns)
                pub = log_time_ns if publish_time_ns is None else int(publish_time_ns)
                if log_time_ns < 0 or pub < 0:
                    raise BadInput(f'negative time stamp on {topic}: '
                                   f'log {log_time_ns}, publish {pub}')
                data = canonical_cdr(t.type, cdr_bytes) if self._canonical else bytes(cdr_bytes)
                t.seq += 1
                self._writer.add_message(channel_id=t.channel_id, log_time=log_time_ns,
                                         data=data, publish_time=pub, sequence=t.seq)
                pos = self._f.tell()
                if pos != self._flushed_pos:
                    # the mcap writer only touches the stream when it closes a
                    # chunk: hand the chunk to the OS now, so a killed process
                    # loses the open chunk only, not Python's buffer too
                    self._f.flush()
                    self._flushed_pos = pos
                t.count += 1
                s = self._stats
                s.count += 1
                s.start = log_time_ns if s.start is None else min(s.start, log_time_ns)
                s.end = log_time_ns if s.end is None else max(s.end, log_time_ns)
            finally:
                self._busy -= 1
                # a close() deferred by a signal handler runs now, also when the
                # handler went on to raise SystemExit / KeyboardInterrupt
                if self._close_pending and self._busy == 0:
                    self._close_pending = False
                    self.close()

    def write_message(self, topic: str, msg, log_time_ns: int,
                      publish_time_ns: Optional[int] = None) -> None:
        """Serialise ``msg`` with rclpy and write it."""
        from rclpy.serialization import serialize_message
        self.write(topic, serialize_message(msg), log_time_ns, publish_time_ns)

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Add an MCAP Metadata record (str -> str map), e.g. the run's scenario.

        Written at once outside the chunks, so it survives a cut-short file;
        'rosbag2' is reserved for the record close() writes.
        """
        with self._lock:
            self._check_open()
            if name == 'rosbag2':
                raise BadInput("metadata record name 'rosbag2' is reserved for the bag metadata")
            if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
                raise BadInput(f'metadata record {name!r}: keys and values must be strings')
            self._writer.add_metadata(str(name), dict(data))
            self._f.flush()
            self._flushed_pos = self._f.tell()

    def flush(self) -> None:
        """Close the open chunk and push everything to the OS (and disk if fsync)."""
        with self._lock:
            if self.closed:
                return
            self._writer.flush()
            self._f.flush()
            self._flushed_pos = self._f.tell()
            if self._fsync:
                os.fsync(self._f.fileno())

    @property
    def message_count(self) -> int:
        return self._stats.count

    def counts(self) -> Dict[str, int]:
        return {n: t.count for n, t in self._stats.topics.items()}

    # -- metadata
    def metadata(self) -> dict:
        """The rosbag2_bagfile_information mapping (version 9) for what was written."""
        s = self._stats
        start = s.start or 0
        dur = (s.end - s.start) if s.count else 0
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': dur},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': s.count,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': t.name,
                    'type': t.type,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': [qos_dict(q) for q in t.qos],
                    'type_description_hash': t.hash},
                 'message_count': t.count}
                for t in s.topics.values()],
            # rosbag2_compression fields: empty, the MCAP chunks carry the zstd compression
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [{'path': self.file_name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': dur},
                       'message_count': s.count}],
            'custom_data': dict(self._custom),
            'ros_distro': ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the MCAP (rosbag2 metadata record, summary, footer) and write
        metadata.yaml.  Idempotent."""
        if self.closed:
            return
        if not self._lock.acquire(blocking=True):  # pragma: no cover
            return
        try:
            if self.closed:
                return
            if self._busy:
                # Re-entered from a signal handler in the middle of write():
                # finishing now would corrupt the record being built.
                self._close_pending = True
                return
            meta = self.metadata()
            self._writer.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(meta)})
            self._writer.finish()
            self._f.flush()
            if self._fsync:
                os.fsync(self._f.fileno())
            self._f.close()
            text = dump_yaml({'rosbag2_bagfile_information': meta}) + '\n'
            tmp = self.bag_dir / '.metadata.yaml.tmp'
            tmp.write_text(text, encoding='utf-8')
            os.replace(tmp, self.bag_dir / 'metadata.yaml')
            self.closed = True
        finally:
            self._lock.release()

    def _check_open(self) -> None:
        if self.closed:
            raise BadInput(f'bag {str(self.bag_dir)!r} is already closed')


def _rmdir_quiet(p: Path) -> None:
    try:
        p.rmdir()
    except OSError:
        pass


# --- reading -------------------------------------------------------------------------
def _load_metadata(bag: Path) -> Optional[dict]:
    p = bag / 'metadata.yaml'
    if not p.is_file():
        return None
    import yaml
    try:
        doc = yaml.safe_load(p.read_text(encoding='utf-8'))
        return doc['rosbag2_bagfile_information']
    except Exception as e:
        raise BadInput(f'{p} is not rosbag2 metadata: {type(e).__name__}') from None


def _mcap_files(bag_dir) -> Tuple[Path, List[Path], Optional[dict]]:
    bag = Path(bag_dir)
    if bag.is_file():
        return bag.parent, [bag], None
    if not bag.is_dir():
        raise BadInput(f'no such bag directory or file: {str(bag)!r}')
    meta = _load_metadata(bag)
    files: List[Path] = []
    if meta is not None:
        files = [bag / r for r in meta.get('relative_file_paths', []) if (bag / r).is_file()]
    if not files:
        files = sorted(bag.glob('*.mcap'))
    if not files:
        raise BadInput(f'no .mcap file in {str(bag)!r}')
    return bag, files, meta


def _check_magic(path: Path, f) -> None:
    head = f.read(len(MCAP_MAGIC))
    f.seek(0)
    if head != MCAP_MAGIC:
        raise BadInput(f'{str(path)!r} is not an MCAP file')


def _complete_summary(f):
    """The file's Summary if it ends with a valid footer and indexed summary, else None."""
    from mcap.reader import SeekingReader
    try:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        if size < 2 * len(MCAP_MAGIC) + 30:
            return None
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            return None
        f.seek(0)
        summary = SeekingReader(f).get_summary()
        if summary is None or summary.statistics is None:
            return None
        return summary
    except Exception:  # any parse error at the tail means there is no usable summary
        return None
    finally:
        f.seek(0)


def _linear_records(f) -> Iterator[Tuple]:
    """('msg', schema, channel, message) and ('meta', metadata) in file order, up
    to the first incomplete or corrupt record (cut-short files).  Chunk CRCs
    are checked, so a chunk damaged by the cut is not half-read."""
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    schemas: Dict[int, object] = {}
    channels: Dict[int, object] = {}
    it = iter(StreamReader(f, validate_crcs=True).records)
    while True:
        try:
            rec = next(it)
        except StopIteration:
            return
        except Exception:  # truncated / corrupt tail: keep what was complete
            return
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            if ch is None:
                return  # a message without its channel: nothing after it is trustworthy
            yield 'msg', schemas.get(ch.schema_id), ch, rec
        elif isinstance(rec, Metadata):
            yield 'meta', rec


def _linear_messages(f, topics) -> Iterator[Tuple]:
    for item in _linear_records(f):
        if item[0] == 'msg' and (topics is None or item[2].topic in topics):
            yield item[1:]


def _topics_arg(topics) -> Optional[List[str]]:
    if topics is None:
        return None
    if isinstance(topics, str):
        return [topics]
    return list(topics)


def read_bag(bag_dir, topics: Optional[Iterable[str]] = None
             ) -> Iterator[Tuple[str, str, int, int, bytes]]:
    """Yield (topic, type_str, log_time_ns, publish_time_ns, cdr_bytes).

    A complete file is read through its index in log-time order; a file
    without footer/summary (cut short) is scanned linearly in file order and
    yields every message of every complete chunk.
    """
    from mcap.reader import SeekingReader
    _, files, _ = _mcap_files(bag_dir)
    topics = _topics_arg(topics)
    for path in files:
        with open(path, 'rb') as f:
            _check_magic(path, f)
            summary = _complete_summary(f)
            if summary is not None:
                source = SeekingReader(f).iter_messages(topics=topics, log_time_order=True)
            else:
                source = _linear_messages(f, topics)
            for schema, channel, msg in source:
                yield (channel.topic, schema.name if schema else '', msg.log_time,
                       msg.publish_time, bytes(msg.data))


def read_messages(bag_dir, topics: Optional[Iterable[str]] = None) -> Iterator[Tuple]:
    """Like read_bag, with the message deserialised by rclpy:
    (topic, type_str, log_time_ns, publish_time_ns, msg)."""
    from rclpy.serialization import deserialize_message
    classes: Dict[str, type] = {}
    for topic, tstr, lt, pt, data in read_bag(bag_dir, topics):
        cls = classes.get(tstr)
        if cls is None:
            cls = classes[tstr] = type_class(tstr)
        yield topic, tstr, lt, pt, deserialize_message(data, cls)


def bag_summary(bag_dir) -> dict:
    """What a bag holds, and whether it was cut short.

    Keys: path, files, metadata_present, has_summary (footer + index),
    rosbag2_record ('rosbag2' MCAP metadata record found), metadata_records
    ({name: {key: value}} of every MCAP metadata record), truncated (no
    metadata.yaml, or an MCAP without a valid footer/summary), profile,
    library, message_count, start_ns, end_ns, duration_ns, and topics
    {name: {type, count, offered_qos_profiles, topic_type_hash}}.  For a
    cut-short file the counts are those of the complete chunks.
    """
    from mcap.reader import SeekingReader
    bag, files, meta = _mcap_files(bag_dir)
    out = {'path': str(bag), 'files': [p.name for p in files],
           'metadata_present': meta is not None, 'has_summary': True,
           'rosbag2_record': False, 'profile': None, 'library': None}
    topics: Dict[str, dict] = {}
    records: Dict[str, Dict[str, str]] = {}
    count, start, end = 0, None, None
    for path in files:
        with open(path, 'rb') as f:
            _check_magic(path, f)
            try:
                header = SeekingReader(f).get_header()
                out['profile'], out['library'] = header.profile, header.library
            except Exception:
                raise BadInput(f'{str(path)!r} has no readable MCAP header') from None
            summary = _complete_summary(f)
            if summary is not None:
                st = summary.statistics
                for cid, ch in summary.channels.items():
                    sch = summary.schemas.get(ch.schema_id)
                    d = topics.setdefault(ch.topic, {
                        'type': sch.name if sch else '', 'count': 0,
                        'offered_qos_profiles': ch.metadata.get('offered_qos_profiles'),
                        'topic_type_hash': ch.metadata.get('topic_type_hash')})
                    d['count'] += st.channel_message_counts.get(cid, 0)
                if st.message_count:
                    count += st.message_count
                    t0 = st.message_start_time
                    start = t0 if start is None else min(start, t0)
                    end = st.message_end_time if end is None else max(end, st.message_end_time)
                for m in SeekingReader(f).iter_metadata():
                    records.setdefault(m.name, dict(m.metadata))
            else:
                out['has_summary'] = False
                for item in _linear_records(f):
                    if item[0] == 'meta':
                        records.setdefault(item[1].name, dict(item[1].metadata))
                        continue
                    _, schema, ch, msg = item
                    d = topics.setdefault(ch.topic, {
                        'type': schema.name if schema else '', 'count': 0,
                        'offered_qos_profiles': ch.metadata.get('offered_qos_profiles'),
                        'topic_type_hash': ch.metadata.get('topic_type_hash')})
                    d['count'] += 1
                    count += 1
                    start = msg.log_time if start is None else min(start, msg.log_time)
                    end = msg.log_time if end is None else max(end, msg.log_time)
    out['rosbag2_record'] = 'rosbag2' in records
    out.update({
        'metadata_records': records,
        'truncated': (meta is None) or not out['has_summary'],
        'message_count': count, 'start_ns': start, 'end_ns': end,
        'duration_ns': (end - start) if count else 0, 'topics': topics,
    })
    return out
