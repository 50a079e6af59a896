"""Every storage file of a rosbag2 MCAP bag, found and scanned (:class:`BagScan`, :func:`scan`):
the files metadata.yaml lists, or the ``.mcap`` files of a folder without one, each read by
:class:`~fumsnake_runs.file_scan.FileScan`; what was read and lost is a
:class:`~fumsnake_runs.losses.Recovery`.
"""

from __future__ import annotations

from pathlib import Path
import re

import yaml

from fumsnake_runs.bag_writer import FileInfo, TopicInfo
from fumsnake_runs.errors import UnreadableBag
from fumsnake_runs.file_scan import FileScan
from fumsnake_runs.losses import Loss, Recovery, TopicRecovery


def needs_rosbags(path: str | Path) -> bool:
    """A bag this module does not scan (sqlite3 storage, file compression): rosbags reads it."""
    meta_path = Path(path) / 'metadata.yaml'
    if not meta_path.is_file():
        return False
    try:
        info = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
        return info.get('storage_identifier') != 'mcap' or bool(info.get('compression_mode'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return False   # BagScan reports the unreadable metadata.yaml and reads the .mcap files


def _file_index(name: str) -> tuple:
    match = re.search(r'_(\d+)\.mcap$', name)
    return (int(match.group(1)) if match else -1, name)


class BagScan:
    """Every storage file of a rosbag2 MCAP bag (a folder, or one ``.mcap`` file).

    Iterate :meth:`messages` once; :attr:`recovery` is complete after it.

    Raises:
        UnreadableBag: no such bag, not an MCAP rosbag2, or (from :meth:`messages`) not one
            storage file readable.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.recovery = Recovery(self.path)
        self.files = self._find_files()
        self.recovery.files = [f.name for f in self.files]
        self.topic_infos: dict[str, TopicInfo] = {}
        self.file_infos: dict[str, FileInfo] = {}   # readable files only

    def _find_files(self) -> list[Path]:
        path = self.path
        if path.is_file() and path.suffix == '.mcap':
            self.recovery.metadata_yaml = None
            return [path]
        if not path.is_dir():
            raise UnreadableBag(f'{path}: not a readable rosbag2 (no such folder)')
        meta_path = path / 'metadata.yaml'
        if meta_path.is_file():
            info = self._metadata(meta_path)
            if info is not None:
                storage = info.get('storage_identifier')
                if storage != 'mcap':
                    raise UnreadableBag(f'{path}: storage {storage!r}: only MCAP bags are '
                                        'scanned record by record')
                if info.get('compression_mode'):
                    raise UnreadableBag(f'{path}: {info["compression_mode"]}-compressed bags '
                                        'are not scanned record by record')
                listed = [path / Path(str(p)).name for p in info.get('relative_file_paths', [])]
                missing = [p for p in listed if not p.is_file()]
                for p in missing:
                    self.recovery.losses.append(Loss(p.name, 0, 0, 'missing file',
                                                     'listed in metadata.yaml, not on disk'))
                present = [p for p in listed if p.is_file()]
                if present:
                    return present
        else:
            self.recovery.metadata_yaml = False
        files = sorted(path.glob('*.mcap'), key=lambda p: _file_index(p.name))
        if not files:
            raise UnreadableBag(f'{path}: not a readable rosbag2 (no metadata.yaml and no .mcap '
                                'file)' if not meta_path.is_file() else
                                f'{path}: not a readable rosbag2 (no storage file)')
        return files

    def _metadata(self, meta_path: Path) -> dict | None:
        try:
            info = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
            if not isinstance(info, dict):
                raise TypeError('not a mapping')
            return info
        except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
            self.recovery.metadata_yaml = False
            self.recovery.losses.append(Loss('metadata.yaml', 0, meta_path.stat().st_size,
                                             'unreadable metadata.yaml', str(exc),
                                             messages={}))
            return None

    def messages(self):
        """Yields (topic, msgtype, log time ns, CDR bytes) of every readable message."""
        recovery = self.recovery
        readable = 0
        errors = []
        for path in self.files:
            scan = FileScan(path)
            info = FileInfo(path.name)
            try:
                for channel, log_ns, data in scan.messages():
                    recovery.note(channel.topic, channel.msgtype, log_ns)
                    info.add(channel.topic, log_ns)
                    if channel.topic not in self.topic_infos:
                        self.topic_infos[channel.topic] = channel.topic_info()
                    yield channel, log_ns, data
            except UnreadableBag as exc:
                errors.append(str(exc))
                recovery.losses.append(Loss(path.name, 0, scan.size, 'unreadable file',
                                            str(exc)))
                recovery.closed = False
                continue
            readable += 1
            for channel in scan.channels.values():
                self.topic_infos.setdefault(channel.topic, channel.topic_info())
                topic = recovery.topics.setdefault(
                    channel.topic, TopicRecovery(channel.topic, channel.msgtype))
                if scan.closed and scan.expected is not None:
                    topic.expected = (topic.expected or 0) + scan.expected.get(channel.id, 0)
            recovery.losses += scan.losses
            recovery.chunks += scan.chunks
            recovery.closed = recovery.closed and scan.closed
            recovery.read_bytes[path.name] = (None if scan.closed else scan.read_to, scan.size)
            for cid, n in scan.unknown.items():
                recovery.unknown_channels[f'{path.name}: channel {cid}'] = n
            self.file_infos[path.name] = info
        if not readable:
            raise UnreadableBag(f'{self.path}: not a readable rosbag2 ({"; ".join(errors)})')
        recovery.closed = recovery.closed and recovery.metadata_yaml is not False


def scan(path: str | Path) -> Recovery:
    """Read every message of a bag (checking every chunk) and say what was read and lost.

    Raises:
        UnreadableBag: nothing of it can be read.
    """
    bag = BagScan(path)
    for _ in bag.messages():
        pass
    return bag.recovery
