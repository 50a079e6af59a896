"""What a scan of a bag read and what it lost: each unreadable region (:class:`Loss`), each
topic's messages (:class:`TopicRecovery`) and the bag's account (:class:`Recovery`), with the
text the summary, analyze and reindex print.

Bag times are nanoseconds since the epoch (MCAP log time = the recorder's receive time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


def counted(n: int, noun: str) -> str:
    return f'{n} {noun}' + ('' if n == 1 else 's')


@dataclass
class Loss:
    """A region of a storage file that could not be read, and what it held."""

    file: str
    offset: int                  # byte offset of the region in the file
    length: int                  # bytes
    what: str                    # 'damaged chunk', 'incomplete chunk', 'unreadable bytes', ...
    reason: str
    start_ns: int | None = None  # log-time span the region covered, when known
    end_ns: int | None = None
    messages: dict | None = None  # topic -> messages lost in it, when the file says; else None

    def text(self, t0_ns: int) -> str:
        span = ''
        if self.start_ns is not None and self.end_ns is not None:
            span = f', {(self.start_ns - t0_ns) * 1e-9:.2f}-{(self.end_ns - t0_ns) * 1e-9:.2f} s'
        held = ''
        if self.messages is not None:
            n = sum(self.messages.values())
            held = (f', {counted(n, "message")} on {counted(len(self.messages), "topic")}' if n
                    else ', no messages')
        return (f'{self.what} in {self.file} at byte {self.offset} ({self.length} bytes'
                f'{span}{held}): {self.reason}')

    def as_dict(self) -> dict:
        return {'file': self.file, 'offset': self.offset, 'length': self.length,
                'what': self.what, 'reason': self.reason, 'start_ns': self.start_ns,
                'end_ns': self.end_ns, 'messages': self.messages}


@dataclass
class TopicRecovery:
    topic: str
    msgtype: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    expected: int | None = None   # from the file's statistics (a closed file), else None


@dataclass
class Recovery:
    """What a scan of a bag read, and what it lost."""

    path: Path
    files: list = field(default_factory=list)      # storage file names, in order
    closed: bool = True            # every file has its summary and footer, and metadata.yaml
    metadata_yaml: bool | None = True   # None: one .mcap file was read, not a bag folder
    topics: dict = field(default_factory=dict)     # topic -> TopicRecovery
    losses: list = field(default_factory=list)     # [Loss]
    chunks: int = 0                # chunks read and checked
    read_bytes: dict = field(default_factory=dict)  # file -> (bytes read, file size)
    unknown_channels: dict = field(default_factory=dict)  # 'file: channel id' -> messages
    undecodable: dict = field(default_factory=dict)  # topic -> messages that do not deserialize
    checked: bool = True           # False: read by rosbags (sqlite3, file compression)

    @property
    def complete(self) -> bool:
        """Nothing is missing: every file closed, no damage, every message decodable."""
        return (self.closed and not self.losses and not self.unknown_channels
                and not self.undecodable)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def start_ns(self) -> int | None:
        firsts = [t.first_ns for t in self.topics.values() if t.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        lasts = [t.last_ns for t in self.topics.values() if t.last_ns is not None]
        return max(lasts) if lasts else None

    @property
    def files_closed(self) -> bool:
        return all(read_to is None for read_to, _ in self.read_bytes.values())

    def lost_messages(self) -> dict | None:
        """topic -> messages lost, when the files say; None when a count is unknown (a file
        that was not closed cannot say what its writer still held)."""
        lost: dict[str, int] = {}
        expected = [t for t in self.topics.values() if t.expected is not None]
        if self.files_closed and expected:
            for t in expected:
                if t.expected > t.count:
                    lost[t.topic] = t.expected - t.count
        elif self.files_closed:
            for loss in self.losses:
                if loss.messages is None:
                    return None
                for topic, n in loss.messages.items():
                    lost[topic] = lost.get(topic, 0) + n
        else:
            return None
        for topic, n in self.undecodable.items():
            lost[topic] = lost.get(topic, 0) + n
        return lost

    def note(self, topic: str, msgtype: str, log_ns: int) -> None:
        t = self.topics.get(topic)
        if t is None:
            t = self.topics[topic] = TopicRecovery(topic, msgtype)
        t.count += 1
        t.first_ns = log_ns if t.first_ns is None else min(t.first_ns, log_ns)
        t.last_ns = log_ns if t.last_ns is None else max(t.last_ns, log_ns)

    def _t0(self, t0_ns) -> int:
        if t0_ns is not None:
            return t0_ns
        starts = [self.start_ns] + [loss.start_ns for loss in self.losses]
        starts = [t for t in starts if t is not None]
        return min(starts) if starts else 0

    def _recovered_text(self, t0: int) -> str:
        if not self.message_count:
            return 'no message'
        return (f'{counted(self.message_count, "message")} on '
                f'{counted(len(self.topics), "topic")}, '
                f'{(self.start_ns - t0) * 1e-9:.2f}-{(self.end_ns - t0) * 1e-9:.2f} s, '
                f'from {self.chunks} checked chunks')

    def problems(self, t0_ns: int | None = None) -> list[str]:
        """Each thing that is missing or damaged, as one phrase."""
        t0 = self._t0(t0_ns)
        out = []
        for name, (read_to, size) in self.read_bytes.items():
            if read_to is not None:
                out.append(f'{name} was not closed (its writer stopped before writing the '
                           f'summary and footer): read up to byte {read_to} of {size}, the end '
                           'of its last complete record')
        if self.metadata_yaml is False:
            out.append('no metadata.yaml')
        out += [loss.text(t0) for loss in self.losses]
        if self.unknown_channels:
            out.append(f'{sum(self.unknown_channels.values())} messages on channels whose '
                       f'definition was lost ({", ".join(self.unknown_channels)})')
        if self.undecodable:
            out.append(f'{sum(self.undecodable.values())} messages that do not deserialize ('
                       + ', '.join(f'{t}: {n}' for t, n in sorted(self.undecodable.items()))
                       + ')')
        return out

    def error_line(self, t0_ns: int | None = None) -> str:
        """One sentence: what is damaged or missing, and what was read nonetheless."""
        t0 = self._t0(t0_ns)
        lost = self.lost_messages()
        lost_text = (f'{counted(sum(lost.values()), "message")} on {counted(len(lost), "topic")}'
                     if lost is not None
                     else 'what the writer had not yet written (the file cannot say how much)'
                     if not self.files_closed else 'an unknown number of messages')
        return (f'{self.path}: partial bag: ' + '; '.join(self.problems(t0)) +
                f'. Lost: {lost_text}. Read: {self._recovered_text(t0)}.')

    def lines(self, t0_ns: int | None = None, *, advice: bool = True) -> list[str]:
        """The summary's section on the bag itself (``advice``: how to repair it)."""
        t0 = self._t0(t0_ns)
        if self.complete:
            how = 'every chunk checked' if self.checked else 'read by rosbags, not checked'
            return [f'Bag: complete ({how}): {self._recovered_text(t0)}']
        out = ['Bag: PARTIAL: analysed what could be read',
               f'  read: {self._recovered_text(t0)}']
        out += [f'  lost: {problem}' for problem in self.problems(t0)]
        lost = self.lost_messages()
        if lost:
            out.append('  messages lost per topic: ' + ', '.join(
                f'{t} {n}' for t, n in sorted(lost.items())))
        elif lost is None:
            out.append('  messages lost per topic: unknown (the file does not say: see each '
                       "stream's last time below)")
        for topic in sorted(self.topics.values(), key=lambda t: t.topic):
            if topic.last_ns is not None:
                out.append(f'  {topic.topic}: read up to {(topic.last_ns - t0) * 1e-9:.2f} s')
        if advice:
            out.append(f'  `ros2 run fumsnake_dynamics reindex {self.path}` makes it a standard '
                       'bag again (the original files are kept)')
        return out

    def as_dict(self) -> dict:
        return {'complete': self.complete, 'closed': self.closed, 'checked': self.checked,
                'metadata_yaml': self.metadata_yaml, 'files': list(self.files),
                'messages': self.message_count, 'chunks': self.chunks,
                'start_ns': self.start_ns, 'end_ns': self.end_ns,
                'losses': [loss.as_dict() for loss in self.losses],
                'lost_messages': self.lost_messages(),
                'unknown_channels': dict(self.unknown_channels),
                'undecodable': dict(self.undecodable),
                'topics': {t.topic: {'count': t.count, 'expected': t.expected,
                                     'first_ns': t.first_ns, 'last_ns': t.last_ns}
                           for t in self.topics.values()}}
