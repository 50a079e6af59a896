"""The shared reader thread of the sensor nodes, with scripted sessions: opens and losses are
counted, the back-off grows and resets, each outage is logged once, a bug ends the thread
visibly, and a shutdown is not mistaken for a lost connection."""

import threading
import time

import pytest

from fumsnake_sensors.reconnect_backoff import ReconnectBackoff
from fumsnake_sensors.reconnecting_reader import ReaderStatus, ReconnectingReader


class PortGone(Exception):
    pass


class Logger:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(('info', text))

    def warning(self, text):
        self.lines.append(('warning', text))

    def error(self, text):
        self.lines.append(('error', text))

    def levels(self):
        return [level for level, _ in self.lines]


class RecordingBackoff(ReconnectBackoff):
    def __init__(self, *args):
        super().__init__(*args)
        self.delays = []

    def fail(self):
        self.delays.append(super().fail())
        return self.delays[-1]


class Script:
    """One step per session: ``refuse`` (cannot open), ``lose`` (open, then lost), ``crash``
    (a bug), ``hold`` (open until stopped, then the read fails as a closed port would)."""

    def __init__(self, *steps):
        self.steps = list(steps)
        self.holding = threading.Event()

    def __call__(self, reader):
        step = self.steps.pop(0) if self.steps else 'hold'
        if step == 'refuse':
            raise PortGone('cannot open /dev/x')
        if step == 'crash':
            raise RuntimeError('a bug')
        reader.connected('open')
        if step == 'lose':
            raise PortGone('read failed')
        self.holding.set()
        reader.stop.wait()
        raise PortGone('closed while stopping')


def make_reader(script, logger, backoff, **kwargs):
    return ReconnectingReader(script, errors=(PortGone,), label='link bus', hardware='/dev/x',
                              backoff=backoff, logger=logger, thread_name='test-reader',
                              **kwargs)


def test_opens_losses_back_off_and_one_log_line_per_outage():
    script = Script('refuse', 'refuse', 'lose', 'refuse', 'lose')
    logger = Logger()
    backoff = RecordingBackoff(0.001, 0.004)
    reader = make_reader(script, logger, backoff, idle_state='not opened yet')
    assert reader.status() == ReaderStatus(False, 'not opened yet', 0, 0)
    reader.start()
    assert script.holding.wait(5.0)
    assert reader.status() == ReaderStatus(True, 'open', 3, 2)
    # independently: failures in a row double from min_s; an open resets to min_s
    assert backoff.delays == pytest.approx([0.001, 0.002, 0.001, 0.002, 0.001])
    assert logger.levels() == ['error', 'warning', 'info', 'warning', 'info']
    assert logger.lines[0][1] == ('link bus /dev/x: cannot open /dev/x; retrying with back-off '
                                  'up to 0.004 s')
    assert logger.lines[1][1] == 'link bus lost: read failed; reconnecting'
    reader.shut_down(2.0)
    assert reader.status() == ReaderStatus(True, 'open', 3, 2)   # stopping is not a loss
    assert len(logger.lines) == 5


def test_a_refused_open_shows_its_reason_and_a_shutdown_interrupts_the_back_off():
    script = Script(*['refuse'] * 1000)
    logger = Logger()
    reader = make_reader(script, logger, ReconnectBackoff(30.0, 60.0))
    reader.start()
    deadline = time.monotonic() + 5.0
    while reader.status().state != 'cannot open /dev/x' and time.monotonic() < deadline:
        time.sleep(0.005)
    assert reader.status() == ReaderStatus(False, 'cannot open /dev/x', 0, 0)
    t0 = time.monotonic()
    woken = []
    reader.shut_down(2.0, wake=lambda: woken.append(True))
    assert time.monotonic() - t0 < 1.0 and woken == [True]
    assert logger.levels() == ['error']


@pytest.mark.parametrize('alive', [True, False])
def test_a_bug_ends_the_thread_and_says_so_unless_shutting_down(alive, caplog):
    logger = Logger()
    reader = make_reader(Script('crash'), logger, ReconnectBackoff(0.001, 0.002),
                         alive=lambda: alive)
    reader.start()
    reader._thread.join(5.0)
    assert not reader._thread.is_alive()
    if alive:
        assert reader.status() == ReaderStatus(False, 'reader thread died', 0, 0)
        assert logger.lines == [('error', 'link bus reader thread died (see log)')]
        assert 'RuntimeError: a bug' in caplog.text
    else:
        assert reader.status() == ReaderStatus(False, 'not connected yet', 0, 0)
        assert logger.lines == []
