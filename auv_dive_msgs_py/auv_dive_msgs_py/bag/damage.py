"""Damaged bag files: the exceptions that mean damaged bytes, what was lost, and the one line saying so.

A reader that meets damage keeps going where the file's framing allows it (a
chunk failing its CRC is skipped, the next chunk is read) and records a
:class:`Damage`; the caller gets what was readable and, at the end,
:class:`CorruptBag` (a BadInput: exit 2 at the CLI) whose message is one line
naming the file, what is wrong and how many messages could be read, e.g.::

    bag_0.mcap: corrupt (1 chunk failed its CRC, the first at byte 12,317); read 3,600 of ~4,000 messages
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import List, Optional

from auv_dive_msgs_py.scenario.errors import BadInput

#: A chunk claiming more than this uncompressed is damage, not data (the recorder's are 128 KiB).
MAX_CHUNK_BYTES = 1 << 30


def damage_errors() -> tuple:
    """The exceptions the mcap and zstandard libraries, ``struct`` and UTF-8 decoding raise on damaged bytes.

    mcap: McapError (EndOfFile, InvalidMagic, RecordLengthLimitExceeded, ...), CRCValidationError;
    a damaged zstd frame: zstandard.ZstdError; a damaged length or string field: struct.error,
    UnicodeDecodeError.  Nothing broader: any other exception is a bug, not a damaged file.
    """
    from mcap.exceptions import McapError
    from mcap.stream_reader import CRCValidationError

    errs = [McapError, CRCValidationError, struct.error, UnicodeDecodeError]
    try:
        import zstandard
        errs.append(zstandard.ZstdError)
    except ImportError:   # pragma: no cover - mcap then raises UnsupportedCompressionError (a McapError)
        pass
    return tuple(errs)


@dataclass
class Damage:
    """One damaged place: ``kind`` 'corrupt' (bytes that fail a check), 'cut' (the file ends inside a
    record) or 'metadata' (metadata.yaml unreadable); ``offset`` the byte where it starts, if known."""

    file: str
    kind: str
    what: str
    offset: Optional[int] = None

    def to_json(self) -> dict:
        return {'file': self.file, 'kind': self.kind, 'what': self.what, 'offset': self.offset}


def describe(exc: BaseException) -> str:
    """A few words for a damage exception (its class name and first line, no traceback)."""
    text = str(exc).splitlines()[0] if str(exc) else ''
    name = type(exc).__name__
    if name == 'CRCValidationError':
        return 'fails its CRC'
    if name == 'EndOfFile':
        return 'ends inside a record'
    if name in ('ZstdError', 'LZ4FrameError') or 'decompress' in text.lower():
        return 'does not decompress'          # the codec caught the damage before the CRC could
    return f'{name}: {text[:80]}' if text else name


def damage_line(damage: List[Damage], read: Optional[int] = None, expected: Optional[int] = None) -> str:
    """One line: the file, what is wrong (the first damage, how many more) and the messages read."""
    first = damage[0]
    same = [d for d in damage if d.file == first.file and d.kind == first.kind]
    at = f' at byte {first.offset:,}' if first.offset is not None else ''
    if first.kind == 'cut':
        head = f'{first.file}: cut short{at} ({first.what})'
    elif first.kind == 'metadata':
        head = f'{first.file}: {first.what}'
    elif len(same) > 1:
        head = f'{first.file}: corrupt ({len(same)} damaged places, the first{at}: {first.what})'
    else:
        head = f'{first.file}: corrupt{at} ({first.what})'
    others = len(damage) - len(same)
    if others:
        head += f', and {others} more problem(s) in {", ".join(sorted({d.file for d in damage} - {first.file}))}'
    if read is None:
        return head
    of = f' of ~{expected:,}' if expected is not None and expected >= read else ''
    return f'{head}; read {read:,}{of} messages'


class CorruptBag(BadInput):
    """A bag with damaged bytes, after everything readable was read: one line (see the module doc)."""

    def __init__(self, damage: List[Damage], read: Optional[int] = None, expected: Optional[int] = None):
        self.damage, self.read, self.expected = list(damage), read, expected
        super().__init__(damage_line(self.damage, read, expected))
