"""Per-board counts between diagnostics ticks: rate, silence, the period's new errors, and the
latched status bits as text and key-values."""

import numpy as np
import pytest

from fumsnake_sensors import linkboard as lb
from fumsnake_sensors.board_tally import BoardTally
from fumsnake_sensors.status_latch import EVENT_NAMES


def test_rate_silence_and_new_errors_per_period():
    """Seeded arrival times over five 1 s periods: each period's rate is the number of frames
    that arrived in it (counted here from the times), its errors the rise of the totals."""
    rng = np.random.default_rng(12)
    arrivals = np.sort(rng.uniform(0.0, 5.0, size=437))
    crc_totals = np.cumsum(rng.integers(0, 4, size=5))
    lost_totals = np.cumsum(rng.integers(0, 3, size=5))
    tally = BoardTally()
    k = 0
    for period in range(5):
        end = period + 1.0
        while k < len(arrivals) and arrivals[k] < end:
            tally.frame(0, now_s=float(arrivals[k]), stamp_s=float(arrivals[k]))
            k += 1
        p = tally.tick(now_s=end, dt_s=1.0, crc_errors=int(crc_totals[period]),
                       lost_frames=int(lost_totals[period]))
        inside = np.count_nonzero((arrivals >= period) & (arrivals < end))
        assert p.rate_hz == pytest.approx(inside)
        assert p.silent_s == pytest.approx(end - arrivals[arrivals < end].max())
        prev = (crc_totals[period - 1], lost_totals[period - 1]) if period else (0, 0)
        assert (p.new_crc_errors, p.new_lost_frames) == (crc_totals[period] - prev[0],
                                                         lost_totals[period] - prev[1])
    assert tally.frames == len(arrivals)


def test_never_heard_and_rate_over_a_short_period():
    tally = BoardTally()
    p = tally.tick(now_s=1.0, dt_s=0.2, crc_errors=0, lost_frames=0)
    assert (p.rate_hz, p.silent_s) == (0.0, None)
    for i in range(7):
        tally.frame(0, now_s=1.0 + 0.02 * i, stamp_s=0.0)
    assert tally.tick(now_s=1.2, dt_s=0.2, crc_errors=0, lost_frames=0).rate_hz == \
        pytest.approx(7 / 0.2)


def test_events_text_and_status_values():
    tally = BoardTally()
    tally.frame(0, now_s=0.0, stamp_s=100.0)                  # the session's first frame
    tally.frame(lb.STATUS_BITS['brown_out'], now_s=1.0, stamp_s=101.0)
    tally.frame(lb.STATUS_BITS['brown_out'] | lb.STATUS_BITS['ir_fault'], now_s=2.0,
                stamp_s=102.25)
    assert tally.last_status == lb.STATUS_BITS['brown_out'] | lb.STATUS_BITS['ir_fault']
    assert tally.events_text(2.5, 0.4) == ''
    tally.frame(lb.STATUS_BITS['cell_saturated'], now_s=2.4, stamp_s=102.4)
    # most recent first; equally old in bit order
    assert tally.events_text(2.5, 5.0) == ('cell_saturated 0.1 s ago (1 in total), '
                                           'ir_fault 0.5 s ago (1 in total), '
                                           'brown_out 0.5 s ago (2 in total)')
    assert tally.events_text(8.0, 5.0) == ''
    values = tally.status_values()
    assert list(values) == [f'{n}_{s}' for n in EVENT_NAMES for s in ('count', 'last_s')]
    assert values['brown_out_count'] == 2 and values['brown_out_last_s'] == '102.250'
    assert values['ir_fault_count'] == 1 and values['power_up_last_s'] == 'never'
