"""Poll spacing: the reply slots' need (from the protocol document's own numbers) and the poll
schedule that never goes below it, even after a late poll, while keeping the rate."""

import re

import numpy as np
import pytest

from fumsnake_sensors import linkboard as lb
from fumsnake_sensors.poll_schedule import STAMP_RING, PollSchedule, PollStamps

PERIOD_S = 0.010            # rate_hz 100
EIGHT_BOARDS_S = 4.08e-3    # docs/link_board_protocol.md: "poll 80 µs + 8 slots × 500 µs"


def test_min_interval_is_the_protocol_documents_budget(repo_root):
    doc = (repo_root / 'docs' / 'link_board_protocol.md').read_text()
    # the document's own sentence, parsed: poll P µs + N slots × S µs = T ms
    m = re.search(r'poll (\d+) µs \+ (\d+) slots × (\d+) µs\s*= ([\d.]+) ms', doc)
    assert m, 'the bus budget sentence of docs/link_board_protocol.md changed'
    poll_us, slots, slot_us, total_ms = int(m[1]), int(m[2]), int(m[3]), float(m[4])
    assert (poll_us, slots, slot_us, total_ms) == (80, 8, 500, 4.08)
    assert lb.min_poll_interval_s(range(1, slots + 1)) == pytest.approx(total_ms * 1e-3)
    # independently: an 8-byte poll at 10 bits a byte and 1 Mbaud is 80 µs
    assert 8 * 10 / 1_000_000 == pytest.approx(poll_us * 1e-6)
    # "the five-link FUM-Snake 5 uses 2.6 ms"
    assert '2.6 ms' in doc
    assert round(1e3 * lb.min_poll_interval_s(range(1, 6)), 1) == 2.6
    # "Up to 19 boards fit in a 10 ms cycle"
    assert 'Up to 19 boards fit in a 10 ms cycle' in doc
    assert lb.min_poll_interval_s(range(1, 20)) <= PERIOD_S < lb.min_poll_interval_s(range(1, 21))


@pytest.mark.parametrize('addresses, expected_s', [
    ([1, 2, 3, 4, 5, 6, 7, 8], 80e-6 + 8 * 500e-6),
    ([3], 80e-6 + 3 * 500e-6),            # board 3 alone still answers in its own slot 3
    ([8, 1], 80e-6 + 8 * 500e-6),         # the highest address decides, not the count
    ([0], 80e-6 + 500e-6),
])
def test_min_interval_counts_slots_up_to_the_highest_address(addresses, expected_s):
    assert lb.min_poll_interval_s(addresses) == pytest.approx(expected_s)


def test_min_interval_at_another_baud_rate_scales_only_the_poll():
    # the slots are the boards' own timers; only the poll's 80 bits take longer
    assert lb.min_poll_interval_s(range(1, 9), 500_000) == pytest.approx(160e-6 + 4e-3)
    with pytest.raises(ValueError, match='no board'):
        lb.min_poll_interval_s([])


def test_the_issue_case_a_late_poll_is_not_followed_on_the_grid_4_01_ms_later():
    """Issue 17: a poll 5.99 ms late was followed by one on the 10 ms grid 4.01 ms after it."""
    s = PollSchedule(PERIOD_S, EIGHT_BOARDS_S, 0.0)
    assert s.due() == 0.0
    s.sent(0.0)
    assert s.due() == pytest.approx(0.010)
    s.sent(0.01599)                                   # 5.99 ms late
    assert s.due() == pytest.approx(0.01599 + EIGHT_BOARDS_S)   # not 0.020 (4.01 ms later)
    assert s.held_back == 1
    s.sent(s.due())
    assert s.due() == pytest.approx(0.030)            # back on the grid at once
    s.sent(0.030)
    assert s.shortest_gap_s == pytest.approx(EIGHT_BOARDS_S)


def test_random_lateness_never_brings_polls_closer_and_keeps_the_rate():
    """Simulated host: each poll goes out at due() plus a random delay (seeded), sometimes
    most of a period. Every gap >= the slots' need, and no poll is skipped: the count over
    60 s is the rate's, less at most one per grid restart (two late polls in a row adding up
    to more than a period)."""
    rng = np.random.default_rng(17)
    s = PollSchedule(PERIOD_S, EIGHT_BOARDS_S, 0.0)
    sent = []
    while True:
        late = rng.choice([0.0, rng.uniform(0.0, 1e-4), rng.uniform(0.0, 0.0095)],
                          p=[0.6, 0.3, 0.1])
        t = s.due() + late
        if t >= 60.0:
            break
        s.sent(t)
        sent.append(t)
    gaps = np.diff(sent)
    assert gaps.min() >= EIGHT_BOARDS_S - 1e-12
    assert s.held_back > 100             # the case did happen, often
    assert s.restarts < 10
    assert len(sent) >= 6000 - 1 - s.restarts     # 60 s at 100 Hz


def test_occasional_late_polls_stay_on_their_grid():
    """A late poll now and then (never two in a row): poll k goes out within a period of
    k x period, the grid is never shifted."""
    rng = np.random.default_rng(5)
    s = PollSchedule(PERIOD_S, EIGHT_BOARDS_S, 0.0)
    sent = []
    late_before = False
    for _ in range(6000):
        late = 0.0 if late_before or rng.random() > 0.1 else rng.uniform(0.0, 0.0099)
        late_before = late > 0.0
        t = s.due() + late
        s.sent(t)
        sent.append(t)
    lag = np.array(sent) - PERIOD_S * np.arange(len(sent))
    assert lag.min() >= -1e-9 and lag.max() < PERIOD_S   # (float sums of 6000 periods)
    assert s.restarts == 0 and s.held_back > 100
    assert np.diff(sent).min() >= EIGHT_BOARDS_S - 1e-12


def test_lateness_decays_by_period_minus_min_interval_per_poll():
    s = PollSchedule(PERIOD_S, 0.008, 0.0)
    s.sent(0.0)
    s.sent(0.0199)                      # 9.9 ms late: the next grid point is 0.1 ms away
    dues = []
    for _ in range(6):
        dues.append(s.due())
        s.sent(dues[-1])
    lateness = np.array(dues) - PERIOD_S * np.arange(2, 8)
    # 9.9 ms - k x 2 ms, then on the grid
    np.testing.assert_allclose(lateness, [7.9e-3, 5.9e-3, 3.9e-3, 1.9e-3, 0.0, 0.0], atol=1e-12)


def test_a_stall_longer_than_a_period_restarts_the_grid_at_the_late_poll():
    s = PollSchedule(PERIOD_S, EIGHT_BOARDS_S, 0.0)
    s.sent(0.0)
    s.sent(0.0372)                       # 27.2 ms late: cycles 20 and 30 ms are gone
    assert s.restarts == 1
    assert s.due() == pytest.approx(0.0472)
    s.sent(0.0472)
    assert s.due() == pytest.approx(0.0572)


def test_a_rate_the_slots_cannot_carry_is_refused_with_both_numbers():
    with pytest.raises(ValueError, match=r'4\.08 ms, at most 245\.1 Hz'):
        PollSchedule(1.0 / 300.0, EIGHT_BOARDS_S, 0.0)
    PollSchedule(EIGHT_BOARDS_S, EIGHT_BOARDS_S, 0.0)     # exactly the need is fine


def test_a_reply_gets_its_polls_stamp_while_the_poll_is_among_the_last_ring():
    stamps = PollStamps()
    seqs = [stamps.next(('t', k)) for k in range(200)]
    assert seqs == [(k + 1) & 0xFFFF for k in range(200)]
    # the last STAMP_RING polls are known, older ones are not (and are counted)
    for back in range(STAMP_RING):
        assert stamps.stamp_of(seqs[-1 - back]) == ('t', 199 - back)
    assert stamps.unmatched == 0
    assert stamps.stamp_of(seqs[-1 - STAMP_RING]) is None
    assert stamps.stamp_of(0x7777) is None
    assert stamps.unmatched == 2


def test_poll_stamps_wrap_with_the_16_bit_sequence():
    stamps = PollStamps()
    for k in range(0x10000 - 3):
        stamps.next(k)
    wrapped = [stamps.next(f'w{k}') for k in range(6)]
    assert wrapped == [0xFFFE, 0xFFFF, 0, 1, 2, 3]
    assert [stamps.stamp_of(s) for s in wrapped] == [f'w{k}' for k in range(6)]
    with pytest.raises(ValueError, match='divide 65536'):
        PollStamps(100)


@pytest.mark.parametrize('bad', [0.0, -1e-3, float('nan'), float('inf')])
def test_a_min_interval_that_is_not_finite_and_positive_is_refused(bad):
    with pytest.raises(ValueError, match='min_interval_s must be a finite number > 0'):
        PollSchedule(PERIOD_S, bad, 0.0)
