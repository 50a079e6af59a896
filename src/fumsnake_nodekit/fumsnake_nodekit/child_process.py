"""A node's helper process: spawned, spoken to through two one-way pipes, stopped cleanly.

The mock servo bus and the simulated robot's plant each run their timing-critical loop in a
process of its own (``spawn``: a fresh interpreter with no DDS threads, so the loop shares no GIL
with rclpy). :class:`ChildProcess` is the node's side of that: it starts the child's ``main``
with the two pipe ends, waits for its first message (``('started', info)`` or ``('failed',
text)``), then hands every later message to ``on_message`` from a receiver thread until the
child says ``('stopped',)`` or its pipe closes; a child that goes away unasked is reported once
through ``on_exit``. :meth:`ChildProcess.stop` sends ``('stop',)`` and waits, killing a child
that does not stop. No rclpy.
"""

from __future__ import annotations

from collections.abc import Callable
import logging
import multiprocessing
import threading

_LOG = logging.getLogger('fumsnake_nodekit.child_process')


class ChildProcess:
    """The parent's handle on one child process.

    Args:
        main: the child's entry point, called as ``main(*args, rx, tx)``; picklable.
        args: its leading arguments (picklable).
        name: the process's name.
        on_message: called from the receiver thread with every message after the first.
        on_exit: called from the receiver thread with a text when the child ends unasked.
        start_timeout_s: how long to wait for the child's first message.

    Raises:
        RuntimeError: the child did not start (its reason in the message).
    """

    def __init__(self, main: Callable, args: tuple, *, name: str,
                 on_message: Callable[[tuple], None], on_exit: Callable[[str], None],
                 start_timeout_s: float):
        self.name = name
        self._on_message = on_message
        self._on_exit = on_exit
        ctx = multiprocessing.get_context('spawn')
        child_rx, self._tx = ctx.Pipe(duplex=False)
        self._rx, child_tx = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=main, name=name, daemon=True,
                                 args=(*args, child_rx, child_tx))
        self._proc.start()
        child_rx.close()
        child_tx.close()
        self._send_lock = threading.Lock()
        self._stopping = False
        self.stopped = threading.Event()
        self.exit_text = ''
        if not self._rx.poll(start_timeout_s):
            self._proc.kill()
            self._proc.join(timeout=1.0)
            raise RuntimeError(f'{name} did not start within {start_timeout_s} s')
        first = self._rx.recv()
        if first[0] != 'started':
            self._proc.join(timeout=1.0)
            raise RuntimeError(f'{name} failed: {first[1] if len(first) > 1 else first}')
        self.info = first[1] if len(first) > 1 else None
        self._receiver = threading.Thread(target=self._receive, name=f'{name}-rx', daemon=True)
        self._receiver.start()

    @property
    def alive(self) -> bool:
        return self._proc.is_alive()

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def send(self, msg: tuple) -> None:
        """Send a message; a child that is gone is the receiver's to report."""
        with self._send_lock:
            try:
                self._tx.send(msg)
            except (BrokenPipeError, ConnectionResetError, OSError):
                pass

    def _receive(self) -> None:
        while True:
            try:
                msg = self._rx.recv()
            except (EOFError, OSError):
                break
            if msg[0] == 'stopped':
                break
            try:
                self._on_message(msg)
            except Exception:  # thread top level: log, keep receiving
                _LOG.exception('%s: message %r failed', self.name, msg[0])
        self.stopped.set()
        if not self._stopping:
            self._proc.join(timeout=1.0)
            self.exit_text = f'{self.name} exited (code {self._proc.exitcode})'
            self._on_exit(self.exit_text)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the child to stop, wait for its last messages, kill it if it does not go."""
        self._stopping = True
        self.send(('stop',))
        self._receiver.join(timeout=timeout_s)
        self._proc.join(timeout=2.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout=1.0)
        with self._send_lock:
            self._tx.close()
