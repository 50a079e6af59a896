"""RateGate: a lower-rate stream on the source's own (jittered) time."""

import numpy as np
import pytest

from fumsnake_nodekit.pacing import SLACK_FRACTION, RateGate


def passed(gate, stamps):
    return np.array([t for t in stamps if gate.due(t)])


@pytest.mark.parametrize('jitter_s', [0.0, 0.001, 0.003])
@pytest.mark.parametrize('rate_hz', [50.0, 10.0, 33.0])
def test_a_jittered_100_hz_source_gives_the_rate_on_average(rate_hz, jitter_s):
    rng = np.random.default_rng(20261214)
    stamps = np.arange(0.0, 20.0, 0.01) + rng.uniform(-jitter_s, jitter_s, 2000)
    stamps.sort()
    out = passed(RateGate(rate_hz), stamps)
    duration = stamps[-1] - stamps[0]
    assert abs(len(out) - rate_hz * duration) <= 2
    shortest_s = (1.0 - SLACK_FRACTION) / rate_hz - np.diff(stamps).max()
    assert np.diff(out).min() >= shortest_s - 1e-12


def test_the_old_at_least_a_period_rule_loses_samples_on_the_same_source():
    """The independent check that the test above can tell: the rule it replaces."""
    rng = np.random.default_rng(7)
    stamps = np.sort(np.arange(0.0, 20.0, 0.01) + rng.uniform(-0.001, 0.001, 2000))
    last, count = -np.inf, 0
    for t in stamps:
        if t - last >= 0.02 - 1e-9:
            last, count = t, count + 1
    assert count < 0.85 * 50 * 20


def test_a_slower_source_passes_every_sample():
    stamps = np.arange(0.0, 5.0, 0.05)          # 20 Hz through a 50 Hz gate
    assert len(passed(RateGate(50.0), stamps)) == len(stamps)


def test_after_a_pause_or_a_restarted_clock_the_schedule_starts_again():
    gate = RateGate(50.0)
    assert gate.due(0.0) and not gate.due(0.01) and gate.due(0.02)
    assert gate.due(5.0)                        # a pause: no burst to catch up
    assert not gate.due(5.01) and gate.due(5.02)
    assert gate.due(1.0)                        # time went back (a restarted source)
    assert not gate.due(1.01) and gate.due(1.02)


@pytest.mark.parametrize('rate_hz', [0.0, -1.0, float('nan'), float('inf')])
def test_a_bad_rate_is_refused(rate_hz):
    with pytest.raises(ValueError, match='rate_hz'):
        RateGate(rate_hz)
