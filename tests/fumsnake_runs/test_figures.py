"""The run summary's diagnostics: a node's start-up (connecting) is not its health."""

from types import SimpleNamespace

import pytest

from fumsnake_nodekit.levels import Level
from fumsnake_runs.bag import DiagnosticSample
from fumsnake_runs.figures import risk_figures, summary_text


def sample(t, name, level, connecting=None, message=''):
    values = {} if connecting is None else {'connecting': str(connecting)}
    return DiagnosticSample(t, name, int(level), message, values)


def test_connecting_reports_are_left_out_of_the_worst_level_and_counted_as_connecting():
    servo = 'driver_node: servo 1 (joint1_h)'
    run = SimpleNamespace(duration_s=20.0, diagnostics=[
        sample(0.5, servo, Level.STALE, True, 'connecting for 0.5 s: no reading yet'),
        sample(1.0, servo, Level.STALE, True),
        sample(2.5, servo, Level.OK, False, 'ok'),
        sample(10.0, servo, Level.WARN, False, '1 replies lost'),
        sample(11.0, servo, Level.OK, False, 'ok'),
        sample(0.5, 'camera_node: head camera', Level.WARN, True),   # never came up
        sample(3.0, 'gait_node: gait', Level.ERROR),                 # no connecting key at all
        sample(4.0, 'gait_node: gait', Level.OK)])
    risk = risk_figures(run)
    assert risk[servo]['worst'] == 'WARN'
    assert risk[servo]['connecting_s'] == pytest.approx(2.0)
    assert risk[servo]['warn_s'] == pytest.approx(1.0) and risk[servo]['error_s'] == 0.0
    assert risk[servo]['first_warn_s'] == pytest.approx(10.0)
    camera = risk['camera_node: head camera']
    assert camera['worst'] == '-' and camera['connecting_s'] == pytest.approx(19.5)
    assert camera['warn_s'] == 0.0
    gait = risk['gait_node: gait']
    assert gait['worst'] == 'ERROR' and gait['connecting_s'] == 0.0
    assert gait['error_s'] == pytest.approx(1.0)
    text = summary_text({'bag': 'b', 'duration_s': 20.0, 'recording': None, 'topics': {},
                         'tracking': {}, 'effort': {}, 'odometry': None, 'diagnostics': risk})
    line = next(line for line in text.splitlines() if servo in line)
    assert line.split()[4:8] == ['WARN', '1.0', '0.0', '2.0']
