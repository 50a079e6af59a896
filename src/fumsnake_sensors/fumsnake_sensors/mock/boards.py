"""Mock link boards on a pseudo-terminal: answer POLL frames with scene readings.

No rclpy. ``PtyBoards`` opens a pty, points ``link_path`` (a symlink) at its slave side, and
runs a thread that decodes the host's POLL frames with the real decoder and answers every board
of the bus in address order, exactly as the firmware contract says (on a pty the RS-485 reply
slots collapse to back-to-back frames). Closing it closes the pty: the host sees the plug
pulled.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
import select
import threading
import time
import tty

from fumsnake_sensors.calibration import LinkSensorsConfig
from fumsnake_sensors.linkboard import (
    BROADCAST,
    STATUS_POWER_UP,
    Decoder,
    PollFrame,
    encode_data,
)
from fumsnake_sensors.mock.scene import Scene, SceneBoards

_LOG = logging.getLogger('fumsnake_sensors.mock.boards')


class PtyBoards:
    """The boards of every link of the robot, on one emulated RS-485 bus (a pty)."""

    def __init__(self, config: LinkSensorsConfig, scene: Scene, link_path: str | Path, *,
                 clock=time.monotonic, model: SceneBoards | None = None):
        """``model``: where the readings come from (default: the scripted ``scene``; the
        simulated robot passes :class:`~fumsnake_sensors.mock.plant_source.PlantBoards`)."""
        self.config = config
        self.model = model or SceneBoards(config, scene)
        self.link_path = Path(link_path)
        self._clock = clock
        self._t0 = clock()
        self._first = {b.address: True for b in config.boards}
        self._replies = {b.address: 0 for b in config.boards}
        self.frames_corrupted = 0
        self._boards = sorted(config.boards, key=lambda b: b.address)
        self._decoder = Decoder()
        self._lock = threading.Lock()
        self.polls = 0
        self.frames_sent = 0
        self.write_errors = 0
        self._stop = threading.Event()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.slave_name = os.ttyname(self._slave)
        tmp = self.link_path.with_name(self.link_path.name + f'.{os.getpid()}.tmp')
        tmp.unlink(missing_ok=True)
        os.symlink(self.slave_name, tmp)
        os.replace(tmp, self.link_path)
        self._thread = threading.Thread(target=self._run, name='mock-link-boards', daemon=True)
        self._thread.start()

    def scene_time(self) -> float:
        return self._clock() - self._t0

    def _run(self):
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([self._master], [], [], 0.05)
                if not ready:
                    continue
                try:
                    data = os.read(self._master, 4096)
                except OSError:
                    time.sleep(0.01)   # no slave open right now
                    continue
                for frame in self._decoder.feed(data):
                    if isinstance(frame, PollFrame):
                        self._answer(frame.address, frame.seq)
        except Exception:   # thread top level: log, do not die silently
            _LOG.exception('mock link boards thread failed')
            raise

    def _answer(self, address: int, seq: int):
        t = self.scene_time()
        out = bytearray()
        with self._lock:
            self.polls += 1
            out += self.model.line_noise()
            for board in self._boards:
                if address not in (BROADCAST, board.address):
                    continue
                if self.model.silent(board.link, t):
                    continue
                cells, ir, status = self.model.raw_readings(board, t)
                if self._first[board.address]:
                    status |= STATUS_POWER_UP
                    self._first[board.address] = False
                frame = encode_data(board.address, seq, cells, ir, status)
                every = self.model.corrupt_every(board.link, t)
                self._replies[board.address] += 1
                if every and self._replies[board.address] % every == 0:
                    frame = bytearray(frame)
                    frame[20] ^= 0x10           # a flipped bit in a load-cell reading
                    self.frames_corrupted += 1
                out += frame
                self.frames_sent += 1
        if out:
            try:
                os.write(self._master, out)
            except OSError:
                self.write_errors += 1

    def close(self):
        # unpublish the path first, so nobody opens a pty that is about to disappear
        try:
            if self.link_path.is_symlink() and os.readlink(self.link_path) == self.slave_name:
                self.link_path.unlink()
        except OSError:
            pass
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
