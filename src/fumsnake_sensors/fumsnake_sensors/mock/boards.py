"""Mock link boards on a pseudo-terminal: answer POLL frames with readings from a data source.

No rclpy. ``PtyBoards`` opens a pty, points ``link_path`` (a symlink) at its slave side, and
runs a thread that decodes the host's POLL frames with the real decoder and answers every board
of the bus in address order, exactly as the firmware contract says (on a pty the RS-485 reply
slots collapse to back-to-back frames). Closing it closes the pty: the host sees the plug
pulled.

What the boards read comes from one object, ``source.raw_readings(board, t) -> (cells, ir,
status)`` at scene time ``t`` (by default the scripted scene's :class:`SceneBoards`; a physics
plant can take its place). The scene's scripted faults (silences, corruption, line noise) and
the run-time fault switches (:class:`BusFaults`, :meth:`PtyBoards.set_present`,
:meth:`PtyBoards.inject_status`) act on the wire, whatever the source.

While the thread runs, only the thread opens and closes the pty: :meth:`PtyBoards.set_present`
hands it the change through a wake-up pipe and waits until it is done (closing the master from
another thread while the serving thread sits in select() on it defers the pty's hang-up, so a
client could go on writing to an "unplugged" adapter; the mock servo bus measured this, see
fumsnake_driver.mock.pty_server).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import logging
import os
from pathlib import Path
import select
import threading
import time
import tty
from typing import Protocol

from fumsnake_sensors.calibration import BoardCalibration, LinkSensorsConfig
from fumsnake_sensors.linkboard import (
    BROADCAST,
    STATUS_BITS,
    STATUS_POWER_UP,
    Decoder,
    PollFrame,
    encode_data,
)
from fumsnake_sensors.mock.scripted_scene import Scene, SceneBoards

_LOG = logging.getLogger('fumsnake_sensors.mock.boards')
#: Niceness of the serving thread (as the mock servo bus's).
SERVE_NICE = -10
#: How long ``set_present`` waits for the serving thread to plug or unplug the pty.
PRESENCE_TIMEOUT_S = 2.0
#: Poll arrivals remembered (``poll_log``): ten minutes at 100 Hz.
POLL_LOG_LEN = 60_000
_IDLE_S = 0.05


class ReadingSource(Protocol):
    """Where the boards' readings come from (the scene, or a physics plant)."""

    def raw_readings(self, board: BoardCalibration, t: float) -> tuple[tuple[int, ...],
                                                                      tuple[int, ...], int]:
        """(8 cell counts, 8 IR counts, status bits) of ``board`` at scene time ``t`` (s)."""
        ...


@dataclass(frozen=True)
class BusFaults:
    """Run-time fault switches of the bus (on top of the scene's scripted ones)."""

    silent_links: frozenset[str] = frozenset()   # boards that do not answer
    corrupt_every_n: int = 0                     # every n-th reply of every board corrupted

    def __post_init__(self):
        if isinstance(self.corrupt_every_n, bool) or not isinstance(self.corrupt_every_n, int) \
                or self.corrupt_every_n < 0:
            raise ValueError(f'corrupt_every_n must be an integer >= 0 (0 = off), got '
                             f'{self.corrupt_every_n!r}')


def parse_status_events(entries, links) -> list[tuple[str, int]]:
    """``['link2.brown_out', 'link2.power_up', 'link4.ir_fault']`` -> [(link, bits), ...] with
    the bits of one link OR-ed together, in the order the links first appear.

    Raises:
        ValueError: an entry is not ``<link>.<bit>``, names a link not in ``links`` or a bit not
            in ``linkboard.STATUS_BITS``.
    """
    out: dict[str, int] = {}
    for entry in entries:
        link, sep, bit = str(entry).partition('.')
        if not sep or link not in links or bit not in STATUS_BITS:
            raise ValueError(f'status_events entry {entry!r} must be <link>.<bit> with <link> '
                             f'one of {", ".join(sorted(links))} and <bit> one of '
                             f'{", ".join(STATUS_BITS)}')
        out[link] = out.get(link, 0) | STATUS_BITS[bit]
    return list(out.items())


class PtyBoards:
    """The boards of every link of the robot, on one emulated RS-485 bus (a pty)."""

    def __init__(self, config: LinkSensorsConfig, scene: Scene, link_path: str | Path, *,
                 clock=time.monotonic, source: ReadingSource | None = None,
                 present: bool = True, faults: BusFaults = BusFaults()):
        self.config = config
        self.scene = SceneBoards(config, scene)
        self.source: ReadingSource = self.scene if source is None else source
        self.link_path = Path(link_path)
        self._clock = clock
        self._t0 = clock()
        self._boards = sorted(config.boards, key=lambda b: b.address)
        self._links = {b.link for b in self._boards}
        self._address = {b.link: b.address for b in self._boards}
        self._first = {b.address: True for b in self._boards}
        self._replies = {b.address: 0 for b in self._boards}
        self._pending_status: dict[int, int] = {}
        self._decoder = Decoder()
        self._lock = threading.Lock()
        self._faults = faults
        self.check_faults(faults)
        self.polls = 0
        self.frames_sent = 0
        self.frames_corrupted = 0
        self.status_events_sent = 0
        self.write_errors = 0
        self.unplugs = 0
        #: (monotonic arrival time, address, seq) of every POLL read from the line, oldest first
        self.poll_log: deque[tuple[float, int, int]] = deque(maxlen=POLL_LOG_LEN)
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ''
        self._presence_request: tuple[bool, threading.Event] | None = None
        self._wake_r, self._wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._stop = threading.Event()
        if present:
            self._open()
        self._thread = threading.Thread(target=self._run, name='mock-link-boards', daemon=True)
        self._thread.start()

    # -- state -----------------------------------------------------------------------------
    def scene_time(self) -> float:
        return self._clock() - self._t0

    @property
    def present(self) -> bool:
        return self._master is not None

    @property
    def slave_name(self) -> str:
        """The pty slave's device path ('' while unplugged)."""
        return self._slave_name

    @property
    def faults(self) -> BusFaults:
        return self._faults

    # -- fault switches --------------------------------------------------------------------
    def check_faults(self, faults: BusFaults) -> None:
        """Raises ValueError naming a link this robot does not have."""
        unknown = sorted(set(faults.silent_links) - self._links)
        if unknown:
            raise ValueError(f'silent_links: no board {", ".join(unknown)} on this robot '
                             f'(links: {", ".join(sorted(self._links))})')

    def set_faults(self, faults: BusFaults) -> None:
        """Replace the run-time fault switches (raises ValueError for an unknown link)."""
        self.check_faults(faults)
        with self._lock:
            self._faults = faults

    def inject_status(self, link: str, bits: int) -> None:
        """Set ``bits`` in the status byte of the next frame ``link`` sends (once)."""
        if link not in self._links:
            raise ValueError(f'no board {link!r} on this robot (links: '
                             f'{", ".join(sorted(self._links))})')
        if not 0 < bits <= 0xFF:
            raise ValueError(f'status bits must be in 1..0xFF, got {bits!r}')
        with self._lock:
            address = self._address[link]
            self._pending_status[address] = self._pending_status.get(address, 0) | bits

    def set_present(self, present: bool) -> None:
        """Plug (True) or unplug (False) the emulated adapter; returns once it is done, so the
        host's next read or write after an unplug fails."""
        if not self._thread.is_alive():
            self._apply_presence(present)
            return
        done = threading.Event()
        with self._lock:
            self._presence_request = (present, done)
        self._wake()
        if not done.wait(PRESENCE_TIMEOUT_S):
            if self._thread.is_alive():
                raise TimeoutError(f'mock link boards on {self.link_path}: the serving thread '
                                   f'did not {"plug" if present else "unplug"} the pty within '
                                   f'{PRESENCE_TIMEOUT_S} s')
            self._apply_presence(present)   # the thread stopped meanwhile

    # -- the pty ---------------------------------------------------------------------------
    def _apply_presence(self, present: bool) -> None:
        if present:
            self._open()
        elif self._master is not None:
            self._close()
            self.unplugs += 1

    def _open(self) -> None:
        if self._master is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)   # before anyone can open it: no line discipline, no echo
        name = os.ttyname(slave)
        tmp = self.link_path.with_name(self.link_path.name + f'.{os.getpid()}.tmp')
        tmp.unlink(missing_ok=True)
        os.symlink(name, tmp)
        os.replace(tmp, self.link_path)
        with self._lock:
            self._decoder = Decoder()   # a fresh line: no half poll from before
            self._master, self._slave, self._slave_name = master, slave, name

    def _close(self) -> None:
        if self._master is None:
            return
        # unpublish the path first, so nobody opens a pty that is about to disappear
        try:
            if self.link_path.is_symlink() and os.readlink(self.link_path) == self._slave_name:
                self.link_path.unlink()
        except OSError:
            pass
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        with self._lock:
            self._master = self._slave = None
            self._slave_name = ''

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b'\0')
        except OSError:
            pass   # the pipe is full (a wake-up is pending) or closed

    def _take_presence_request(self) -> None:
        try:
            while os.read(self._wake_r, 64):
                pass
        except OSError:
            pass
        with self._lock:
            request, self._presence_request = self._presence_request, None
        if request is not None:
            present, done = request
            try:
                self._apply_presence(present)
            finally:
                done.set()

    # -- the serving thread ----------------------------------------------------------------
    def _run(self):
        # boards answer a poll at once whatever the host does: the readings are sampled when
        # the poll arrives, which a thread waiting behind the host's other work would delay
        # (below 0 needs CAP_SYS_NICE; without it the thread runs at normal priority)
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), SERVE_NICE)
        except OSError:
            pass
        try:
            while not self._stop.is_set():
                master = self._master
                watched = [self._wake_r] if master is None else [master, self._wake_r]
                ready, _, _ = select.select(watched, [], [], _IDLE_S)
                if self._wake_r in ready:
                    self._take_presence_request()   # a presence change (or close) first
                    continue
                if master is None or master not in ready:
                    continue
                try:
                    data = os.read(master, 4096)
                except OSError:
                    time.sleep(0.01)   # no slave open right now
                    continue
                arrived = time.monotonic()
                for frame in self._decoder.feed(data):
                    if isinstance(frame, PollFrame):
                        self.poll_log.append((arrived, frame.address, frame.seq))
                        self._answer(master, frame.address, frame.seq)
        except Exception:   # thread top level: log, do not die silently
            _LOG.exception('mock link boards thread failed')
            raise

    def _answer(self, master: int, address: int, seq: int):
        t = self.scene_time()
        out = bytearray()
        with self._lock:
            faults = self._faults
            self.polls += 1
            out += self.scene.line_noise()
            for board in self._boards:
                if address not in (BROADCAST, board.address):
                    continue
                if board.link in faults.silent_links or self.scene.silent(board.link, t):
                    continue
                cells, ir, status = self.source.raw_readings(board, t)
                if self._first[board.address]:
                    status |= STATUS_POWER_UP
                    self._first[board.address] = False
                event = self._pending_status.pop(board.address, 0)
                if event:
                    status |= event
                    self.status_events_sent += 1
                frame = encode_data(board.address, seq, cells, ir, status)
                n = self._replies[board.address] = self._replies[board.address] + 1
                every = self.scene.corrupt_every(board.link, t)
                if (every and n % every == 0) or \
                        (faults.corrupt_every_n and n % faults.corrupt_every_n == 0):
                    frame = bytearray(frame)
                    frame[20] ^= 0x10           # a flipped bit in a load-cell reading
                    self.frames_corrupted += 1
                out += frame
                self.frames_sent += 1
        if out:
            try:
                os.write(master, out)
            except OSError:
                self.write_errors += 1

    def close(self):
        self._stop.set()
        self._wake()
        self._thread.join(timeout=2.0)
        self._close()
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1
