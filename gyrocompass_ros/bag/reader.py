"""Reading rosbag2 bags (with rosbags).

:class:`BagReader` opens a bag directory or a single ``.mcap`` file and iterates its
messages as raw CDR bytes or decoded with rosbags' Jazzy typestore.  Every failure is
a :class:`~gyrocompass_ros.bag.errors.BagError` whose one-line message names the path.

The data files are the truth about a bag; ``metadata.yaml`` says which files they are
(:func:`~gyrocompass_ros.bag.files.bag_files`: regular files only) and its claims are
checked against them.  Opening a bag walks each MCAP file once
(:func:`~gyrocompass_ros.bag.scan.scan_mcap`): every chunk must be whole and pass its
CRC, the summary must match its CRC and the file must be finished, or the bag is refused
as corrupt with a pointer to ``recover`` (which salvages the rest).  The walk counts the
messages, per topic, and their first and last times; where ``metadata.yaml`` says
otherwise, a line in :attr:`BagReader.warnings` says so.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import dump_qos_v9

from .errors import BagError
from .files import METADATA, bag_files
from .scan import McapScan, scan_mcap
from .writer import jazzy_typestore


class BagMessage(NamedTuple):
    """One message of a bag, still serialized."""

    topic: str
    msgtype: str
    timestamp_ns: int
    rawdata: bytes


@dataclass(frozen=True)
class TopicMetadata:
    """What a bag's data files hold of one topic.

    Attributes
    ----------
    name, msgtype : str
        Topic name and message type.
    message_count : int
        Number of messages on the topic (counted in the data).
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
        Number of messages in the bag's data files.
    start_ns, end_ns : int
        Timestamps of the first and the last message (0 for an empty bag).
    topics : dict of str to TopicMetadata
        The topics of the data files, in their order, with their message counts.
    warnings : list of str
        Where ``metadata.yaml`` disagrees with the data files (counts, topics, times,
        files it does not list), one line each.

    Raises
    ------
    BagError
        If the path does not exist, is not a bag, names a file that is not a regular
        file, is a bag that was never finalised or is truncated or corrupt (use
        :func:`~gyrocompass_ros.bag.recover.recover_bag` on those).
    """

    def __init__(self, path):
        self.path = Path(path)
        files = bag_files(self.path)
        self.warnings: list[str] = list(files.warnings)
        mcap = (files.metadata or {}).get('storage_identifier', 'mcap') == 'mcap'
        scans = [self._verified(f) for f in files.files if mcap or f.suffix == '.mcap']
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:    # noqa: BLE001 -- a damaged file can make rosbags raise anything
            raise BagError(f'{self.path}: unreadable bag ({_one_line(exc)}); if its writer was '
                           f'killed or it is damaged, recover it: recover {self.path}') from None
        storages = getattr(self._reader.storage, 'storages', [self._reader.storage])
        # The topics as the data files define them (the first file's connection of each).
        self._connections = {}
        for storage in storages:
            for c in storage.connections:
                self._connections.setdefault(c.topic, c)
        hashes = {}
        if scans:
            counts = Counter()
            for scan in scans:
                for channel_id, n in scan.counts.items():
                    counts[scan.channels[channel_id].topic] += n
                for channel in scan.channels.values():
                    hashes.setdefault(channel.topic, channel.metadata.get('topic_type_hash', ''))
            times = [(s.start_ns, s.end_ns) for s in scans if s.start_ns is not None]
        else:                       # another storage (sqlite3): rosbags counts its rows
            counts = Counter()
            for storage in storages:
                for c in storage.connections:
                    counts[c.topic] += c.msgcount
            meta = [s.metadata for s in storages if s.metadata.message_count]
            times = [(m.start_time, m.end_time - 1) for m in meta]
        self.message_count = sum(counts[t] for t in self._connections)
        self.start_ns = min((t0 for t0, _ in times), default=0)
        self.end_ns = max((t1 for _, t1 in times), default=0)
        self.topics = {
            t: TopicMetadata(t, c.msgtype, counts[t], dump_qos_v9(c.ext.offered_qos_profiles),
                             hashes.get(t) or c.digest)
            for t, c in self._connections.items()}
        if files.metadata is not None:
            self.warnings += _disagreements(self.path / METADATA, files.metadata, self)

    def _verified(self, file: Path) -> McapScan:
        scan = scan_mcap(file)
        problem = next((str(d) for d in scan.damage), None)
        if problem is None and not scan.complete:
            problem = 'it ends without its data end record (the writer did not finish it)'
        if problem is not None:
            raise BagError(f'{self.path}: corrupt bag ({file.name}: {problem}); '
                           f'recover what is readable: recover {self.path}')
        if missing := sorted({c for c in scan.counts if c not in scan.channels}):
            raise BagError(f'{self.path}: corrupt bag ({file.name}: messages of undefined '
                           f'channel {missing[0]}); recover what is readable: recover {self.path}')
        return scan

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


def _disagreements(path: Path, info: dict, bag: BagReader) -> list[str]:
    """One line for each claim of ``metadata.yaml`` that the data files contradict."""
    out = []
    claimed = info.get('message_count')
    if isinstance(claimed, int) and claimed != bag.message_count:
        out.append(f'{path}: claims {claimed} messages; the data files hold {bag.message_count}')
    listed = {}
    for entry in info.get('topics_with_message_count') or []:
        topic = entry.get('topic_metadata') if isinstance(entry, dict) else None
        if isinstance(topic, dict) and isinstance(topic.get('name'), str):
            listed[topic['name']] = (topic.get('type'), entry.get('message_count'))
    for name, (msgtype, count) in listed.items():
        held = bag.topics.get(name)
        if held is None:
            out.append(f"{path}: lists topic '{name}', which the data files do not have")
        elif msgtype != held.msgtype:
            out.append(f"{path}: says '{name}' is {msgtype}; the data files say {held.msgtype}")
        elif isinstance(count, int) and count != held.message_count:
            out.append(f"{path}: claims {count} messages on '{name}'; the data files hold "
                       f'{held.message_count}')
    if unlisted := [t for t in bag.topics if t not in listed]:
        out.append(f"{path}: does not list topic{'s' * (len(unlisted) > 1)} {', '.join(unlisted)}")
    start = (info.get('starting_time') or {}).get('nanoseconds_since_epoch')
    duration = (info.get('duration') or {}).get('nanoseconds')
    if bag.message_count and isinstance(start, int) and isinstance(duration, int) and \
            (start, start + duration) != (bag.start_ns, bag.end_ns):
        out.append(f'{path}: says the messages span {start}..{start + duration} ns; in the data '
                   f'files they span {bag.start_ns}..{bag.end_ns} ns')
    return out


def _one_line(exc: Exception) -> str:
    """An exception as one line: its type when it says nothing, whitespace collapsed."""
    text = ' '.join(str(exc).split())
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__
