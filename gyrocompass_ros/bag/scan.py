"""Walking an MCAP file record by record, whatever its damage.

:func:`scan_mcap` reads the data section of one file from its first record to its data
end, the way ``mcap recover`` (foxglove/mcap) does, and goes on where that tool stops:

- every length field is bounded by what is left of the file (a top-level record's
  length, a chunk's compressed and uncompressed sizes, each record inside a chunk), so a
  flipped bit in one is a damaged record, never a huge allocation;
- a chunk is used whole or not at all: it must decompress to its stated size and match
  its CRC (a chunk whose CRC fails may decode, but one of its readings is then wrong,
  and a wrong reading is worse than a missing one for an alignment);
- after a damaged record the walk goes on from the record after it when that one is
  well formed (the damaged record's own length was intact), and otherwise
  *resynchronises*: it looks for the next chunk start -- from the summary's chunk index
  if the file has a valid one, else by scanning the bytes for a chunk record whose
  header is consistent and whose contents pass their CRC;
- the summary (schemas, channels, chunk index, statistics) is used only when its CRC
  (in the footer) matches, so channels a damaged chunk defined can still be known and
  the number of messages the file held is known;
- what was lost is described: each damaged chunk with the messages its message index
  records counted, each skipped byte range, a cut end.

Nothing here trusts ``metadata.yaml``; the counts are those of the message records read.
"""
from __future__ import annotations

import mmap
import struct
import zlib
from collections import Counter
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Callable

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Schema, Statistics

from .files import require_regular_file

MCAP_MAGIC = b'\x89MCAP0\r\n'
RECORD_HEAD = struct.Struct('<BQ')
CHUNK_HEAD = struct.Struct('<QQQII')         # start, end, uncompressed size, crc, len(compression)
MESSAGE_HEAD = struct.Struct('<HIQQ')        # channel id, sequence, log time, publish time
FOOTER = struct.Struct('<QQI')               # summary start, summary offset start, summary crc
FOOTER_SIZE = RECORD_HEAD.size + FOOTER.size + len(MCAP_MAGIC)
# Largest decompressed chunk accepted (mcap recover bounds records at 1 GB the same way).
CHUNK_LIMIT = 1 << 30
COMPRESSIONS = (b'', b'zstd', b'lz4')
DATA_OPCODES = {Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK,
                Opcode.MESSAGE_INDEX, Opcode.ATTACHMENT, Opcode.METADATA, Opcode.DATA_END,
                Opcode.FOOTER}
SUMMARY_OPCODES = {Opcode.SCHEMA, Opcode.CHANNEL, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
                   Opcode.METADATA_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET}

OnMessage = Callable[['McapScan', int, int, int, bytes], None]
# What parsing a malformed record raises (mcap's stream returns short reads at the end).
_PARSE_ERRORS = (struct.error, ValueError, UnicodeDecodeError, EOFError, IndexError, McapError)


class Damaged(Exception):
    """A record that cannot be used; the message says why (one line)."""


@dataclass
class Damage:
    """One unreadable part of a file.

    Attributes
    ----------
    what : str
        Which part: ``'chunk 3 (byte 6000)'``, ``'bytes 6000-9000'``, ``'the end'``...
    reason : str
        Why it could not be used.
    lost : int or None
        Messages known to be lost with it (from its message index), None if unknown.
    lossy : bool
        False for damage that costs no message (a header, the summary's copies).
    """

    what: str
    reason: str
    lost: int | None = None
    lossy: bool = True

    def __str__(self) -> str:
        count = '' if self.lost is None else f' ({self.lost} message{"s" * (self.lost != 1)})'
        return f"{self.what} {'unreadable' if self.lossy else 'damaged'}{count}: {self.reason}"


@dataclass
class McapScan:
    """What :func:`scan_mcap` found in one file.

    Attributes
    ----------
    path : Path
    schemas, channels : dict of int to mcap records
        Every schema and channel read (from intact chunks, loose records and a valid
        summary).
    counts : Counter of int
        Messages read per channel id (intact records only).
    start_ns, end_ns : int or None
        Smallest and largest log time read (None without messages).
    chunks : int
        Intact chunks read.
    expected : dict of int to int, or None
        Messages per channel id that the file's valid summary says it holds.
    complete : bool
        The walk reached the data section's end record (the writer finished the file).
    damage : list of Damage
    """

    path: Path
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)
    start_ns: int | None = None
    end_ns: int | None = None
    chunks: int = 0
    expected: dict | None = None
    complete: bool = False
    damage: list = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def lossy(self) -> bool:
        """Whether messages of this file may have been lost: by the valid summary's counts
        when there is one, else by the damage seen and whether the file was finished."""
        if self.expected is not None:
            return any(self.counts[c] < n for c, n in self.expected.items())
        return any(d.lossy for d in self.damage) or not self.complete

    @property
    def expected_count(self) -> int | None:
        """Messages the file held: the summary's count, or what was read plus what the
        damage is known to have cost (None when a loss of unknown size occurred)."""
        if self.expected is not None:
            return sum(self.expected.values())
        if any(d.lossy and d.lost is None for d in self.damage):
            return None
        return self.message_count + sum(d.lost or 0 for d in self.damage)


def scan_mcap(path: Path, on_message: OnMessage | None = None) -> McapScan:
    """Walk one MCAP file; never raises for its contents.

    Parameters
    ----------
    path : Path
        A regular file (:class:`~gyrocompass_ros.bag.errors.BagError` otherwise).
    on_message : callable, optional
        ``on_message(scan, channel_id, log_time, publish_time, data)`` for every
        intact message, in file order, after its chunk was checked whole; the
        channel's record is ``scan.channels[channel_id]`` if a readable record defined
        it (before it, or in the summary), and its schema is in ``scan.schemas``.

    Returns
    -------
    McapScan
    """
    require_regular_file(path)
    scan = McapScan(path)
    with open(path, 'rb') as f:
        size = f.seek(0, 2)
        if size == 0:
            scan.damage.append(Damage('the file', 'it is empty'))
            return scan
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            _Walk(buf, scan, on_message).run()
    return scan


class _Walk:
    """One pass over a mapped file (see the module docstring)."""

    def __init__(self, buf, scan: McapScan, on_message: OnMessage | None):
        self.buf = buf
        self.size = len(buf)
        self.scan = scan
        self.on_message = on_message
        self.data_end = self.size
        self.chunk_starts: list[int] = []          # from a valid summary's chunk index
        self.index_counts: dict[int, int] = {}     # chunk start -> messages its index lists
        self.chunk_number = 0

    # -- the walk -------------------------------------------------------------------
    def run(self) -> None:
        self._walk()
        scan = self.scan
        if scan.expected is not None and not scan.lossy:
            for damage in scan.damage:      # the summary's counts say nothing was lost
                damage.lossy = False

    def _walk(self) -> None:
        scan, buf = self.scan, self.buf
        if buf[:len(MCAP_MAGIC)] != MCAP_MAGIC:
            scan.damage.append(Damage('the start', 'no MCAP magic', lossy=False))
        self._read_summary()
        pos = len(MCAP_MAGIC)
        # Where to search from when the next record head is bad: inside the record before
        # it, unless that was a chunk that passed its CRC (so its length was right).
        search_from = pos
        while pos < self.data_end:
            if self.data_end - pos < RECORD_HEAD.size:
                scan.damage.append(Damage(f'bytes {pos}-{self.data_end}',
                                          'the file ends inside a record head (cut?)'))
                return
            opcode, length = RECORD_HEAD.unpack_from(buf, pos)
            end = pos + RECORD_HEAD.size + length
            if opcode == Opcode.CHUNK:
                self.chunk_number += 1
                try:
                    end = self._chunk(pos)
                except Damaged as exc:
                    pos = search_from = self._bad_chunk(pos, length, str(exc))
                    continue
                scan.chunks += 1
                pos = search_from = end
                continue
            if opcode not in DATA_OPCODES or end > self.data_end:
                pos = search_from = self._resync(search_from + 1, pos,
                                                 self._head_problem(opcode, length, pos))
                continue
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                scan.complete = True
                return
            try:
                self._loose(opcode, pos + RECORD_HEAD.size, end)
            except Damaged as exc:
                scan.damage.append(Damage(f'the {_name(opcode)} record at byte {pos}', str(exc),
                                          lost=1 if opcode == Opcode.MESSAGE else None,
                                          lossy=opcode != Opcode.HEADER))
            search_from, pos = pos, end

    def _head_problem(self, opcode: int, length: int, pos: int) -> str:
        if opcode not in DATA_OPCODES:
            return f'no record starts at byte {pos} (opcode 0x{opcode:02x})'
        return (f'the {_name(opcode)} record at byte {pos} claims {length} bytes, '
                f'{self.data_end - pos - RECORD_HEAD.size} are left')

    def _bad_chunk(self, pos: int, length: int, reason: str) -> int:
        """Record the damaged chunk at ``pos``; where the walk goes on.

        When its stated length fits the file and a well-formed record follows it (after
        its message index records, which count the messages lost), that length was
        intact and the walk goes on there.  Otherwise the walk resynchronises on the
        next valid chunk after its start.
        """
        what, lost = f'chunk {self.chunk_number} (byte {pos})', self.index_counts.get(pos)
        end = pos + RECORD_HEAD.size + length
        if end > self.data_end:
            self.scan.damage.append(Damage(what, f'{reason}; it claims {length} bytes, '
                                           f'{self.data_end - pos - RECORD_HEAD.size} are left '
                                           '(the file cut inside it?)', lost))
            found = self._next_chunk(pos + 1)
            return self.data_end if found is None else found
        after, counted = self._message_indexes(end)
        self.scan.damage.append(Damage(what, reason, (counted or None) if lost is None else lost))
        if self._plausible(after):
            return after
        return self._resync(pos + 1, after, f'no record follows chunk {self.chunk_number}')

    def _resync(self, search_from: int, skipped_from: int, reason: str) -> int:
        """The next valid chunk at or after ``search_from``, or the data end; the bytes
        from ``skipped_from`` to there are recorded as lost with ``reason``."""
        found = self._next_chunk(search_from)
        upto = self.data_end if found is None else found
        if upto > skipped_from:
            if found is None and self.scan.expected is None:
                reason += ' (the file is cut or its end damaged)'
            self.scan.damage.append(Damage(f'bytes {skipped_from}-{upto}', reason))
        return upto

    def _next_chunk(self, start: int) -> int | None:
        """The first valid chunk at or after ``start``: from the summary's chunk index if
        it has one, else by scanning for a consistent chunk header that passes its CRC."""
        found = next((c for c in self.chunk_starts if c >= start and self._valid_chunk(c)), None)
        if found is not None:
            return found
        buf, limit = self.buf, self.data_end - RECORD_HEAD.size - CHUNK_HEAD.size
        i = start
        while (i := buf.find(b'\x06', i, max(limit, start))) >= 0:
            if self._chunk_head(i) is not None and self._valid_chunk(i):
                return i
            i += 1
        return None

    def _plausible(self, pos: int) -> bool:
        """Whether a well-formed record (a chunk, the data end) or the data end is at ``pos``."""
        if pos >= self.data_end:
            return pos == self.data_end
        if self.data_end - pos < RECORD_HEAD.size:
            return False
        opcode, length = RECORD_HEAD.unpack_from(self.buf, pos)
        if opcode == Opcode.CHUNK:
            return self._chunk_head(pos) is not None
        return opcode == Opcode.DATA_END and length == 4

    # -- chunks ---------------------------------------------------------------------
    def _chunk_head(self, pos: int, trust: str = 'both'):
        """``(records, end, uncompressed size, crc, compression)`` of the chunk record at
        ``pos`` if its header is consistent, else None.  Its end is where the record
        length and the chunk's own records length agree it is (``trust='both'``), or
        where one of them alone says (``'record'``, ``'records'``) when the other may
        be the damaged one."""
        buf = self.buf
        if self.data_end - pos < RECORD_HEAD.size + CHUNK_HEAD.size or buf[pos] != Opcode.CHUNK:
            return None
        _, length = RECORD_HEAD.unpack_from(buf, pos)
        body = pos + RECORD_HEAD.size
        t0, t1, usize, crc, clen = CHUNK_HEAD.unpack_from(buf, body)
        at = body + CHUNK_HEAD.size
        if clen > 4 or at + clen + 8 > self.data_end:
            return None
        compression = bytes(buf[at:at + clen])
        (rlen,) = struct.unpack_from('<Q', buf, at + clen)
        records = at + clen + 8
        end = records + rlen if trust == 'records' else body + length
        if trust == 'both' and records + rlen != end or end < records:
            return None
        if compression not in COMPRESSIONS or end > self.data_end or t0 > t1:
            return None
        return records, end, usize, crc, compression

    def _valid_chunk(self, pos: int) -> bool:
        head = self._chunk_head(pos)
        if head is None:
            return False
        try:
            self._decode(*head)
        except Damaged:
            return False
        return True

    def _decode(self, records: int, end: int, usize: int, crc: int, compression: bytes,
                note: str | None = None) -> bytes:
        """The chunk's records, decompressed and checked; a damaged uncompressed size field
        is overcome by the size the compressed data states, if the CRC then matches (and
        ``note`` names the chunk for the record of that)."""
        try:
            return self._decompress(self.buf[records:end], usize, crc, compression)
        except Damaged as first:
            if not crc:
                raise
            data = self.buf[records:end]
            own = _content_size(data, compression)
            if own is None or own == usize:
                raise
            try:        # the uncompressed size field may be the damaged one: the CRC decides
                data = self._decompress(data, own, crc, compression)
            except Damaged:
                raise first from None
            if note is not None:
                self.scan.damage.append(Damage(f'the uncompressed size of {note}',
                                               f'it says {usize} bytes, the data {own}; its CRC '
                                               'matched', lossy=False))
            return data

    @staticmethod
    def _decompress(data: bytes, usize: int, crc: int, compression: bytes) -> bytes:
        if usize > CHUNK_LIMIT:
            raise Damaged(f'claims {usize} bytes uncompressed')
        try:
            if compression == b'zstd':     # read at most usize + 1 bytes, whatever the frame says
                reader = zstandard.ZstdDecompressor().stream_reader(BytesIO(data))
                parts, got = [], 0
                while got <= usize and (part := reader.read(usize + 1 - got)):
                    parts.append(part)
                    got += len(part)
                data = b''.join(parts)
            elif compression == b'lz4':
                data = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=usize + 1)
        except (zstandard.ZstdError, RuntimeError, ValueError, MemoryError) as exc:
            raise Damaged(f'does not decompress ({type(exc).__name__})') from None
        if len(data) != usize:
            raise Damaged(f'decompresses to {len(data)} bytes, not {usize}')
        if crc and zlib.crc32(data) != crc:
            raise Damaged('CRC mismatch')
        return data

    def _chunk(self, pos: int) -> int:
        """Use the chunk at ``pos`` whole, or raise Damaged; returns its end.

        A chunk whose record length is damaged but whose own sizes are consistent and
        whose contents pass the CRC is used by its own sizes (a note, no loss).
        """
        head = self._chunk_head(pos)
        try:
            if head is None:
                raise Damaged('inconsistent chunk header')
            return self._use_chunk(head, pos)
        except Damaged as first:
            for trust in ('records', 'record'):
                other = self._chunk_head(pos, trust)
                if other is None or (head is not None and other[:2] == head[:2]):
                    continue
                try:
                    end = self._use_chunk(other, pos)
                except Damaged:
                    continue
                self.scan.damage.append(Damage(
                    f'a length field of chunk {self.chunk_number} (byte {pos})',
                    'the chunk was read by its other length, and its CRC matched', lossy=False))
                return end
            raise first from None

    def _use_chunk(self, head, pos: int) -> int:
        data = self._decode(*head, note=f'chunk {self.chunk_number} (byte {pos})')
        records, pos = [], 0
        while pos < len(data):
            if len(data) - pos < RECORD_HEAD.size:
                raise Damaged('its last record is cut')
            opcode, length = RECORD_HEAD.unpack_from(data, pos)
            start, pos = pos + RECORD_HEAD.size, pos + RECORD_HEAD.size + length
            if pos > len(data):
                raise Damaged(f'a record inside claims {length} bytes')
            records.append((opcode, start, pos))
        parsed = [self._record(opcode, data, start, stop) for opcode, start, stop in records]
        for record in parsed:       # the chunk is whole: use it
            self._use(record)
        return head[1]

    # -- records --------------------------------------------------------------------
    def _record(self, opcode: int, data, start: int, stop: int):
        try:
            if opcode == Opcode.MESSAGE:
                if stop - start < MESSAGE_HEAD.size:
                    raise Damaged('a message record is too short')
                channel, _, log_time, publish_time = MESSAGE_HEAD.unpack_from(data, start)
                return ('message', channel, log_time, publish_time,
                        bytes(data[start + MESSAGE_HEAD.size:stop]))
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                stream = ReadDataStream(BytesIO(bytes(data[start:stop])))
                record = (Schema if opcode == Opcode.SCHEMA else Channel).read(stream)
                if stream.count != stop - start:
                    raise Damaged(f'a {_name(opcode)} record has trailing bytes')
                return ('record', record)
        except _PARSE_ERRORS as exc:
            raise Damaged(f'a malformed {_name(opcode)} record ({type(exc).__name__})') from None
        return None

    def _use(self, record) -> None:
        scan = self.scan
        if record is None:
            return
        if record[0] == 'record':
            item = record[1]
            (scan.schemas if isinstance(item, Schema) else scan.channels)[item.id] = item
            return
        _, channel, log_time, publish_time, data = record
        scan.counts[channel] += 1
        scan.start_ns = log_time if scan.start_ns is None else min(scan.start_ns, log_time)
        scan.end_ns = log_time if scan.end_ns is None else max(scan.end_ns, log_time)
        if self.on_message is not None:
            self.on_message(scan, channel, log_time, publish_time, data)

    def _loose(self, opcode: int, body: int, end: int) -> None:
        if opcode == Opcode.HEADER:
            stream = ReadDataStream(BytesIO(bytes(self.buf[body:end])))
            try:
                stream.read_prefixed_string(), stream.read_prefixed_string()
            except _PARSE_ERRORS as exc:
                raise Damaged(f'malformed ({type(exc).__name__})') from None
            if stream.count != end - body:
                raise Damaged('malformed (its strings do not fill it)')
            return
        if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            self._use(self._record(opcode, self.buf, body, end))

    def _message_index(self, pos: int) -> int | None:
        """Entries of the well-formed message index record at ``pos`` (None if there is none)."""
        if not 0 <= pos <= self.data_end - RECORD_HEAD.size - 6:
            return None
        opcode, length = RECORD_HEAD.unpack_from(self.buf, pos)
        if opcode != Opcode.MESSAGE_INDEX or pos + RECORD_HEAD.size + length > self.data_end:
            return None
        (array,) = struct.unpack_from('<I', self.buf, pos + RECORD_HEAD.size + 2)
        return array // 16 if length == 6 + array and not array % 16 else None

    def _message_indexes(self, pos: int) -> tuple[int, int]:
        """Skip the well-formed message index records at ``pos``: (next position, count)."""
        total = 0
        while (count := self._message_index(pos)) is not None:
            total += count
            pos += RECORD_HEAD.size + 6 + 16 * count
        return pos, total

    # -- the summary ----------------------------------------------------------------
    def _read_summary(self) -> None:
        """Use the summary section if the footer is intact and the summary's CRC matches."""
        buf, size, scan = self.buf, self.size, self.scan
        footer = size - FOOTER_SIZE
        if footer < len(MCAP_MAGIC) or buf[size - len(MCAP_MAGIC):] != MCAP_MAGIC:
            return
        opcode, length = RECORD_HEAD.unpack_from(buf, footer)
        if opcode != Opcode.FOOTER or length != FOOTER.size:
            return
        start, _, crc = FOOTER.unpack_from(buf, footer + RECORD_HEAD.size)
        if start == 0:
            self.data_end = footer
            return
        if not len(MCAP_MAGIC) <= start <= footer:
            scan.damage.append(Damage('the summary', f'the footer points at byte {start}', lossy=False))
            return
        if crc and zlib.crc32(buf[start:size - len(MCAP_MAGIC) - 4]) != crc:
            scan.damage.append(Damage('the summary', 'CRC mismatch (not used)', lossy=False))
            return
        records, statistics, pos = [], None, start
        while pos < footer:
            opcode, length = RECORD_HEAD.unpack_from(buf, pos)
            end = pos + RECORD_HEAD.size + length
            if opcode not in SUMMARY_OPCODES or end > footer:
                scan.damage.append(Damage('the summary', f'a malformed record at byte {pos} (not used)',
                                          lossy=False))
                return
            stream = ReadDataStream(BytesIO(bytes(buf[pos + RECORD_HEAD.size:end])))
            reader = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.CHUNK_INDEX: ChunkIndex,
                      Opcode.STATISTICS: Statistics}.get(opcode)
            try:
                record = reader.read(stream) if reader is not None else None
                if record is not None and stream.count != length:
                    raise ValueError('trailing bytes')
            except _PARSE_ERRORS:
                scan.damage.append(Damage('the summary', f'a malformed record at byte {pos} (not used)',
                                          lossy=False))
                return
            if isinstance(record, Statistics):
                statistics = record
            elif record is not None:
                records.append(record)
            pos = end
        self.data_end = start
        for record in records:
            if isinstance(record, Schema):
                scan.schemas[record.id] = record
            elif isinstance(record, Channel):
                scan.channels[record.id] = record
            else:
                self.chunk_starts.append(record.chunk_start_offset)
                self.index_counts[record.chunk_start_offset] = self._indexed(record)
        self.chunk_starts.sort()
        if statistics is not None:
            scan.expected = dict(statistics.channel_message_counts)

    def _indexed(self, index: ChunkIndex) -> int | None:
        """Messages a chunk holds by its message index records (None if unreadable)."""
        total = 0
        for offset in index.message_index_offsets.values():
            count = self._message_index(offset)
            if count is None:
                return None
            total += count
        return total


def _content_size(data: bytes, compression: bytes) -> int | None:
    """The uncompressed size that compressed ``data`` itself states (None if it states none)."""
    try:
        if compression == b'zstd':
            size = zstandard.frame_content_size(data)
            return size if size >= 0 else None
        if compression == b'lz4':
            return lz4.frame.get_frame_info(data).get('content_size') or None
    except (zstandard.ZstdError, RuntimeError, ValueError):
        return None
    return len(data)


def _name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace('_', ' ')
    except ValueError:
        return f'0x{opcode:02x}'
