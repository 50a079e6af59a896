"""Status latching: every status bit of every frame is counted and time-stamped, and a one-frame
event holds the level up for hold_s, so a 1 Hz reader of /diagnostics cannot miss it."""

import numpy as np
import pytest

from fumsnake_sensors import linkboard as lb
from fumsnake_sensors.status_latch import EVENT_NAMES, StatusLatch


def test_names_follow_the_protocol_documents_bits(repo_root):
    doc = (repo_root / 'docs' / 'link_board_protocol.md').read_text()
    assert ('bit 0: a load-cell ADC saturated; bit 1: IR sensor fault; bit 2: brown-out since '
            'last frame; bit 3: first frame since power-up; others 0') in doc
    assert EVENT_NAMES == ('cell_saturated', 'ir_fault', 'brown_out', 'power_up', 'reserved')
    assert [lb.STATUS_BITS[n] for n in EVENT_NAMES[:4]] == [1 << 0, 1 << 1, 1 << 2, 1 << 3]


def test_one_frame_events_among_many_are_each_counted_with_their_stamp():
    """100 Hz for 60 s, seeded: a few frames carry bits; counts per bit are the number of
    frames that had it (counted here independently bit by bit), last stamps the last such."""
    rng = np.random.default_rng(3)
    n = 6000
    statuses = np.zeros(n, dtype=int)
    where = rng.choice(n, size=40, replace=False)
    statuses[where] = rng.integers(1, 256, size=40)
    latch = StatusLatch()
    latch.record(0, now_s=-1.0, stamp_s=-1.0)   # the session's first frame: nothing set
    for k, status in enumerate(statuses):
        latch.record(int(status), now_s=k * 0.01, stamp_s=1000.0 + k * 0.01)
    snap = latch.snapshot()
    for bit, name in enumerate(EVENT_NAMES[:4]):
        hits = [k for k in range(n) if (statuses[k] >> bit) & 1]
        assert snap[name].count == len(hits), name
        assert snap[name].last_stamp_s == pytest.approx(1000.0 + hits[-1] * 0.01)
    reserved = [k for k in range(n) if statuses[k] >> 4]
    assert snap['reserved'].count == len(reserved)


def test_a_recent_event_holds_the_level_for_hold_s_then_lets_go():
    latch = StatusLatch()
    latch.record(0, now_s=0.0, stamp_s=0.0)
    latch.record(lb.STATUS_BROWN_OUT, now_s=1.0, stamp_s=50.0)
    latch.record(0, now_s=1.01, stamp_s=50.01)
    assert latch.recent(1.5, 5.0) == [('brown_out', pytest.approx(0.5))]
    assert latch.recent(6.0, 5.0) == [('brown_out', pytest.approx(5.0))]
    assert latch.recent(6.01, 5.0) == []
    assert latch.snapshot()['brown_out'].count == 1          # the count stays
    latch.record(lb.STATUS_IR_FAULT | lb.STATUS_BROWN_OUT, now_s=7.0, stamp_s=56.0)
    latch.record(lb.STATUS_IR_FAULT, now_s=8.0, stamp_s=57.0)
    assert latch.recent(8.5, 5.0) == [('ir_fault', pytest.approx(0.5)),
                                      ('brown_out', pytest.approx(1.5))]   # newest first


def test_power_up_in_the_first_frame_of_a_session_is_counted_but_not_an_event():
    latch = StatusLatch()
    latch.record(lb.STATUS_POWER_UP, now_s=1.0, stamp_s=1.0)   # the robot was switched on
    assert latch.snapshot()['power_up'].count == 1
    assert latch.recent(1.1, 5.0) == []
    latch.record(lb.STATUS_POWER_UP, now_s=2.0, stamp_s=2.0)   # a reset while listening
    assert latch.recent(2.1, 5.0) == [('power_up', pytest.approx(0.1))]
    latch.new_session()                                         # port reopened
    latch.record(lb.STATUS_POWER_UP, now_s=20.0, stamp_s=20.0)
    assert latch.recent(20.1, 5.0) == []
    assert latch.snapshot()['power_up'].count == 3
    assert latch.snapshot()['power_up'].last_stamp_s == 20.0


def test_a_brown_out_in_the_first_frame_is_an_event():
    latch = StatusLatch()
    latch.record(lb.STATUS_POWER_UP | lb.STATUS_BROWN_OUT, now_s=1.0, stamp_s=1.0)
    assert latch.recent(1.0, 5.0) == [('brown_out', 0.0)]


def test_nothing_seen_reads_as_never():
    snap = StatusLatch().snapshot()
    assert list(snap) == list(EVENT_NAMES)
    assert all(r.count == 0 and r.last_stamp_s is None for r in snap.values())
