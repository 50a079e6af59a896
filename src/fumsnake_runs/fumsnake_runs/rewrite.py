"""Make a bag a standard rosbag2 again (:func:`rewrite_bag`), as ``ros2 bag reindex`` does for
metadata.yaml: the readable messages of a file that was not closed or is damaged are
rewritten into a complete MCAP file (the original is kept beside it as ``<file>.orig``) and
metadata.yaml is rebuilt. The command is :mod:`fumsnake_runs.reindex`.
"""

from __future__ import annotations

from pathlib import Path

from fumsnake_runs.bag_scan import BagScan
from fumsnake_runs.bag_writer import FileInfo, McapFileWriter, TopicInfo, write_metadata
from fumsnake_runs.errors import BagError
from fumsnake_runs.file_scan import FileScan
from fumsnake_runs.losses import Recovery

BACKUP_SUFFIX = '.orig'


def rewrite_bag(path: str | Path) -> Recovery:
    """Make a bag a standard rosbag2 again; returns what the scan read and lost.

    A complete bag only gets its metadata.yaml rewritten (as ``ros2 bag reindex`` does). A
    storage file that was not closed or is damaged is rewritten with everything readable in
    it (a new, complete MCAP file under its own name, the original kept as
    ``<file>.orig``), and metadata.yaml is rebuilt from what the files now hold.

    Raises:
        UnreadableBag: nothing of it can be read (then nothing is changed).
        BagError: a path that is not a bag folder, or the rewritten files cannot be written.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise BagError(f'{folder}: reindex takes a bag folder')
    checked = BagScan(folder)
    for _ in checked.messages():
        pass
    recovery = checked.recovery
    damaged = {loss.file for loss in recovery.losses} | {
        name for name, (read_to, _) in recovery.read_bytes.items() if read_to is not None} | {
        key.split(':')[0] for key in recovery.unknown_channels}
    files = []
    topics: dict[str, TopicInfo] = {}
    for path_ in checked.files:
        info = checked.file_infos.get(path_.name)
        if info is None:
            continue    # unreadable: left as it is, not listed
        if path_.name in damaged:
            info = _rewrite(path_)
        files.append(info)
    for name, topic in checked.topic_infos.items():
        topics.setdefault(name, topic)
    try:
        write_metadata(folder, files, list(topics.values()))
    except OSError as exc:
        raise BagError(f'{folder}: cannot write metadata.yaml ({exc.strerror})') from exc
    return recovery


def _rewrite(path: Path) -> FileInfo:
    """Rewrite one storage file with every readable message; keep the original beside it."""
    tmp = path.with_name(path.name + '.reindex.tmp')
    backup = path.with_name(path.name + BACKUP_SUFFIX)
    n = 1
    while backup.exists():
        n += 1
        backup = path.with_name(f'{path.name}{BACKUP_SUFFIX}{n}')
    scan_ = FileScan(path)
    try:
        tmp.unlink(missing_ok=True)
        writer = McapFileWriter(tmp, library='fumsnake_dynamics reindex')
        ids: dict[tuple[str, str], int] = {}
        for channel, log_ns, data in scan_.messages():
            key = (channel.topic, channel.msgtype)
            if key not in ids:
                ids[key] = writer.add_topic(channel.topic_info(), channel.msgdef)
            writer.write(ids[key], log_ns, data)
        for channel in scan_.channels.values():
            if (channel.topic, channel.msgtype) not in ids:
                ids[(channel.topic, channel.msgtype)] = writer.add_topic(channel.topic_info(),
                                                                         channel.msgdef)
        info = writer.close()
        path.replace(backup)
        tmp.replace(path)
    except OSError as exc:
        raise BagError(f'{path}: cannot rewrite ({exc.strerror})') from exc
    info.path = path.name
    return info
