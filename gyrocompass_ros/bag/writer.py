"""Writing rosbag2 bags: metadata version 9, MCAP storage, raw CDR messages.

A bag is a directory laid out as ``ros2 bag record -s mcap`` lays it out::

    <bag>/metadata.yaml
    <bag>/<bag>_0.mcap  [<bag>_1.mcap ...]     one file per split

Each ``.mcap`` has profile ``ros2``, one ``ros2msg`` schema per message type (the
definition followed by its dependencies, as rosbag2 writes it), one ``cdr`` channel
per topic whose metadata holds ``offered_qos_profiles`` (YAML) and ``topic_type_hash``
(RIHS01), chunks compressed with none, zstd or lz4, and at the end a ``rosbag2``
metadata record, the summary, statistics and indexes.  ``metadata.yaml`` lists every
file with its start, duration and message count, and every topic with its offered QoS
profiles and type hash.

Why the storage is written with the ``mcap`` library and not with rosbags' Writer:
rosbags 0.11.9 keeps each 1 MiB chunk in memory until it is full and flushes nothing
before ``close()`` (a killed recorder would lose minutes of data at the contract's
rates), compresses chunks with zstd only, and writes one file per bag.  The ``mcap``
Writer compresses chunks with zstd or lz4 and has an explicit ``flush()``, and
splitting is a matter of finishing one file and starting the next.  rosbags still
provides the message definitions and RIHS01 hashes (its Jazzy typestore), and it reads
the bags back (see :mod:`gyrocompass_ros.bag.reader`).
"""
from __future__ import annotations

import functools
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import yaml
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.typesys import Stores, get_typestore

from .errors import BagError

METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
LIBRARY = 'gyrocompass_ros.bag'
COMPRESSIONS = {
    'none': CompressionType.NONE,
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
}
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
DEFAULT_CHUNK_SIZE = 1024 * 1024
DEFAULT_FLUSH_INTERVAL_S = 0.5


@functools.lru_cache(maxsize=1)
def jazzy_typestore():
    """Return rosbags' typestore of the ROS 2 Jazzy message types (built once)."""
    return get_typestore(Stores.ROS2_JAZZY)


def message_definition(msgtype: str) -> tuple[str, str]:
    """Return the ``ros2msg`` definition and the RIHS01 hash of a Jazzy message type.

    Parameters
    ----------
    msgtype : str
        Type name such as ``'sensor_msgs/msg/Imu'``.

    Returns
    -------
    tuple of str
        The definition with its dependencies concatenated as rosbag2 stores it, and
        the type description hash ``'RIHS01_<hex>'``.

    Raises
    ------
    BagError
        If the type is not one of rosbags' Jazzy types.
    """
    store = jazzy_typestore()
    if msgtype not in store.types:
        raise BagError(f"message type '{msgtype}' is unknown to the Jazzy typestore: "
                       'give its definition and RIHS01 hash explicitly')
    msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
    return msgdef, store.hash_rihs01(msgtype)


def _bag_file_name(bag: Path, index: int) -> str:
    return f'{bag.name}_{index}.mcap'


@dataclass
class _Topic:
    name: str
    msgtype: str
    msgdef: str
    type_hash: str
    offered_qos_profiles: list
    message_count: int = 0


@dataclass
class _File:
    path: Path
    start_ns: int = 0
    end_ns: int = 0
    message_count: int = 0
    schemas: dict = field(default_factory=dict)     # msgtype -> schema id
    channels: dict = field(default_factory=dict)    # topic -> channel id


class BagWriter:
    """Write raw CDR messages into a new rosbag2 bag with MCAP storage.

    The bag directory is created by the constructor (never overwritten) and completed
    by :meth:`close`, which writes the MCAP summaries and ``metadata.yaml``; use it as
    a context manager.  Chunks are written out at least every ``flush_interval_s`` of
    wall time, so when the writing process is killed everything written until then
    can be recovered with :func:`gyrocompass_ros.bag.recover.recover_bag`.

    Parameters
    ----------
    path : str or Path
        The bag directory to create; it must not exist.
    compression : {'none', 'zstd', 'lz4'}
        MCAP chunk compression.
    split_size_bytes : int
        Start a new file once the current one reaches this size (the chunk in
        progress counted uncompressed, so compressed files split a little early);
        0 never splits.
    split_duration_ns : int
        Start a new file once its messages span this much time; 0 never splits.
    chunk_size : int
        Uncompressed size at which a chunk is closed even before the flush interval.
    flush_interval_s : float
        Longest wall time a message stays in memory before it is written to the file.
    custom_data : mapping of str to str, optional
        Stored as ``custom_data`` in ``metadata.yaml``.

    Raises
    ------
    BagError
        If ``path`` exists or cannot be created, or an argument is invalid.
    """

    def __init__(self, path, *, compression: str = 'none', split_size_bytes: int = 0,
                 split_duration_ns: int = 0, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 custom_data: Mapping[str, str] | None = None):
        if compression not in COMPRESSIONS:
            raise BagError(f"compression '{compression}' is not one of "
                           f"{', '.join(COMPRESSIONS)}")
        if split_size_bytes < 0 or split_duration_ns < 0:
            raise BagError('split size and duration must be >= 0 (0 disables splitting)')
        if chunk_size <= 0 or flush_interval_s <= 0:
            raise BagError('chunk_size and flush_interval_s must be > 0')
        self.path = Path(path)
        self.compression = compression
        self._split_size = split_size_bytes
        self._split_duration = split_duration_ns
        self._chunk_size = chunk_size
        self._flush_interval = flush_interval_s
        self._custom_data = dict(custom_data) if custom_data else None
        self._topics: dict[str, _Topic] = {}
        self._files: list[_File] = []
        self._mcap: McapWriter | None = None
        self._stream = None
        self._pending_bytes = 0
        self._last_flush = time.monotonic()
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagError(f'{self.path} exists already; not overwriting it: '
                           'choose a new output directory') from None
        except OSError as exc:
            raise BagError(f'cannot create bag directory {self.path}: {exc}') from None
        self._start_file()

    # -- public API -------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has completed the bag."""
        return self._mcap is None

    @property
    def message_count(self) -> int:
        """Number of messages written so far."""
        return sum(t.message_count for t in self._topics.values())

    @property
    def topic_counts(self) -> dict[str, int]:
        """Messages written so far per topic, in the order the topics were added."""
        return {name: t.message_count for name, t in self._topics.items()}

    @property
    def files(self) -> list[Path]:
        """The ``.mcap`` files of the bag so far."""
        return [f.path for f in self._files]

    def add_topic(self, name: str, msgtype: str, *,
                  offered_qos_profiles: Sequence[Mapping] = (),
                  type_hash: str | None = None, msgdef: str | None = None) -> None:
        """Declare a topic before writing its messages.

        Parameters
        ----------
        name : str
            Fully qualified topic name, e.g. ``'/platform/tilt'``.
        msgtype : str
            Message type, e.g. ``'geometry_msgs/msg/Vector3Stamped'``.
        offered_qos_profiles : sequence of mapping
            The publishers' QoS profiles in rosbag2's version-9 form (keys
            :data:`QOS_KEYS`; policies as lower-case names, durations as
            ``{'sec': s, 'nsec': ns}``).
        type_hash : str, optional
            RIHS01 type hash; taken from rosbags' Jazzy typestore when omitted.
        msgdef : str, optional
            ``ros2msg`` definition with dependencies; from the typestore when omitted.

        Raises
        ------
        BagError
            If the bag is closed, the topic exists, the type is unknown or a QoS
            profile lacks a key.
        """
        self._check_open()
        if name in self._topics:
            raise BagError(f"{self.path}: topic '{name}' was added already")
        if msgdef is None or type_hash is None:
            known_def, known_hash = message_definition(msgtype)
            msgdef = known_def if msgdef is None else msgdef
            type_hash = known_hash if type_hash is None else type_hash
        profiles = [dict(p) for p in offered_qos_profiles]
        for profile in profiles:
            if missing := [k for k in QOS_KEYS if k not in profile]:
                raise BagError(f"{self.path}: QoS profile of '{name}' lacks {missing}")
        topic = _Topic(name, msgtype, msgdef, type_hash, profiles)
        self._topics[name] = topic
        self._register(topic)

    def write(self, topic: str, timestamp_ns: int, data: bytes,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized message.

        Parameters
        ----------
        topic : str
            A topic declared with :meth:`add_topic`.
        timestamp_ns : int
            Receive (log) time in nanoseconds; the bag's time axis.
        data : bytes
            The CDR-serialized message exactly as received.
        publish_time_ns : int, optional
            Publish time in nanoseconds; ``timestamp_ns`` when omitted.

        Raises
        ------
        BagError
            If the bag is closed, the topic is unknown or the timestamp is negative.
        """
        t = self._writable(topic, timestamp_ns)
        current = self._files[-1]
        if current.message_count and self._split_due(current, timestamp_ns):
            self._split()
            current = self._files[-1]
        self._mcap.add_message(
            channel_id=current.channels[topic], log_time=timestamp_ns, data=data,
            publish_time=timestamp_ns if publish_time_ns is None else publish_time_ns)
        if current.message_count == 0:
            current.start_ns = current.end_ns = timestamp_ns
        else:
            current.start_ns = min(current.start_ns, timestamp_ns)
            current.end_ns = max(current.end_ns, timestamp_ns)
        current.message_count += 1
        t.message_count += 1
        self._pending_bytes += len(data)
        if time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def _writable(self, topic: str, timestamp_ns: int):
        """The topic's record, once the bag is open, the topic added and the time not negative."""
        self._check_open()
        try:
            t = self._topics[topic]
        except KeyError:
            raise BagError(f"{self.path}: topic '{topic}' was not added") from None
        if timestamp_ns < 0:
            raise BagError(f"{self.path}: negative timestamp {timestamp_ns} on '{topic}'")
        return t

    def write_many(self, topic: str, timestamp_ns: int, data: Sequence[bytes],
                   publish_time_ns: Sequence[int]) -> None:
        """Append many serialized messages of one topic received at one time, in order: what
        :meth:`write` does for each, with the checks made once (a recorder taking the messages
        waiting behind one writes thousands a second).  ``publish_time_ns`` gives each one's
        publish time.  A bag that splits writes them one by one (a split may fall between two)."""
        if len(data) != len(publish_time_ns):
            raise BagError(f'{self.path}: {len(data)} messages but {len(publish_time_ns)} publish times')
        if self._split_size or self._split_duration:
            for d, p in zip(data, publish_time_ns):
                self.write(topic, timestamp_ns, d, p)
            return
        t = self._writable(topic, timestamp_ns)
        if not data:
            return
        current = self._files[-1]
        add, channel = self._mcap.add_message, current.channels[topic]
        size = 0
        for d, p in zip(data, publish_time_ns):
            add(channel, timestamp_ns, d, p)
            size += len(d)
        if current.message_count == 0:
            current.start_ns = current.end_ns = timestamp_ns
        else:
            current.start_ns = min(current.start_ns, timestamp_ns)
            current.end_ns = max(current.end_ns, timestamp_ns)
        current.message_count += len(data)
        t.message_count += len(data)
        self._pending_bytes += size
        if time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def flush(self) -> None:
        """Write the chunk in progress and hand everything to the operating system."""
        self._check_open()
        self._mcap.flush()
        self._pending_bytes = 0
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Complete the bag: MCAP summary and footer, then ``metadata.yaml``.

        Calling it again does nothing.
        """
        if self.closed:
            return
        try:
            self._finish_file()
            info = self._bag_info()
            tmp = self.path / 'metadata.yaml.tmp'
            with open(tmp, 'w', encoding='utf-8') as f:
                yaml.safe_dump({'rosbag2_bagfile_information': info}, f, sort_keys=False)
            os.replace(tmp, self.path / 'metadata.yaml')
        except OSError as exc:      # e.g. ENOSPC: what reached the disk can be recovered
            self.abort()
            raise BagError(f'{self.path}: the bag could not be finalised ({exc.strerror or exc}); '
                           f'what reached the disk is recoverable: recover {self.path}') from None

    def abort(self) -> None:
        """Give up the bag without finishing it: close the file, write nothing more.

        The bag is then what a killed writer leaves (no summary, no ``metadata.yaml``),
        for :func:`~gyrocompass_ros.bag.recover.recover_bag`.
        """
        stream, self._stream, self._mcap = self._stream, None, None
        if stream is not None:
            try:
                stream.close()
            except OSError:
                pass

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        # Even after an error, what was written is worth a complete bag.
        self.close()

    # -- internals --------------------------------------------------------------------

    def _check_open(self) -> None:
        if self.closed:
            raise BagError(f'{self.path}: the bag is closed')

    def _split_due(self, current: _File, timestamp_ns: int) -> bool:
        if self._split_size and (self._stream.tell() + self._pending_bytes
                                 >= self._split_size):
            return True
        return bool(self._split_duration
                    and timestamp_ns - current.start_ns >= self._split_duration)

    def _start_file(self) -> None:
        path = self.path / _bag_file_name(self.path, len(self._files))
        try:
            self._stream = open(path, 'xb')
        except OSError as exc:
            raise BagError(f'cannot create {path}: {exc}') from None
        self._mcap = McapWriter(self._stream, chunk_size=self._chunk_size,
                                compression=COMPRESSIONS[self.compression])
        self._mcap.start(profile='ros2', library=LIBRARY)
        self._files.append(_File(path))
        self._pending_bytes = 0
        self._last_flush = time.monotonic()
        for topic in self._topics.values():
            self._register(topic)

    def _register(self, topic: _Topic) -> None:
        """Add the topic's schema (once per type) and channel to the current file."""
        current = self._files[-1]
        if topic.msgtype not in current.schemas:
            current.schemas[topic.msgtype] = self._mcap.register_schema(
                name=topic.msgtype, encoding='ros2msg', data=topic.msgdef.encode())
        qos_yaml = (yaml.safe_dump(topic.offered_qos_profiles, sort_keys=False)
                    if topic.offered_qos_profiles else '')
        current.channels[topic.name] = self._mcap.register_channel(
            topic=topic.name, message_encoding='cdr',
            schema_id=current.schemas[topic.msgtype],
            metadata={'offered_qos_profiles': qos_yaml, 'topic_type_hash': topic.type_hash})

    def _split(self) -> None:
        self._finish_file()
        self._start_file()

    def _finish_file(self) -> None:
        self._mcap.flush()
        self._mcap.add_metadata('rosbag2', {
            'serialized_metadata': yaml.safe_dump(self._bag_info(), sort_keys=False)})
        self._mcap.finish()
        self._stream.close()
        self._mcap = None
        self._stream = None

    def _bag_info(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping for the files so far."""
        used = [f for f in self._files if f.message_count]
        start = min((f.start_ns for f in used), default=0)
        end = max((f.end_ns for f in used), default=0)
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': t.name,
                    'type': t.msgtype,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': t.offered_qos_profiles,
                    'type_description_hash': t.type_hash,
                 },
                 'message_count': t.message_count}
                for t in self._topics.values()],
            # Chunk compression lives inside the MCAP files; rosbag2's file/message
            # compression is not used.
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path.name for f in self._files],
            'files': [
                {'path': f.path.name,
                 'starting_time': {'nanoseconds_since_epoch': f.start_ns},
                 'duration': {'nanoseconds': f.end_ns - f.start_ns},
                 'message_count': f.message_count}
                for f in self._files],
            'custom_data': self._custom_data,
            'ros_distro': ROS_DISTRO,
        }
