"""The live status line (scripts/lib/status.py) from made-up /diagnostics statuses."""

from status import StackStatus


class _Node:
    def create_subscription(self, *args):
        return None


def line_of(statuses):
    status = StackStatus(_Node())
    status.statuses = statuses
    return status.line(12.0)


def test_a_node_connecting_at_start_says_so_instead_of_error():
    line = line_of({
        'driver_node: bus': (1, 'connecting to the servo bus on /dev/x for 2.3 s',
                             {'connecting': 'True', 'connecting_s': '2.3',
                              'loop_rate_hz': '0.0'}),
        'driver_node: servo 1 (joint1_h)': (3, 'connecting for 2.3 s: no reading yet',
                                            {'connecting': 'True', 'connecting_s': '2.3'}),
        'camera_node: head camera': (1, 'connecting to the camera', {'connecting': 'True',
                                                                     'connecting_s': '1.1'}),
        'gait_node: gait': (0, 'walking', {'gait': 'sidewinding', 'state': 'walking'})})
    assert 'driver connecting 2 s' in line and '0 Hz' not in line
    assert line.endswith('| connecting: camera_node 1 s, driver_node 2 s')
    assert 'ERROR' not in line


def test_once_up_it_shows_the_rate_and_errors():
    line = line_of({
        'driver_node: bus': (0, 'running', {'connecting': 'False', 'connecting_s': '2.0',
                                            'loop_rate_hz': '99.4'}),
        'driver_node: servo 4 (joint2_v)': (2, 'jammed', {'connecting': 'False'}),
        'gait_node: gait': (0, 'walking', {'gait': 'sidewinding', 'state': 'walking'})})
    assert 'sidewinding (walking) | driver 99 Hz OK' in line
    assert 'connecting' not in line
    assert line.endswith('| ERROR: driver_node: servo 4 (joint2_v)')
