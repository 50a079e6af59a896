"""camera_node's frame accounting: drops from frame indices or arrival times, duplicates,
header latencies, decode statistics, and the percentiles on /diagnostics."""

import numpy as np
import pytest

from fumsnake_sensors.frame_accounting import (
    FrameAccounting,
    header_latency_s,
    percentiles_ms,
)


def test_drops_and_duplicates_from_frame_indices():
    """Seeded: the camera sends 0..999, some withheld, some sent twice; dropped = withheld
    frames between the first and the last received, counted here by set difference."""
    rng = np.random.default_rng(5)
    sent = [i for i in range(1000) if rng.random() > 0.07]
    repeats = set(rng.choice(len(sent), size=15, replace=False).tolist())
    received = []
    for k, i in enumerate(sent):
        received.append(i)
        if k in repeats:
            received.append(i)
    acc = FrameAccounting()
    for k, i in enumerate(received):
        acc.published(now_s=0.01 * k, wall_s=0.0, headers={'x-frame-index': str(i)},
                      expected_fps=30.0)
    missing = set(range(sent[0], sent[-1] + 1)) - set(sent)
    assert acc.dropped == len(missing)
    assert acc.duplicates == len(repeats)
    assert acc.frames == len(received)
    w = acc.take_window()
    assert (w.frames, w.dropped) == (len(received), len(missing))
    assert acc.take_window().frames == 0 and acc.frames == len(received)


def test_a_reconnect_forgets_the_index():
    acc = FrameAccounting()
    acc.published(now_s=0.0, wall_s=0.0, headers={'x-frame-index': '10'}, expected_fps=30.0)
    acc.reconnected()
    acc.published(now_s=5.0, wall_s=0.0, headers={'x-frame-index': '160'}, expected_fps=30.0)
    assert (acc.dropped, acc.duplicates) == (0, 0)
    acc.published(now_s=5.1, wall_s=0.0, headers={'x-frame-index': '163'}, expected_fps=30.0)
    assert acc.dropped == 2


@pytest.mark.parametrize('fps', [10.0, 30.0, 60.0])
def test_drops_from_arrival_times_without_indices(fps):
    """No index header: a gap of k periods is k - 1 frames (rounded to whole periods)."""
    rng = np.random.default_rng(int(fps))
    gaps = rng.integers(1, 5, size=200)                       # in frame periods
    jitter = rng.uniform(-0.3, 0.3, size=200) / fps
    times = np.cumsum(gaps / fps) + jitter
    acc = FrameAccounting()
    for t in times:
        acc.published(now_s=float(t), wall_s=0.0, headers={}, expected_fps=fps)
    intervals_in_periods = np.diff(times) * fps
    assert acc.dropped == int(np.sum(np.maximum(0, np.rint(intervals_in_periods) - 1)))
    assert acc.duplicates == 0


def test_the_callers_own_drop_count_wins():
    acc = FrameAccounting()
    acc.published(now_s=0.0, wall_s=0.0, headers={'x-frame-index': '1'}, expected_fps=30.0)
    acc.published(now_s=9.0, wall_s=0.0, headers={'x-frame-index': '50'}, expected_fps=30.0,
                  dropped=3)
    assert acc.dropped == 3


@pytest.mark.parametrize('headers, latency', [
    ({'x-timestamp': '99.75'}, 0.25),
    ({'x-timestamp': 'soon'}, None),
    ({}, None),
])
def test_header_latency(headers, latency):
    assert header_latency_s(headers, 100.0) == (latency if latency is None
                                                else pytest.approx(latency))


def test_latencies_and_decode_statistics_go_to_the_window():
    acc = FrameAccounting()
    acc.published(now_s=0.0, wall_s=10.5, headers={'x-timestamp': '10.25'}, expected_fps=30.0)
    acc.decoded(decode_latency_s=0.004, processing_s=0.002, width=640, height=480)
    acc.decode_errors_seen(2)
    acc.decode_errors_seen(5, in_window=False)
    w = acc.take_window()
    assert w.latencies_s == [pytest.approx(0.25)]
    assert (w.decode_latencies_s, w.processing_s, w.decode_errors) == ([0.004], [0.002], 2)
    assert (acc.decode_errors, acc.resolution) == (7, '640x480')
    assert acc.totals() == {'frames': 1, 'dropped_frames': 0, 'duplicate_frames': 0}


@pytest.mark.parametrize('n', [1, 2, 7, 100, 150, 1001])
def test_percentiles(n):
    """Independently of the index formula: the p-quantile q of distinct samples has at most
    p·n samples below it and more than p·n at or below it."""
    samples = np.random.default_rng(n).permutation(np.linspace(0.001, 0.2, n)).tolist()
    out = percentiles_ms('latency', samples)
    assert list(out) == ['latency_p50_ms', 'latency_p99_ms', 'latency_max_ms']
    x = np.asarray(samples)
    for key, p in (('latency_p50_ms', 0.5), ('latency_p99_ms', 0.99)):
        q = out[key] / 1e3
        assert np.count_nonzero(x < q - 1e-12) <= p * n < np.count_nonzero(x <= q + 1e-12)
        assert min(abs(q - s) for s in samples) < 1e-12   # one of the samples
    assert out['latency_max_ms'] == pytest.approx(1e3 * x.max())
    assert percentiles_ms('latency', []) == {}
