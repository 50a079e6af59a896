"""One worker thread for the dynamics node's long jobs, results handed back (pure: no rclpy).

Settling, look-ahead and the governor's searches take tens of milliseconds of CPU (the compiled
integrator releases the GIL), so they run on one worker thread with its own context (a
:class:`~fumsnake_dynamics.model.Dynamics`, made there on first use). Each job names the
handlers of its outcome: ``on_result(value)`` or ``on_error(exception)``, called back on the
owner's thread when it calls :meth:`Worker.take_results`; ``wake()`` (from the worker thread)
tells the owner that results wait.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
import queue


class Worker:
    """Runs ``job(context, *args)`` one at a time; hands outcomes back through a queue."""

    def __init__(self, make_context: Callable[[], object], *, wake: Callable[[], None],
                 name: str = 'dynamics_worker'):
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        self._make_context = make_context
        self._context = None
        self._wake = wake
        self._results: queue.SimpleQueue = queue.SimpleQueue()

    def submit(self, job: Callable, *args, on_result: Callable[[object], None],
               on_error: Callable[[Exception], None]) -> None:
        """Queue ``job(context, *args)``; its outcome goes to ``on_result`` or ``on_error``."""
        def run():
            try:
                if self._context is None:
                    self._context = self._make_context()
                outcome = (on_result, job(self._context, *args))
            except Exception as exc:  # a worker thread's top level: handed back to the owner
                outcome = (on_error, exc)
            self._results.put(outcome)
            self._wake()
        self._pool.submit(run)

    def take_results(self) -> None:
        """Call the handlers of every outcome waiting (on the owner's thread)."""
        while True:
            try:
                handler, value = self._results.get_nowait()
            except queue.Empty:
                return
            handler(value)

    def shutdown(self) -> None:
        """Wait for the running job; drop the queued ones."""
        self._pool.shutdown(wait=True, cancel_futures=True)
