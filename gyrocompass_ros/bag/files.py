"""Which files a bag consists of, and the one rule for opening them: regular files only.

A FIFO would block the reading process forever in ``open()`` (and Python retries the
call after a signal handler returns, so even SIGTERM would not end it); a directory,
socket or device is no bag file either.  Every path a tool opens -- ``metadata.yaml``,
each file it names, each ``.mcap`` of a directory without metadata -- goes through
:func:`require_regular_file` before anything opens it.

The files of a bag directory are the ones ``metadata.yaml`` names
(``relative_file_paths`` and ``files[].path``), each taken by its name inside the bag
directory as rosbag2 and rosbags resolve them.  A ``.mcap`` the metadata does not name is
not read, and one warning says so.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path, PurePath

import yaml

from .errors import BagError

METADATA = 'metadata.yaml'


def require_regular_file(path: Path, what: str = 'a bag file') -> None:
    """Raise :class:`BagError` unless ``path`` is a regular file (symlinks followed).

    Parameters
    ----------
    path : Path
        The file about to be opened.
    what : str
        What the file is meant to be, for the message (``'a bag file'``).
    """
    if not path.is_file():      # follows symlinks; False for FIFOs, sockets, devices, dirs
        if not path.exists():
            raise BagError(f'{path}: no such file')
        kind = 'a directory' if path.is_dir() else 'not a regular file (FIFO, socket or device?)'
        raise BagError(f'{path}: {kind}; {what} must be a regular file')


def split_index(path: Path):
    """Sort key of split files: ``bag_2.mcap`` before ``bag_10.mcap``."""
    match = re.search(r'_(\d+)\.mcap$', path.name)
    return (int(match.group(1)) if match else -1, path.name)


def read_metadata(bag: Path) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of ``bag/metadata.yaml``.

    Raises
    ------
    BagError
        If the file is not a regular file, is not YAML, or lacks the mapping or a
        well-formed ``relative_file_paths`` list.
    """
    path = bag / METADATA
    require_regular_file(path, METADATA)
    try:
        document = yaml.safe_load(path.read_bytes())
    except (OSError, yaml.YAMLError, UnicodeDecodeError, ValueError) as exc:
        raise BagError(f"{path}: unreadable ({' '.join(str(exc).split())[:200]})") from None
    info = document.get('rosbag2_bagfile_information') if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{path}: no rosbag2_bagfile_information mapping')
    paths = info.get('relative_file_paths')
    if not isinstance(paths, list) or not all(isinstance(p, str) and p for p in paths):
        raise BagError(f'{path}: relative_file_paths is not a list of file names')
    return info


def named_files(bag: Path, info: dict) -> tuple[list[Path], list[str]]:
    """The files ``metadata.yaml`` names, in its order, and warnings about its file lists.

    ``relative_file_paths`` is the list rosbag2 reads; a path that only ``files[]``
    names is added after them, and the disagreement is a warning.  Each path is taken
    by its name inside ``bag`` (as rosbag2 and rosbags do).
    """
    warnings = []
    listed = [bag / PurePath(p).name for p in info['relative_file_paths']]
    entries = info.get('files') or []
    per_file = [bag / PurePath(e['path']).name for e in entries
                if isinstance(e, dict) and isinstance(e.get('path'), str) and e['path']]
    if extra := [p for p in per_file if p not in listed]:
        warnings.append(f"{bag / METADATA}: files[] names {', '.join(p.name for p in extra)}, "
                        'which relative_file_paths does not')
        listed += list(dict.fromkeys(extra))
    elif missing := [p for p in listed if entries and p not in per_file]:
        warnings.append(f"{bag / METADATA}: files[] does not describe "
                        f"{', '.join(p.name for p in missing)}")
    return list(dict.fromkeys(listed)), warnings


@dataclass
class BagFiles:
    """The files of a bag as a tool reads them.

    Attributes
    ----------
    files : list of Path
        Regular files, in reading order.
    metadata : dict or None
        ``rosbag2_bagfile_information`` when the bag has a readable ``metadata.yaml``.
    missing : list of Path
        Files the metadata names that do not exist.
    warnings : list of str
        One line each: files the metadata does not list, lists that disagree.
    """

    files: list
    metadata: dict | None = None
    missing: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


def bag_files(path: Path, *, metadata_required: bool = True) -> BagFiles:
    """The files of the bag at ``path`` (a directory or one file), all regular.

    Parameters
    ----------
    path : Path
        A bag directory or a single storage file.
    metadata_required : bool
        A directory must have ``metadata.yaml`` (reading a bag).  When False
        (recovering one), a directory without it, or with one that cannot be read
        (then with a warning), is read as its ``*.mcap`` files in split order, and a
        named file that is missing is reported in ``missing`` instead of raised.

    Raises
    ------
    BagError
        If ``path`` does not exist, a file to be read is not a regular file, or (with
        ``metadata_required``) the metadata is missing, unreadable or names a missing
        file.
    """
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    if not path.is_dir():
        require_regular_file(path)
        return BagFiles([path])
    found = sorted((p for p in path.glob('*.mcap')), key=split_index)
    if not (path / METADATA).exists() and not (path / METADATA).is_symlink():
        if metadata_required:
            if found:
                raise BagError(f'{path}: no metadata.yaml, the recording was not finalised '
                               f'(writer killed?); recover it: recover {path}')
            raise BagError(f'{path}: not a rosbag2 bag (no metadata.yaml)')
        result = BagFiles(found)
    else:
        try:
            info = read_metadata(path)
        except BagError as exc:
            if metadata_required or not (path / METADATA).is_file():
                raise
            result = BagFiles(found, warnings=[f'{exc}; reading every *.mcap instead'])
        else:
            named, warnings = named_files(path, info)
            missing = [p for p in named if not p.exists() and not p.is_symlink()]
            if missing and metadata_required:
                raise BagError(f"{path}: metadata.yaml names {', '.join(p.name for p in missing)}, "
                               'which does not exist')
            unlisted = [p for p in found if p not in named]
            if unlisted:
                warnings.append(f"{path}: {', '.join(p.name for p in unlisted)} not in "
                                'metadata.yaml: not read')
            result = BagFiles([p for p in named if p not in missing], info, missing, warnings)
    for file in result.files:
        require_regular_file(file)
    return result
