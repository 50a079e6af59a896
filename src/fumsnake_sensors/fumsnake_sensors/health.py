"""How healthy a link board and the head camera are: the level and message on ``/diagnostics``.

Pure: no rclpy, no I/O. The nodes count (``board_tally``, ``frame_accounting``) and pass what
they counted since the last diagnostics tick; these functions decide. The order of the rules is
the contract documented in docs/interfaces.md: a down port or connection first, then silence,
then a rate below :data:`RATE_WARN_FRACTION` of the configured one or any error in the period.
"""

from __future__ import annotations

from typing import NamedTuple

from fumsnake_nodekit.levels import Level

#: A rate below this fraction of the configured one is WARN.
RATE_WARN_FRACTION = 0.9


class Grade(NamedTuple):
    level: Level
    message: str


def grade_board(*, port_open: bool, port_state: str, silent_s: float | None,
                silent_timeout_s: float, rate_hz: float, expected_rate_hz: float,
                new_crc_errors: int, new_lost_frames: int, events: str = '') -> Grade:
    """One link board.

    Args:
        port_open: the bus port is open; ``port_state`` says why not.
        silent_s: since the board's last frame (None: never heard), s.
        silent_timeout_s: longer silent than this is ERROR, s.
        rate_hz: frames per second in the period; ``expected_rate_hz`` the poll rate.
        new_crc_errors, new_lost_frames: in the period.
        events: recent status-bit events (``board_tally.events_text``); any holds WARN and is
            appended to the message.
    """
    if not port_open:
        grade = Grade(Level.ERROR, f'bus port down: {port_state}')
    elif silent_s is None or silent_s > silent_timeout_s:
        grade = Grade(Level.ERROR, 'silent: no frame yet' if silent_s is None
                      else f'silent for {silent_s:.1f} s')
    elif new_crc_errors or new_lost_frames or rate_hz < RATE_WARN_FRACTION * expected_rate_hz:
        grade = Grade(Level.WARN, f'{rate_hz:.1f} Hz, {new_crc_errors} CRC errors, '
                                  f'{new_lost_frames} lost frames in the last period')
    else:
        grade = Grade(Level.WARN if events else Level.OK, f'{rate_hz:.1f} Hz')
    if events:
        grade = grade._replace(message=f'{grade.message}; status: {events}')
    return grade


def grade_camera(*, connected: bool, state: str, silent_s: float | None,
                 stale_timeout_s: float, fps: float, expected_fps: float, dropped: int,
                 decode_errors: int) -> Grade:
    """The head camera.

    Args:
        connected: the stream is up; ``state`` says why not.
        silent_s: since the last published frame (None: none yet), s.
        stale_timeout_s: longer without a frame than this is ERROR, s.
        fps: frames published per second in the period; ``expected_fps`` the camera's rate.
        dropped, decode_errors: in the period.
    """
    if not connected:
        return Grade(Level.ERROR, f'disconnected: {state}')
    if silent_s is None or silent_s > stale_timeout_s:
        return Grade(Level.ERROR, 'no frames')
    if fps < RATE_WARN_FRACTION * expected_fps or dropped or decode_errors:
        message = f'{fps:.1f} fps, {dropped} dropped'
        if decode_errors:
            message += f', {decode_errors} decode errors'
        return Grade(Level.WARN, message)
    return Grade(Level.OK, f'{fps:.1f} fps')
