"""Recovering what is readable of a bag: a killed writer's, or a damaged one.

:func:`recover_bag` reads the files of a bag -- the ones its ``metadata.yaml`` names,
or every ``*.mcap`` in split order when there is none (a killed recorder leaves none)
-- with :func:`~gyrocompass_ros.bag.scan.scan_mcap`, which skips damaged chunks and
records and resynchronises on the next valid chunk, and writes every intact message
into a new, complete bag.  The report says what came back and what was lost
("5650 of 5711 messages recovered; chunk 1 of bag_0.mcap unreadable").
"""
from __future__ import annotations

import shutil
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path, PurePath

import yaml

from .errors import BagError
from .files import bag_files
from .scan import McapScan, scan_mcap
from .writer import BagWriter

MAX_SHOWN = 3          # losses named in the summary line


@dataclass(frozen=True)
class RecoveryReport:
    """The outcome of :func:`recover_bag`.

    Attributes
    ----------
    output : Path
        The new, complete bag.
    message_count : int
        Messages recovered.
    expected_count : int or None
        Messages the files held, by their own summaries or by what was read plus what
        the damage is known to have cost; None when some loss is of unknown size.
    topic_counts : dict of str to int
        Messages recovered per topic.
    losses : list of str
        One line per unreadable part: ``'chunk 1 (byte 48) of bag_0.mcap unreadable
        (61 messages): CRC mismatch'``.
    warnings : list of str
        One line each: files the metadata does not list or lists but lacks, counts
        that disagree with it, damage that cost nothing (a summary).
    damaged_files : list of str
        Files that lost messages or were never finished (ended early).
    """

    output: Path
    message_count: int
    expected_count: int | None
    topic_counts: dict
    losses: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    damaged_files: list = field(default_factory=list)

    def summary(self) -> str:
        """One line: how many of how many, and what was lost."""
        of = f' of {self.expected_count}' if self.expected_count is not None else ''
        line = f'{self.output}: {self.message_count}{of} messages recovered'
        shown = [loss.split(' unreadable')[0] for loss in self.losses[:MAX_SHOWN]]
        if shown:
            more = len(self.losses) - len(shown)
            line += '; ' + ', '.join(shown) + (f' and {more} more' if more else '') + ' unreadable'
        ended = [f for f in self.damaged_files if not any(f' of {f} ' in loss for loss in self.losses)]
        if ended:
            line += f"; ended early (writer killed?): {', '.join(ended)}"
        return line


class _Copy:
    """Writes the intact messages of one scanned file into the new bag."""

    def __init__(self, writer: BagWriter, source: Path):
        self.writer = writer
        self.source = source
        self.topics: dict[int, str | None] = {}        # channel id -> topic (None: unusable)
        self.unusable: Counter = Counter()            # channel id -> messages lost
        self.reasons: dict[int, tuple] = {}            # channel id -> why it is unusable

    def __call__(self, scan: McapScan, channel_id: int, log_time: int, publish_time: int,
                 data: bytes) -> None:
        if channel_id not in self.topics:
            self.topics[channel_id] = self._topic(scan, channel_id)
        topic = self.topics[channel_id]
        if topic is None:
            self.unusable[channel_id] += 1
            return
        self.writer.write(topic, log_time, data, publish_time)

    def _topic(self, scan: McapScan, channel_id: int) -> str | None:
        channel = scan.channels.get(channel_id)
        if channel is None:
            self.reasons[channel_id] = (f'channel {channel_id}', 'no readable record defines it')
            return None
        if channel.topic in self.writer.topic_counts:
            return channel.topic
        schema = scan.schemas.get(channel.schema_id)
        if schema is None:
            self.reasons[channel_id] = (f"'{channel.topic}'", 'no readable record defines its schema')
            return None
        try:
            self.writer.add_topic(channel.topic, schema.name,
                                  offered_qos_profiles=_profiles(channel.metadata),
                                  type_hash=channel.metadata.get('topic_type_hash') or None,
                                  msgdef=schema.data.decode() if schema.data else None)
        except (BagError, UnicodeDecodeError) as exc:
            self.reasons[channel_id] = (f"'{channel.topic}'", ' '.join(str(exc).split()))
            return None
        return channel.topic

    def losses(self) -> list[str]:
        return [f'{n} messages of {self.reasons[c][0]} of {self.source.name} unreadable: '
                f'{self.reasons[c][1]}' for c, n in self.unusable.items()]


def _profiles(metadata: dict) -> list:
    """The channel's offered QoS profiles if they are what the writer accepts, else none."""
    from .writer import QOS_KEYS

    text = metadata.get('offered_qos_profiles', '')
    try:
        profiles = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        return []
    if isinstance(profiles, list) and all(isinstance(p, dict) and set(QOS_KEYS) <= set(p)
                                          for p in profiles):
        return profiles
    return []


def recover_bag(path, output=None, *, compression: str = 'none') -> RecoveryReport:
    """Rewrite the readable part of a bag (unfinished or damaged) as a new, complete bag.

    Parameters
    ----------
    path : str or Path
        A bag directory or one storage file.  A directory's files are those its
        ``metadata.yaml`` names (a ``.mcap`` it does not name is not read, with a
        warning), or, without metadata, its ``*.mcap`` files in split order.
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
        If there is nothing to read (no such path, no file, a file that is not a
        regular file), ``output`` exists, or not one message could be recovered (then
        no output is left behind).
    """
    path = Path(path)
    files = bag_files(path, metadata_required=False)
    if not files.files:
        raise BagError(f'{path}: no .mcap file to recover')
    warnings = list(files.warnings)
    warnings += [f'{p}: named in metadata.yaml but missing' for p in files.missing]
    base = path if path.is_dir() else path.with_suffix('')
    output = Path(output) if output is not None else base.with_name(base.name + '_recovered')
    losses, damaged, scans, unusable = [], [], [], 0
    with BagWriter(output, compression=compression,
                   custom_data={'recovered_from': str(path)}) as writer:
        try:
            for source in files.files:
                copy = _Copy(writer, source)
                scan = scan_mcap(source, copy)
                scans.append(scan)
                file_losses = _describe(scan) + copy.losses()
                unusable += sum(copy.unusable.values())
                losses += file_losses
                warnings += [f'{source.name}: {d}' for d in scan.damage if not d.lossy]
                if file_losses or scan.lossy or copy.unusable:
                    damaged.append(source.name)
        except BaseException:
            writer.abort()
            shutil.rmtree(output, ignore_errors=True)
            raise
    if writer.message_count == 0:
        shutil.rmtree(output, ignore_errors=True)
        why = losses[0] if losses else 'the files hold no message'
        if unusable:
            why = (f'{unusable} intact messages, but no readable record defines their channels; '
                   f'{why}')
        raise BagError(f'{path}: nothing recovered ({why})')
    expected = [s.expected_count for s in scans]
    total = None if None in expected or files.missing else sum(expected)
    if files.metadata is not None:
        warnings += _disagreements(files.metadata, scans, total)
    return RecoveryReport(output, writer.message_count, total, writer.topic_counts,
                          losses, warnings, damaged)


def _describe(scan: McapScan) -> list[str]:
    name = scan.path.name
    if not scan.message_count and not scan.chunks and any(d.what == 'the start' for d in scan.damage):
        return [f'{name} unreadable: not an MCAP file']
    return [f"{str(d).replace(' unreadable', f' of {name} unreadable', 1)}"
            for d in scan.damage if d.lossy]


def _disagreements(info: dict, scans: list[McapScan], total: int | None) -> list[str]:
    """Where ``metadata.yaml``'s counts differ from what the files hold."""
    out = []
    claimed = info.get('message_count')
    if total is not None and isinstance(claimed, int) and claimed != total:
        out.append(f'metadata.yaml claims {claimed} messages; the files hold {total}')
    per_file = {PurePath(e['path']).name: e.get('message_count') for e in info.get('files') or []
                if isinstance(e, dict) and isinstance(e.get('path'), str)}
    for scan in scans:
        held = scan.expected_count
        claim = per_file.get(scan.path.name)
        if held is not None and isinstance(claim, int) and claim != held:
            out.append(f'metadata.yaml claims {claim} messages in {scan.path.name}; it holds {held}')
    return out
