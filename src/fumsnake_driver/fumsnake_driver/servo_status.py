"""The level and message of one servo's ``/diagnostics`` status, from the bus loop's health
report (pure: no rclpy; levels as diagnostic_msgs numbers 0 OK, 1 WARN, 2 ERROR, 3 STALE)."""

from __future__ import annotations

from collections.abc import Mapping

OK, WARN, ERROR, STALE = 0, 1, 2, 3
#: A servo with no reading for this long (bus connected) is ERROR, s.
NO_READING_S = 0.5
#: The comm error counters that mean a reply was lost or garbled on the wire.
WIRE_ERRORS = ('no_reply', 'corrupt')


def servo_status(servo: Mapping, *, connected: bool,
                 previous_errors: Mapping[str, int] | None) -> tuple[int, str]:
    """(level, message) of one servo.

    Args:
        servo: one entry of the health report's ``servos`` (``alarm``, ``error``,
            ``error_flags``, ``stuck``, ``age_s``, ``comm_errors``).
        connected: the bus is open.
        previous_errors: ``comm_errors`` at the previous report (None: the first report).
            Replies lost or corrupted since then make the servo WARN: a bus that drops or garbles
            a share of its replies (noise, a loose connector, replies later than the timeout)
            still delivers fresh readings, so the reading's age alone never shows it.
    """
    problems = []
    level = OK
    if not connected:
        level = STALE
        problems.append('bus disconnected')
    if servo['alarm']:
        level = max(level, ERROR) if level != STALE else level
        problems.append(f'alarm shutdown ({servo["error_flags"]}), recovering')
    elif servo['error']:
        level = max(level, WARN) if level != STALE else level
        problems.append(f'error flags {servo["error_flags"]}')
    if servo['stuck']:
        level = ERROR if level != STALE else level
        problems.append('not following its goal (stuck?)')
    if servo['age_s'] > NO_READING_S and connected:
        level = ERROR
        problems.append(f'no reading for {servo["age_s"]:.2f} s')
    if previous_errors is not None and connected:
        new = {k: servo['comm_errors'][k] - previous_errors.get(k, 0) for k in WIRE_ERRORS}
        if any(n > 0 for n in new.values()):
            level = max(level, WARN)
            problems.append(f'{new["no_reply"]} replies lost, {new["corrupt"]} corrupted since '
                            'the last report')
    return level, '; '.join(problems) or 'ok'
