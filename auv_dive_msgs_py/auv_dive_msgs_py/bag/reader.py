"""Reading rosbag2 MCAP bags: messages, summaries, and a linear scan for files cut short."""
from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

from auv_dive_msgs_py.interface.contract import type_class
from auv_dive_msgs_py.scenario.errors import BadInput

from .damage import MAX_CHUNK_BYTES, CorruptBag, Damage, damage_errors, describe

MCAP_MAGIC = b'\x89MCAP0\r\n'


def _load_metadata(bag: Path, damage: List[Damage]) -> Optional[dict]:
    """The bag's rosbag2_bagfile_information, or None: absent, or unreadable (then a Damage says why,
    and the .mcap files are read without it)."""
    p = bag / 'metadata.yaml'
    if not p.is_file():
        return None
    import yaml
    try:
        doc = yaml.safe_load(p.read_bytes().decode('utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        damage.append(Damage(str(p), 'metadata', f'not rosbag2 metadata ({type(e).__name__})'))
        return None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    files = info.get('relative_file_paths', []) if isinstance(info, dict) else None
    if not isinstance(files, list) or not all(isinstance(r, str) for r in files):
        damage.append(Damage(str(p), 'metadata', 'not rosbag2 metadata (no rosbag2_bagfile_information '
                                                 'with relative_file_paths)'))
        return None
    return info


def _mcap_files(bag_dir, damage: List[Damage]) -> Tuple[Path, List[Path], Optional[dict]]:
    bag = Path(bag_dir)
    if bag.is_file():
        return bag.parent, [bag], None
    if not bag.is_dir():
        raise BadInput(f'no such bag directory or file: {str(bag)!r}')
    meta = _load_metadata(bag, damage)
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
    if not head:
        raise BadInput(f'{str(path)!r} is empty (0 bytes): nothing to read')
    if head != MCAP_MAGIC:
        raise BadInput(f'{str(path)!r} is not an MCAP file')


#: Footer record (opcode 1 + length 8 + summary_start 8 + summary_offset_start 8 + summary_crc 4) + magic.
_FOOTER_BYTES = 29


def _complete_summary(f, path=None, damage: Optional[List[Damage]] = None):
    """The file's Summary if it ends with a valid footer and an indexed summary whose CRC holds, else
    None.  A file ending in the magic whose summary is unreadable is damage (recorded in ``damage``);
    one without the magic at its end was cut short (the linear scan finds where)."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import SeekingReader
    from mcap.records import Footer
    try:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        if size < 2 * len(MCAP_MAGIC) + 30:
            return None
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            return None
        f.seek(size - len(MCAP_MAGIC) - _FOOTER_BYTES + 9)
        footer = Footer.read(ReadDataStream(f))
        crc_end = size - len(MCAP_MAGIC) - 4
        if footer.summary_start == 0 or not 0 < footer.summary_start < crc_end:
            what = 'has no summary section' if footer.summary_start == 0 else 'footer points outside the file'
            raise _SummaryDamage(what, footer.summary_start or None)
        if footer.summary_crc:
            f.seek(footer.summary_start)
            if zlib.crc32(f.read(crc_end - footer.summary_start)) != footer.summary_crc:
                raise _SummaryDamage('summary section fails its CRC', footer.summary_start)
        f.seek(0)
        summary = SeekingReader(f).get_summary()
        if summary is None or summary.statistics is None:
            raise _SummaryDamage('summary section has no statistics', footer.summary_start)
        return summary
    except _SummaryDamage as e:
        if damage is not None:
            damage.append(Damage(str(path), 'corrupt', e.what, e.offset))
        return None
    except damage_errors() as e:
        if damage is not None:
            damage.append(Damage(str(path), 'corrupt', f'unreadable summary section ({describe(e)})'))
        return None
    finally:
        f.seek(0)


class _SummaryDamage(Exception):
    def __init__(self, what: str, offset: Optional[int]):
        super().__init__(what)
        self.what, self.offset = what, offset


def _chunk_records(chunk) -> list:
    """The records of a chunk, its CRC checked (damage_errors on damage)."""
    from mcap.exceptions import McapError
    from mcap.stream_reader import breakup_chunk
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise McapError(f'chunk claims {chunk.uncompressed_size} bytes')
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except RuntimeError as e:
        # the lz4 package reports a damaged frame as a bare RuntimeError('LZ4F_...'): damage,
        # like zstandard's ZstdError; any other RuntimeError is not ours to call damage
        if not str(e).startswith('LZ4F_'):
            raise
        raise McapError(f'damaged lz4 chunk: {e}') from None


def _short_read_at_end(f, e: BaseException) -> bool:
    """A struct error from a read that reached the end of the file: the file ends inside a
    record's opcode and length (fewer than 9 bytes), which the library does not call EndOfFile."""
    if not isinstance(e, struct.error):
        return False
    here = f.tell()
    return here >= f.seek(0, 2)


def _linear_records(f, path=None, damage: Optional[List[Damage]] = None) -> Iterator[Tuple]:
    """('msg', schema, channel, message) and ('meta', metadata) in file order.

    A chunk failing its CRC (or its zstd frame) is skipped and recorded in ``damage``; the scan
    goes on to the next record while the file's framing holds, and stops at a record it cannot
    frame (the end of a file cut short: a Damage of kind 'cut').  A message whose channel was in
    a lost chunk is lost with it."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Chunk, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    errs = damage_errors()
    damage = [] if damage is None else damage
    schemas: Dict[int, object] = {}
    channels: Dict[int, object] = {}
    f.seek(0)
    it = iter(StreamReader(f, validate_crcs=True, emit_chunks=True).records)
    pos, last_bad_chunk = 0, None
    while True:
        try:
            rec = next(it)
        except StopIteration:
            return
        except errs as e:
            if isinstance(e, EndOfFile) or _short_read_at_end(f, e):
                if last_bad_chunk is not None and damage and damage[-1] is last_bad_chunk:
                    damage.pop()    # the chunk was damaged by the cut, not by flipped bytes
                    pos = last_bad_chunk.offset
                damage.append(Damage(str(path), 'cut', 'the file ends inside a record', pos))
            else:
                damage.append(Damage(str(path), 'corrupt', f'a record {describe(e)}', pos))
            return
        here, pos = pos, f.tell()
        records = [rec]
        if isinstance(rec, Chunk):
            try:
                records = _chunk_records(rec)
                last_bad_chunk = None
            except errs as e:
                last_bad_chunk = Damage(str(path), 'corrupt', f'a chunk {describe(e)}', here)
                damage.append(last_bad_chunk)
                continue
        else:
            last_bad_chunk = None
        for r in records:
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Message):
                ch = channels.get(r.channel_id)
                if ch is not None:   # else: its channel was in a lost chunk, and it with it
                    yield 'msg', schemas.get(ch.schema_id), ch, r
            elif isinstance(r, Metadata):
                yield 'meta', r


def _linear_messages(f, topics, path, damage) -> Iterator[Tuple]:
    for item in _linear_records(f, path, damage):
        if item[0] == 'msg' and (topics is None or item[2].topic in topics):
            yield item[1:]


def _indexed_messages(f, summary, topics, path, damage: List[Damage]) -> Iterator[Tuple]:
    """(schema, channel, message) through the summary's chunk index, in log-time order.

    Chunk by chunk when the chunks do not overlap in time (every bag written here), so a damaged
    chunk is skipped and recorded in ``damage`` and the others are read; overlapping chunks (other
    writers) go through the mcap library's merge, which stops at the first damaged chunk."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import SeekingReader
    from mcap.records import Chunk, Message
    errs = damage_errors()
    chunks = sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
    if any(b.message_start_time < a.message_end_time for a, b in zip(chunks, chunks[1:])):
        try:
            yield from SeekingReader(f, validate_crcs=True).iter_messages(topics=topics, log_time_order=True)
        except errs as e:
            damage.append(Damage(str(path), 'corrupt', f'a chunk {describe(e)}'))
        return
    wanted = None if topics is None else set(topics)
    for ci in chunks:
        if wanted is not None and not any(
                getattr(summary.channels.get(cid), 'topic', None) in wanted for cid in ci.message_index_offsets):
            continue
        try:
            f.seek(ci.chunk_start_offset + 9)   # past the record's opcode and length
            records = _chunk_records(Chunk.read(ReadDataStream(f)))
        except errs as e:
            damage.append(Damage(str(path), 'corrupt', f'a chunk {describe(e)}', ci.chunk_start_offset))
            continue
        msgs = [r for r in records if isinstance(r, Message)]
        msgs.sort(key=lambda m: m.log_time)   # stable: file order within a stamp, as the library's merge
        for m in msgs:
            ch = summary.channels.get(m.channel_id)
            if ch is None:
                damage.append(Damage(str(path), 'corrupt', f'a message on unknown channel {m.channel_id}',
                                     ci.chunk_start_offset))
                break
            if wanted is not None and ch.topic not in wanted:
                continue
            yield summary.schemas.get(ch.schema_id) if ch.schema_id else None, ch, m


def _expected(summary, meta, topics) -> Optional[int]:
    """How many messages (of ``topics``) the file says it holds: its statistics, else metadata.yaml's count."""
    if summary is not None:
        st = summary.statistics
        return sum(n for cid, n in st.channel_message_counts.items()
                   if topics is None or getattr(summary.channels.get(cid), 'topic', None) in topics)
    if meta is None:
        return None
    try:
        if topics is None:
            return int(meta.get('message_count'))
        return sum(int(t['message_count']) for t in meta.get('topics_with_message_count', [])
                   if t['topic_metadata']['name'] in topics)
    except (TypeError, ValueError, KeyError, AttributeError):   # a hand-edited metadata.yaml: unknown
        return None


def _topics_arg(topics) -> Optional[List[str]]:
    if topics is None:
        return None
    if isinstance(topics, str):
        return [topics]
    return list(topics)


def read_bag(bag_dir, topics: Optional[Iterable[str]] = None, damage: Optional[List[Damage]] = None,
             cut_ok: bool = True) -> Iterator[Tuple[str, str, int, int, bytes]]:
    """Yield (topic, type_str, log_time_ns, publish_time_ns, cdr_bytes).

    A complete file is read through its index in log-time order; a file
    without footer/summary (cut short) is scanned linearly in file order and
    yields every message of every complete chunk.  Chunk CRCs are checked:
    damaged bytes are never yielded.  A damaged chunk is skipped (the others
    are read), an unreadable metadata.yaml is read around; after everything
    readable, the damage found is appended to ``damage`` if a list is given,
    else raised as :class:`CorruptBag` (BadInput: one line naming the file,
    what is wrong, and how many messages were read); a file that merely ends
    inside a record (cut short, or still being written) is raised only with
    ``cut_ok=False`` (`report`, `replay`: a cut file is not a whole run).  A channel whose messages
    are not CDR (e.g. a JSON-encoded MCAP of another tool) is BadInput naming
    the file, the topic and the encoding.
    """
    found: List[Damage] = []
    _, files, meta = _mcap_files(bag_dir, found)
    topics = _topics_arg(topics)
    read, expected = 0, 0
    for path in files:
        with open(path, 'rb') as f:
            _check_magic(path, f)
            summary = _complete_summary(f, path, found)
            n = _expected(summary, meta if len(files) == 1 else None, topics)
            expected = None if n is None or expected is None else expected + n
            if summary is not None:
                source = _indexed_messages(f, summary, topics, path, found)
            else:
                source = _linear_messages(f, topics, path, found)
            for schema, channel, msg in source:
                if channel.message_encoding != 'cdr':
                    raise BadInput(f'{str(path)!r}: {channel.topic} is {channel.message_encoding or "un"}-encoded; '
                                   'auv-dive reads ROS 2 (CDR) messages only, as rosbag2 records them')
                read += 1
                yield (channel.topic, schema.name if schema else '', msg.log_time,
                       msg.publish_time, bytes(msg.data))
    if damage is not None:
        damage.extend(found)
    elif any(d.kind != 'cut' or not cut_ok for d in found):
        raise CorruptBag(found, read, expected)


def verify_bag(bag_dir) -> int:
    """The number of messages in the bag, every chunk read and its CRC checked; CorruptBag if damaged
    or cut short."""
    return sum(1 for _ in read_bag(bag_dir, cut_ok=False))


def read_messages(bag_dir, topics: Optional[Iterable[str]] = None,
                  damage: Optional[List[Damage]] = None, cut_ok: bool = True) -> Iterator[Tuple]:
    """Like read_bag, with the message deserialised by rclpy:
    (topic, type_str, log_time_ns, publish_time_ns, msg)."""
    from rclpy.serialization import deserialize_message
    classes: Dict[str, type] = {}
    for topic, tstr, lt, pt, data in read_bag(bag_dir, topics, damage, cut_ok):
        cls = classes.get(tstr)
        if cls is None:
            cls = classes[tstr] = type_class(tstr)
        yield topic, tstr, lt, pt, deserialize_message(data, cls)


def bag_summary(bag_dir) -> dict:
    """What a bag holds, and whether it was cut short.

    Keys: path, files, metadata_present, has_summary (footer + index),
    rosbag2_record ('rosbag2' MCAP metadata record found), metadata_records
    ({name: {key: value}} of every MCAP metadata record), truncated (an MCAP
    without a valid footer/summary: cut short; a complete .mcap without its
    metadata.yaml, e.g. from another tool or copied alone, is whole), profile,
    library, message_count, start_ns, end_ns, duration_ns, topics
    {name: {type, count, offered_qos_profiles, topic_type_hash}}, and damage
    (a list of {file, kind, what, offset}: what the summary, the metadata and,
    for a file without summary, the linear scan found damaged; a damaged
    chunk of an indexed file shows only when it is read, see read_bag).
    For a file without summary the counts are those of the readable chunks.
    """
    from mcap.reader import SeekingReader
    errs = damage_errors()
    found: List[Damage] = []
    bag, files, meta = _mcap_files(bag_dir, found)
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
            except errs:
                raise BadInput(f'{str(path)!r} has no readable MCAP header') from None
            summary = _complete_summary(f, path, found)
            if summary is not None:
                st = summary.statistics
                for cid, ch in summary.channels.items():
                    sch = summary.schemas.get(ch.schema_id)
                    d = topics.setdefault(ch.topic, {
                        'type': sch.name if sch else '', 'count': 0,
                        'offered_qos_profiles': ch.metadata.get('offered_qos_profiles'),
                        'topic_type_hash': ch.metadata.get('topic_type_hash'),
                        'message_encoding': ch.message_encoding})
                    d['count'] += st.channel_message_counts.get(cid, 0)
                if st.message_count:
                    count += st.message_count
                    t0 = st.message_start_time
                    start = t0 if start is None else min(start, t0)
                    end = st.message_end_time if end is None else max(end, st.message_end_time)
                try:
                    for m in SeekingReader(f).iter_metadata():
                        records.setdefault(m.name, dict(m.metadata))
                except errs as e:
                    found.append(Damage(str(path), 'corrupt', f'a metadata record {describe(e)}'))
            else:
                out['has_summary'] = False
                for item in _linear_records(f, path, found):
                    if item[0] == 'meta':
                        records.setdefault(item[1].name, dict(item[1].metadata))
                        continue
                    _, schema, ch, msg = item
                    d = topics.setdefault(ch.topic, {
                        'type': schema.name if schema else '', 'count': 0,
                        'offered_qos_profiles': ch.metadata.get('offered_qos_profiles'),
                        'topic_type_hash': ch.metadata.get('topic_type_hash'),
                        'message_encoding': ch.message_encoding})
                    d['count'] += 1
                    count += 1
                    start = msg.log_time if start is None else min(start, msg.log_time)
                    end = msg.log_time if end is None else max(end, msg.log_time)
    out['rosbag2_record'] = 'rosbag2' in records
    out.update({
        'metadata_records': records,
        'truncated': not out['has_summary'],   # metadata_present says the rest (issue 12 item 11)
        'message_count': count, 'start_ns': start, 'end_ns': end,
        'duration_ns': (end - start) if count else 0, 'topics': topics,
        'damage': [d.to_json() for d in found],
    })
    return out
