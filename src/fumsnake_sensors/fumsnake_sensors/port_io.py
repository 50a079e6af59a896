"""Writing a poll to the link-board port (no rclpy).

pyserial's ``Serial.write`` with a ``write_timeout`` raises ``Write timeout`` whenever the call
took longer than the timeout, even when every byte was written: its thread descheduled for
50 ms (a busy 2-core host, the GIL behind the executor) made link_sensors_node declare the bus
lost and reopen it (half a second without frames) while the port was fine. Here a write fails
only when the port is gone or stays unwritable.
"""

from __future__ import annotations

import os
import select
import time

from fumsnake_sensors.errors import LinkPortError

#: A port that takes no byte of a poll for this long is lost, s.
POLL_WRITE_TIMEOUT_S = 0.5


def write_all(fd: int, data: bytes, *, timeout_s: float = POLL_WRITE_TIMEOUT_S,
              clock=time.monotonic) -> None:
    """Write ``data`` to the non-blocking ``fd``; bytes that went out are never an error.

    Raises:
        LinkPortError: the port failed (unplugged: EIO) or took no byte for ``timeout_s``.
    """
    view = memoryview(data)
    deadline = clock() + timeout_s
    while view:
        try:
            view = view[os.write(fd, view):]
            continue
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            raise LinkPortError(f'write failed: {exc}') from exc
        left = deadline - clock()
        if left <= 0 or not select.select([], [fd], [], left)[1]:
            raise LinkPortError(f'write failed: the port took no byte for {timeout_s:g} s')
