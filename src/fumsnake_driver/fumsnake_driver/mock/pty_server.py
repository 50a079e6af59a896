"""Serves a :class:`MockBus` on a pseudo-terminal, published under a symlink path.

A daemon thread reads the master side, hands bytes to the bus and writes each reply when its wire
time has passed. The slave is put in raw mode before the path is published, and one slave fd is
kept open so reading the master never fails with EIO between client sessions.
``set_present(False)`` emulates an unplugged adapter: the pty is closed (clients see an I/O
error) and the symlink removed.

While the thread runs, only the thread opens and closes the pty: ``set_present`` hands it the
change through a wake-up pipe and waits until it is done. Closing the master while the thread
sits in select() on it deferred the pty's hang-up until select() returned (measured; most
likely the poll's reference to the file), so a client could still write to an "unplugged"
adapter; and a reply written after another thread closed the fd could land in whatever file
reused its number.
"""

from __future__ import annotations

import errno
import logging
import os
from pathlib import Path
import select
import threading
import time
import tty

from fumsnake_driver.mock.emulated_bus import MockBus
from fumsnake_nodekit.os_scheduling import (
    ANY_CPU,
    TIMER_SLACK_NS,
    check_cpu,
    set_thread_cpu,
    set_thread_nice,
    set_timer_slack,
    sleep_until,
)

_LOG = logging.getLogger('fumsnake_driver.mock')
IDLE_POLL_S = 0.005
#: Niceness of the serving thread: real servos answer on time whatever the host is doing.
SERVE_NICE = -10
#: How long ``set_present`` waits for the serving thread to plug or unplug the pty.
PRESENCE_TIMEOUT_S = 2.0


class PtyServer:
    """The mock bus on a pty whose slave is reachable as ``link_path``."""

    def __init__(self, bus: MockBus, link_path: str | Path, *, spin_s: float = 0.0,
                 nice: int = 0, cpu: int = ANY_CPU):
        """``spin_s``: after each packet the thread polls without blocking for this long, so the
        next instruction is seen when it arrives, not a select() wake-up (~50 us) later; the
        reply's wire time is counted from that moment. ``nice``: niceness of the serving thread
        (0 = unchanged; the node uses :data:`SERVE_NICE`). ``cpu``: the CPU the serving thread
        is pinned to (:data:`~fumsnake_nodekit.os_scheduling.ANY_CPU`: not pinned); on the CPU of
        the driver's bus loop, a request and its reply wake the other side without an
        inter-processor interrupt, as a real servo's UART sees its bytes when they arrive."""
        check_cpu(cpu)
        self.bus = bus
        self.spin_s = spin_s
        self.nice = nice
        self.cpu = cpu
        self._last_activity_s = 0.0
        self.link_path = Path(link_path)
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self._presence_request: tuple[bool, threading.Event] | None = None
        self._wake_r, self._wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='mock-bus-pty', daemon=True)
        self.errors = 0
        self.last_error = ''

    # -- lifecycle -----------------------------------------------------------------------------
    def start(self) -> None:
        self._open()
        self._thread.start()

    def stop(self) -> None:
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

    def set_present(self, present: bool) -> None:
        """Plug (True) or unplug (False) the emulated adapter; returns once it is done, so a
        client's next write after an unplug fails."""
        if not self._thread.is_alive():
            self._apply_presence(present)
            return
        done = threading.Event()
        with self._lock:
            self._presence_request = (present, done)
        self._wake()
        if not done.wait(PRESENCE_TIMEOUT_S):
            if self._thread.is_alive():
                raise TimeoutError(f'mock bus on {self.link_path}: the serving thread did not '
                                   f'{"plug" if present else "unplug"} the pty within '
                                   f'{PRESENCE_TIMEOUT_S} s')
            self._apply_presence(present)  # the thread stopped meanwhile

    @property
    def thread_id(self) -> int | None:
        """Native ID of the serving thread (None before :meth:`start`)."""
        return self._thread.native_id

    @property
    def present(self) -> bool:
        return self._master is not None

    @property
    def slave_name(self) -> str:
        with self._lock:
            return os.ttyname(self._slave) if self._slave is not None else ''

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b'\0')
        except (BlockingIOError, OSError):
            pass  # the pipe is full (a wake-up is pending) or closed by stop()

    def _take_presence_request(self) -> None:
        """On the serving thread: carry out a pending ``set_present``."""
        try:
            while os.read(self._wake_r, 64):
                pass
        except (BlockingIOError, OSError):
            pass
        with self._lock:
            request, self._presence_request = self._presence_request, None
        if request is not None:
            present, done = request
            try:
                self._apply_presence(present)
            finally:
                done.set()

    def _apply_presence(self, present: bool) -> None:
        if present:
            self._open()
        else:
            self._close()

    def _open(self) -> None:
        with self._lock:
            if self._master is not None:
                return
            master, slave = os.openpty()
            tty.setraw(slave)  # before anyone can open it: no line discipline, no echo
            os.set_blocking(master, False)
            self._master, self._slave = master, slave
            name = os.ttyname(slave)
            tmp = self.link_path.with_name(self.link_path.name + f'.{os.getpid()}.tmp')
            tmp.unlink(missing_ok=True)
            os.symlink(name, tmp)
            os.replace(tmp, self.link_path)
            self.bus.reset_wire()
            _LOG.info('mock bus on %s -> %s', self.link_path, name)

    def _close(self) -> None:
        with self._lock:
            if self._master is None:
                return
            try:
                if self.link_path.is_symlink() and os.readlink(self.link_path) == \
                        os.ttyname(self._slave):
                    self.link_path.unlink()
            except OSError:
                pass
            for fd in (self._master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._master = self._slave = None

    # -- the serving thread --------------------------------------------------------------------
    def _run(self) -> None:
        if not set_timer_slack(TIMER_SLACK_NS):
            _LOG.warning('cannot set the timer slack: replies may be up to 50 us late')
        if self.nice and not set_thread_nice(self.nice):
            _LOG.warning('cannot set the niceness of the serving thread to %d (needs '
                         'CAP_SYS_NICE): it runs at normal priority', self.nice)
        if not set_thread_cpu(self.cpu):
            _LOG.warning('cannot pin the serving thread to CPU %d (refused by the system; the '
                         'machine has %s CPUs): it is not pinned', self.cpu, os.cpu_count())
        while not self._stop.is_set():
            try:
                self._serve_once()
            except Exception as exc:  # thread top level: log, count, keep serving
                self.errors += 1
                self.last_error = f'{type(exc).__name__}: {exc}'
                _LOG.exception('mock bus thread error')
                time.sleep(0.01)

    def _serve_once(self) -> None:
        if self._presence_request is not None:
            self._take_presence_request()
        master = self._master
        if master is None or time.monotonic() - self._last_activity_s > self.spin_s:
            watched = [self._wake_r] if master is None else [master, self._wake_r]
            ready, _, _ = select.select(watched, [], [], IDLE_POLL_S)
            if self._wake_r in ready:
                self._take_presence_request()  # a presence change (or stop) first
                return
            if not ready or master is None:
                self.bus.advance(time.monotonic())
                return
        now = time.monotonic()
        try:
            data = os.read(master, 4096)
        except BlockingIOError:
            return  # polling right after a transaction: nothing yet
        except OSError as exc:
            if exc.errno == errno.EIO:
                time.sleep(IDLE_POLL_S)
                return
            raise
        self._last_activity_s = now
        for reply in self.bus.transact(data, now):
            sleep_until(reply.due_s)
            try:
                os.write(master, reply.data)
            except BlockingIOError:
                pass  # the client has not read 4 KiB of replies: lost, as on a wire
            self._last_activity_s = time.monotonic()
