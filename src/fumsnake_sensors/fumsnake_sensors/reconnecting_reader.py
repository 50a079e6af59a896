"""The reader thread of a reconnecting serial/stream node: open, read, lose, back off, reopen.

No rclpy import: the node passes its logger and a ``session`` callable. ``session(reader)``
opens the port or stream (raising one of ``errors`` when it cannot), calls
:meth:`ReconnectingReader.connected` once it is open, reads until :attr:`~ReconnectingReader.stop`
is set or the connection fails (raising one of ``errors``), and closes what it opened. The
reader counts opens and losses, keeps the state text for ``/diagnostics``, waits
:class:`~fumsnake_sensors.reconnect_backoff.ReconnectBackoff` between attempts and logs once per
outage, not once per retry. Any other exception ends the thread: logged with its traceback, the
state then says so. The executor never waits on the I/O.
"""

from __future__ import annotations

from collections.abc import Callable
import logging
import threading
from typing import NamedTuple

from fumsnake_sensors.reconnect_backoff import ReconnectBackoff


class ReaderStatus(NamedTuple):
    """The connection as ``/diagnostics`` shows it."""

    connected: bool
    state: str          # 'open at ...', 'streaming', or why not
    connects: int       # successful opens since start
    losses: int         # connections that failed after they were open


class ReconnectingReader:
    """One daemon thread running ``session`` again and again, with back-off between tries."""

    def __init__(self, session: Callable[[ReconnectingReader], None], *,
                 errors: tuple[type[BaseException], ...], label: str, hardware: str,
                 backoff: ReconnectBackoff, logger, thread_name: str,
                 alive: Callable[[], bool] = lambda: True,
                 idle_state: str = 'not connected yet'):
        """``label`` names the connection in log lines (``link bus``), ``hardware`` the port or
        URL; ``logger`` has ``info``/``warning``/``error`` (an rclpy logger); ``alive`` is false
        once the node's context is shut down (a failure then is not logged); ``idle_state`` is
        the state before the first attempt."""
        self._session = session
        self._errors = errors
        self._label = label
        self._hardware = hardware
        self._backoff = backoff
        self._logger = logger
        self._alive = alive
        self._log = logging.getLogger(thread_name)
        self._lock = threading.Lock()
        self._status = ReaderStatus(False, idle_state, 0, 0)
        self.stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name=thread_name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def shut_down(self, timeout_s: float, *, wake: Callable[[], None] | None = None) -> None:
        """Set :attr:`stop`, call ``wake`` (unblocks a read), wait up to ``timeout_s``."""
        self.stop.set()
        if wake is not None:
            wake()
        self._thread.join(timeout=timeout_s)

    def status(self) -> ReaderStatus:
        with self._lock:
            return self._status

    def connected(self, state: str) -> None:
        """Called by the session once the port or stream is open."""
        self._backoff.succeed()
        with self._lock:
            s = self._status
            self._status = s._replace(connected=True, state=state, connects=s.connects + 1)
        if self._status.connects > 1:
            self._logger.info(f'{self._label} {self._hardware} reconnected')

    def _main(self) -> None:
        try:
            self._loop()
        except Exception:   # thread top level: log loudly, diagnostics show the state
            if self.stop.is_set() or not self._alive():
                return   # shutting down: publishers may already be invalid
            self._log.exception('%s reader thread died', self._label)
            self._logger.error(f'{self._label} reader thread died (see log)')
            self._set_down('reader thread died', lost=False)

    def _loop(self) -> None:
        while not self.stop.is_set():
            try:
                self._session(self)
            except self._errors as exc:
                if self.stop.is_set():
                    return
                was_connected = self.status().connected
                if was_connected:
                    self._logger.warning(f'{self._label} lost: {exc}; reconnecting')
                elif self._backoff.failures == 0:   # once per outage, not once per retry
                    self._logger.error(
                        f'{self._label} {self._hardware}: {exc}; retrying with back-off up to '
                        f'{self._backoff.max_s:g} s')
                self._set_down(str(exc), lost=was_connected)
                self.stop.wait(self._backoff.fail())

    def _set_down(self, state: str, *, lost: bool) -> None:
        with self._lock:
            s = self._status
            self._status = s._replace(connected=False, state=state, losses=s.losses + lost)
