"""
The structural check of a log and the reading of a file cut short, up to its last record.

:func:`check_log` checks the cheapest things first (missing, empty, magic, header and profile,
footer, summary) without reading a chunk. A file without footer (a recorder killed with
SIGKILL, a full disk) is not an error there: :func:`complete_records` frames its data section
record by record and stops at the last complete one, saying where the file was cut. ``reindex``
writes such a file again with indexes, statistics, summary and footer.
"""

from dataclasses import dataclass
import io
from pathlib import Path
import struct
from typing import Any, Callable, Iterator, Optional, Tuple
import zlib

from gradnmpc_ros.logs.mcap_io.errors import (
    corrupt_record, LogCorruptError, LogEmptyError, LogMissingError, LogProfileError,
    LogSummaryError, LogTruncatedError, NotMcapError)
from gradnmpc_ros.logs.mcap_io.format import MAGIC, PROFILE
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Statistics
from mcap.stream_reader import StreamReader

_FOOTER_SIZE = 1 + 8 + 20 + len(MAGIC)
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


@dataclass
class LogCheck:
    """What the structural check found; ``problem`` is None for a complete file."""

    path: Path
    size: int
    profile: str
    library: str
    data_start: int
    data_end: int
    has_footer: bool
    problem: Optional[str] = None


def read_at(handle, offset: int, length: int) -> bytes:
    handle.seek(offset)
    return handle.read(length)


def check_log(path) -> LogCheck:
    """
    Check a log's structure, cheapest first, without reading its chunks.

    Order: the path exists and is a file; it is not empty; it starts with the MCAP magic; the
    first record is a complete header with profile ``ros2``; it ends with a footer and magic;
    the footer points at a readable summary. A missing footer is not raised here but returned
    as ``problem`` (the file may be read up to its last complete record).

    Raises
    ------
    LogMissingError, LogEmptyError, NotMcapError, LogCorruptError, LogProfileError,
    LogTruncatedError, LogSummaryError

    """
    path = Path(path)
    if not path.exists():
        raise LogMissingError(path, 'no such file')
    if not path.is_file():
        raise LogMissingError(path, 'is not a regular file')
    size = path.stat().st_size
    if size == 0:
        raise LogEmptyError(path, 'file is empty (0 bytes)')
    with open(path, 'rb') as handle:
        head = handle.read(len(MAGIC) + 9)
        if head[:len(MAGIC)] != MAGIC[:min(len(head), len(MAGIC))] or size < len(MAGIC):
            if head[:len(MAGIC)] == MAGIC[:len(head)]:
                raise LogTruncatedError(path, f'only {size} bytes, less than the MCAP magic')
            raise NotMcapError(path, f'not an MCAP file (starts with {head[:8]!r})')
        if len(head) < len(MAGIC) + 9:
            raise LogTruncatedError(path, 'file ends inside the MCAP header')
        opcode, length = struct.unpack('<BQ', head[len(MAGIC):])
        if opcode != Opcode.HEADER:
            raise LogCorruptError(path, f'first record has opcode {opcode:#04x}, not a header')
        data_start = len(MAGIC) + 9 + length
        if data_start > size:
            raise LogTruncatedError(path, 'file ends inside the MCAP header')
        body = handle.read(length)
        try:
            (plen,) = struct.unpack_from('<I', body, 0)
            profile = body[4:4 + plen].decode('utf-8')
            (llen,) = struct.unpack_from('<I', body, 4 + plen)
            library = body[8 + plen:8 + plen + llen].decode('utf-8')
        except (struct.error, UnicodeDecodeError) as exc:
            raise LogCorruptError(path, f'header record is malformed ({exc})') from None
        if profile != PROFILE:
            raise LogProfileError(path, f'MCAP profile is {profile!r}, expected {PROFILE!r}')
        check = LogCheck(path, size, profile, library, data_start, size, False)
        tail = read_at(handle, size - _FOOTER_SIZE, _FOOTER_SIZE) if size >= data_start + \
            _FOOTER_SIZE else b''
        if len(tail) != _FOOTER_SIZE or tail[-len(MAGIC):] != MAGIC or \
                tail[0] != Opcode.FOOTER or struct.unpack_from('<Q', tail, 1)[0] != 20:
            check.problem = 'truncated: no MCAP footer (the writer did not finish)'
            return check
        check.has_footer = True
        summary_start, _offsets, summary_crc = struct.unpack_from('<QQI', tail, 9)
        footer_at = size - _FOOTER_SIZE
        if summary_start == 0:
            raise LogSummaryError(path, 'footer has no summary section (no indexes, no '
                                  'statistics)')
        if not data_start <= summary_start <= footer_at:
            raise LogSummaryError(path, f'footer points at summary offset {summary_start}, '
                                  f'outside the file')
        summary = read_at(handle, summary_start, footer_at - summary_start)
        if summary_crc:
            crc = zlib.crc32(tail[:1 + 8 + 16], zlib.crc32(summary))
            if crc != summary_crc:
                raise LogSummaryError(path, 'summary section fails its CRC')
        try:
            records = list(records_of(summary))
        except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
            raise LogSummaryError(path, f'summary section is unreadable ({exc})') from None
        if not any(isinstance(r, Statistics) for r in records):
            raise LogSummaryError(path, 'summary section has no statistics record')
        check.data_end = summary_start
        return check


def records_of(data: bytes) -> Iterator[Any]:
    """Yield the records of a byte string that holds complete records (no magic)."""
    records = StreamReader(io.BytesIO(data), skip_magic=True, emit_chunks=True).records
    while True:
        try:
            yield next(records)
        except EndOfFile:
            return


def complete_records(handle, check: LogCheck,
                     on_cut: Callable[[str], None]) -> Iterator[Tuple[int, int, bytes]]:
    """
    Yield ``(offset, opcode, record bytes)`` of the complete records of the data section.

    The data section is ``[check.data_start, check.data_end)``. A file with a footer must hold
    only complete records there (anything else is a :class:`LogCorruptError`); a file without
    one (see :func:`check_log`) ends at its last complete record, and ``on_cut`` is called once
    with the sentence that says where it was cut.
    """
    offset, end = check.data_start, check.data_end

    def cut(where: str) -> None:
        on_cut(f'truncated: no MCAP footer, file ends at byte {check.size} {where} starting '
               f'at byte {offset}; read up to there')

    while offset < end:
        frame = read_at(handle, offset, 9)
        if len(frame) < 9:
            cut('inside a record header')
            return
        opcode, length = struct.unpack('<BQ', frame)
        if opcode not in _KNOWN_OPCODES:
            raise corrupt_record(check.path, offset, f'unknown opcode {opcode:#04x}')
        if offset + 9 + length > end:
            if check.has_footer:
                raise corrupt_record(check.path, offset, f'record of {length} bytes runs past '
                                     f'the data section')
            cut(f'inside a record of {length} bytes')
            return
        if opcode in (Opcode.FOOTER, Opcode.DATA_END):
            return
        yield offset, opcode, frame + handle.read(length)
        offset += 9 + length
