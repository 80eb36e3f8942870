"""Reading rosbag2 bags (with rosbags) and recovering the bag of a killed writer.

:class:`BagReader` opens a bag directory or a single ``.mcap`` file and iterates its
messages as raw CDR bytes or decoded with rosbags' Jazzy typestore.  Every failure is
a :class:`~gyrocompass_ros.bag.errors.BagError` whose one-line message names the path.

:func:`recover_bag` handles a bag whose writer died before :meth:`BagWriter.close`:
no ``metadata.yaml`` and a last ``.mcap`` without summary or footer, possibly ending
in the middle of a record.  It reads every complete record of each file in order,
keeps the schemas, channels and messages of the chunks that are whole and pass their
CRC, and writes them into a new, complete bag.
"""
from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import dump_qos_v9

from .errors import BagError
from .writer import BagWriter, jazzy_typestore

MCAP_MAGIC = b'\x89MCAP0\r\n'
_RECORD_HEAD = struct.Struct('<BQ')
# What a whole record that is nevertheless damaged raises when it is parsed.
_DAMAGED = (McapError, ValueError, RuntimeError, struct.error, zstandard.ZstdError)


class BagMessage(NamedTuple):
    """One message of a bag, still serialized."""

    topic: str
    msgtype: str
    timestamp_ns: int
    rawdata: bytes


@dataclass(frozen=True)
class TopicMetadata:
    """What a bag records about one topic.

    Attributes
    ----------
    name, msgtype : str
        Topic name and message type.
    message_count : int
        Number of messages on the topic.
    offered_qos_profiles : list of dict
        The publishers' QoS profiles in rosbag2's version-9 form.
    type_hash : str
        RIHS01 type description hash ('' when the bag has none).
    """

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: list
    type_hash: str


class BagReader:
    """Read a rosbag2 bag directory (any storage rosbags reads) or one ``.mcap`` file.

    Parameters
    ----------
    path : str or Path
        The bag directory (with ``metadata.yaml``) or an ``.mcap`` file.

    Attributes
    ----------
    path : Path
        The bag.
    message_count : int
        Number of messages in the bag.
    start_ns, end_ns : int
        Timestamps of the first and the last message (0 for an empty bag).
    topics : dict of str to TopicMetadata
        The bag's topics, in its order.

    Raises
    ------
    BagError
        If the path does not exist, is not a bag, is a bag that was never finalised
        (use :func:`recover_bag`) or is truncated or corrupt.
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'{self.path}: no such bag')
        if self.path.is_dir() and not (self.path / 'metadata.yaml').exists():
            if any(self.path.glob('*.mcap')):
                raise BagError(f'{self.path}: no metadata.yaml, the recording was not '
                               f'finalised (writer killed?); recover it: recover {self.path}')
            raise BagError(f'{self.path}: not a rosbag2 bag (no metadata.yaml)')
        if self.path.is_dir():
            for part in [self.path / 'metadata.yaml', *self.path.glob('*.mcap')]:
                _require_regular_file(part)
        else:
            _require_regular_file(self.path)
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:    # noqa: BLE001 -- a damaged file can make rosbags raise anything
            raise BagError(f'{self.path}: unreadable bag ({_one_line(exc)}); if its writer was '
                           'killed, recover it with recover_bag') from None
        self._connections = {c.topic: c for c in self._reader.connections}
        count = self._reader.message_count
        self.message_count = count
        self.start_ns = self._reader.start_time if count else 0
        # rosbags' end_time is one past the last message.
        self.end_ns = self._reader.end_time - 1 if count else 0
        self.topics = {
            c.topic: TopicMetadata(c.topic, c.msgtype, c.msgcount,
                                   dump_qos_v9(c.ext.offered_qos_profiles), c.digest)
            for c in self._connections.values()}

    def close(self) -> None:
        """Close the underlying files."""
        self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[BagMessage]:
        """Iterate messages in timestamp order, still serialized.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics (all when omitted).
        start_ns, stop_ns : int, optional
            Only messages with ``start_ns <= timestamp < stop_ns``.

        Yields
        ------
        BagMessage

        Raises
        ------
        BagError
            If a requested topic is not in the bag, or a file turns out corrupt.
        """
        connections = self._select(topics)
        try:
            for conn, timestamp, raw in self._reader.messages(connections, start_ns, stop_ns):
                yield BagMessage(conn.topic, conn.msgtype, timestamp, raw)
        except BagError:
            raise
        except Exception as exc:    # noqa: BLE001 -- e.g. a decompressor's error in a bad chunk
            raise BagError(f'{self.path}: corrupt bag ({_one_line(exc)})') from None

    def decoded_messages(self, topics: Iterable[str] | None = None,
                         start_ns: int | None = None, stop_ns: int | None = None):
        """Iterate messages decoded with rosbags' Jazzy typestore.

        Parameters are those of :meth:`messages`.

        Yields
        ------
        tuple
            ``(topic, msgtype, timestamp_ns, message)``; ``message`` is a rosbags
            message object (attributes named as in the ``.msg`` definition).
        """
        store = jazzy_typestore()
        for m in self.messages(topics, start_ns, stop_ns):
            try:
                msg = store.deserialize_cdr(m.rawdata, m.msgtype)
            except KeyError:
                raise BagError(f"{self.path}: cannot decode '{m.topic}': type "
                               f"'{m.msgtype}' is unknown to the Jazzy typestore") from None
            yield m.topic, m.msgtype, m.timestamp_ns, msg

    def _select(self, topics):
        if topics is None:
            return list(self._connections.values())
        topics = list(topics)
        if missing := [t for t in topics if t not in self._connections]:
            raise BagError(f"{self.path}: no topic {', '.join(missing)} in the bag "
                           f"(it has {', '.join(self._connections) or 'none'})")
        return [self._connections[t] for t in topics]


@dataclass(frozen=True)
class RecoveryReport:
    """The outcome of :func:`recover_bag`.

    Attributes
    ----------
    output : Path
        The new, complete bag.
    message_count : int
        Messages recovered.
    topic_counts : dict of str to int
        Messages recovered per topic.
    damaged_files : list of str
        Source files that ended before their footer or in a damaged chunk.
    """

    output: Path
    message_count: int
    topic_counts: dict
    damaged_files: list


def _require_regular_file(path: Path) -> None:
    """Only regular files are bag files: a FIFO would block the reader forever, a
    directory named ``*.mcap`` cannot be read."""
    if not path.is_file():      # follows symlinks; False for FIFOs, sockets, devices, dirs
        kind = 'a directory' if path.is_dir() else 'not a regular file (FIFO, socket or device?)'
        raise BagError(f'{path}: {kind}; a bag file must be a regular file')


def _one_line(exc: Exception) -> str:
    """An exception as one line: its type when it says nothing, whitespace collapsed."""
    text = ' '.join(str(exc).split())
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


def recover_bag(path, output=None, *, compression: str = 'none') -> RecoveryReport:
    """Rewrite the readable part of an unfinished bag as a new, complete bag.

    Parameters
    ----------
    path : str or Path
        A bag directory (its ``.mcap`` files are read in split order) or one file.
    output : str or Path, optional
        The new bag directory; ``<path>_recovered`` beside the source by default.
        It must not exist.  The source is left untouched.
    compression : {'none', 'zstd', 'lz4'}
        Chunk compression of the new bag.

    Returns
    -------
    RecoveryReport

    Raises
    ------
    BagError
        If there is no MCAP file, a file is not MCAP, or ``output`` exists.
    """
    path = Path(path)
    if path.is_dir():
        sources = sorted(path.glob('*.mcap'), key=_split_index)
        for source in sources:
            _require_regular_file(source)
    elif path.suffix == '.mcap' and path.exists():
        _require_regular_file(path)
        sources = [path]
    else:
        raise BagError(f'{path}: no such bag directory or .mcap file')
    if not sources:
        raise BagError(f'{path}: no .mcap file to recover')
    base = path if path.is_dir() else path.with_suffix('')
    output = Path(output) if output is not None else base.with_name(base.name + '_recovered')
    damaged = []
    with BagWriter(output, compression=compression,
                   custom_data={'recovered_from': str(path)}) as writer:
        for source in sources:
            if not _copy_readable(source, writer):
                damaged.append(source.name)
    return RecoveryReport(output, writer.message_count, writer.topic_counts, damaged)


def _split_index(path: Path):
    match = re.search(r'_(\d+)\.mcap$', path.name)
    return (int(match.group(1)) if match else -1, path.name)


def _copy_readable(source: Path, writer: BagWriter) -> bool:
    """Copy the whole records of ``source`` into ``writer``; True if it ended cleanly."""
    schemas: dict[int, Schema] = {}
    topics: dict[int, str] = {}
    for opcode, body in _whole_records(source):
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):   # only the summary follows
            return True
        try:
            records = _parse(opcode, body)
        except _DAMAGED:
            return False
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                topics[record.id] = record.topic
                if record.topic not in writer.topic_counts:
                    _add_topic(writer, record, schemas.get(record.schema_id), source)
            elif isinstance(record, Message) and record.channel_id in topics:
                writer.write(topics[record.channel_id], record.log_time, record.data,
                             record.publish_time)
    return False


def _whole_records(source: Path) -> Iterator[tuple[int, bytes]]:
    """Yield ``(opcode, body)`` of each complete top-level record of an MCAP file."""
    with open(source, 'rb') as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f'{source}: not an MCAP file')
        while len(head := f.read(_RECORD_HEAD.size)) == _RECORD_HEAD.size:
            opcode, length = _RECORD_HEAD.unpack(head)
            body = f.read(length)
            if len(body) < length:
                return
            yield opcode, body


def _parse(opcode: int, body: bytes) -> list:
    """Schemas, channels and messages of one record (a chunk's after its CRC check)."""
    stream = ReadDataStream(BytesIO(body))
    if opcode == Opcode.CHUNK:
        return breakup_chunk(Chunk.read(stream), validate_crc=True)
    if opcode == Opcode.SCHEMA:
        return [Schema.read(stream)]
    if opcode == Opcode.CHANNEL:
        return [Channel.read(stream)]
    if opcode == Opcode.MESSAGE:
        return [Message.read(stream, len(body))]
    return []


def _add_topic(writer: BagWriter, channel: Channel, schema: Schema | None,
               source: Path) -> None:
    if schema is None:
        raise BagError(f"{source}: channel '{channel.topic}' has no schema")
    qos = channel.metadata.get('offered_qos_profiles', '')
    try:
        profiles = yaml.safe_load(qos) if qos else []
    except yaml.YAMLError:
        raise BagError(f"{source}: unreadable QoS profiles on '{channel.topic}'") from None
    writer.add_topic(channel.topic, schema.name, offered_qos_profiles=profiles,
                     type_hash=channel.metadata.get('topic_type_hash') or None,
                     msgdef=schema.data.decode() if schema.data else None)
