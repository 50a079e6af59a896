"""analyze: the figures of a synthetic bag with known lag, residual, gap and risk flags."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fumsnake_dynamics.analysis.bag import BagError, read_run
from fumsnake_dynamics.analysis.report import summarize
from fumsnake_dynamics.analyze import main

T0_NS = 1_700_000_000 * 10**9
W = 2 * math.pi * 0.5
LAG_S = 0.04
JOINTS = ['joint1_h', 'joint1_v']


def commanded(t):
    return np.array([0.3 * math.sin(W * t), 0.1])


def write_bag(path):
    """The messages are built and serialised with rosbags' own types (rclpy's
    serialize_message pads some types with trailing bytes; DDS traffic does not)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = typestore.types
    Time = types['builtin_interfaces/msg/Time']
    Duration = types['builtin_interfaces/msg/Duration']
    Header = types['std_msgs/msg/Header']
    empty = np.zeros(0)

    def header(t):
        ns = T0_NS + round(t * 1e9)
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id='')

    def JointTrajectory(t, positions):
        point = types['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=np.asarray(positions, float), velocities=empty, accelerations=empty,
            effort=empty, time_from_start=Duration(sec=0, nanosec=0))
        return types['trajectory_msgs/msg/JointTrajectory'](header=header(t),
                                                            joint_names=JOINTS, points=[point])

    def JointState(t, position, effort):
        return types['sensor_msgs/msg/JointState'](
            header=header(t), name=JOINTS, position=np.asarray(position, float),
            velocity=empty, effort=np.asarray(effort, float))

    def DiagnosticArray(t, level):
        status = types['diagnostic_msgs/msg/DiagnosticStatus'](
            level=level, name='dynamics_node: joint1_v', message='m', hardware_id='',
            values=[])
        return types['diagnostic_msgs/msg/DiagnosticArray'](header=header(t), status=[status])

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {
            'cmd': writer.add_connection(
                '/fumsnake/joint_commands', 'trajectory_msgs/msg/JointTrajectory',
                typestore=typestore),
            'js': writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                        typestore=typestore),
            'pred': writer.add_connection('/fumsnake/predicted_effort',
                                          'sensor_msgs/msg/JointState', typestore=typestore),
            'diag': writer.add_connection('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray',
                                          typestore=typestore),
        }
        events = []
        for k in range(501):  # 5 s of commands at 100 Hz
            t = k * 0.01
            events.append((t, 'cmd', JointTrajectory(t, commanded(t))))
            events.append((t, 'pred', JointState(t, [], [0.5 * math.sin(W * t), 1.0])))
        for k in range(250):  # measured at 50 Hz, 40 ms behind, with a gap at 3.0-3.5 s
            t = k * 0.02
            if 3.0 < t < 3.5:
                continue
            events.append((t, 'js', JointState(t, commanded(t - LAG_S),
                                               [0.5 * math.sin(W * t), 1.2])))
        for k in range(6):  # 1 Hz; joint1_v at WARN from 2 s to 4 s
            t = float(k)
            events.append((t, 'diag', DiagnosticArray(t, 1 if 2 <= k < 4 else 0)))
        for t, key, msg in sorted(events, key=lambda e: e[0]):
            writer.write(conns[key], T0_NS + round(t * 1e9) + 1000,
                         typestore.serialize_cdr(msg, msg.__msgtype__))


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('analyze') / 'run'
    write_bag(path)
    return path


def test_figures_match_the_construction(bag):
    summary = summarize(read_run(bag))
    topics = summary['topics']
    assert topics['/fumsnake/joint_commands']['count'] == 501
    assert topics['/fumsnake/joint_commands']['rate_hz'] == pytest.approx(100.0, rel=1e-3)
    assert topics['/fumsnake/joint_commands']['gaps'] == 0
    assert topics['/joint_states']['gaps'] == 1
    assert topics['/joint_states']['max_interval_s'] == pytest.approx(0.5, abs=1e-6)

    track = summary['tracking']['joint1_h']
    t = np.array([k * 0.02 for k in range(250) if not 3.0 < k * 0.02 < 3.5])
    error = 0.3 * (np.sin(W * (t - LAG_S)) - np.sin(W * t))
    assert track['rms_rad'] == pytest.approx(np.sqrt(np.mean(error ** 2)), rel=1e-3)
    steady = t >= 3.0
    assert track['steady_max_abs_rad'] == pytest.approx(np.max(np.abs(error[steady])), rel=1e-3)
    assert track['lag_s'] == pytest.approx(LAG_S, abs=1e-9)
    assert track['rms_after_lag_rad'] < 1e-3
    assert summary['tracking']['joint1_v']['rms_rad'] == pytest.approx(0.0, abs=1e-12)

    effort = summary['effort']
    assert effort['joint1_v']['residual_rms_nm'] == pytest.approx(0.2, abs=1e-9)
    assert effort['joint1_h']['residual_max_abs_nm'] < 2e-3
    assert effort['joint1_h']['peak_abs_predicted_nm'] == pytest.approx(0.5, abs=1e-3)

    risk = summary['diagnostics']['dynamics_node: joint1_v']
    assert risk['worst'] == 'WARN'
    assert risk['warn_s'] == pytest.approx(2.0, abs=1e-6)
    assert risk['first_warn_s'] == pytest.approx(2.0)


def test_command_line_writes_summary_and_plots(bag, tmp_path, capsys):
    out = tmp_path / 'analysis'
    assert main([str(bag), '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'Joint tracking' in printed and 'joint1_v' in printed
    for name in ('summary.txt', 'summary.json', 'tracking.png', 'effort.png', 'risk.png'):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / 'summary.json').read_text())['topics']['/joint_states']['gaps'] == 1
    assert (out / 'tracking.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_not_a_bag(tmp_path):
    with pytest.raises(BagError, match='not a readable rosbag2'):
        read_run(tmp_path)
    assert main([str(tmp_path / 'missing')]) == 2


def test_the_tracking_warm_up_counts_from_the_first_command_not_the_first_measurement():
    """The driver reports joint states before the gait starts; the warm-up begins with the
    first measurement that has a command to compare with."""
    from fumsnake_dynamics.analysis.bag import JointSeries, Run
    from fumsnake_dynamics.analysis.report import WARMUP_S, tracking_figures

    def series(t, position):
        position = np.asarray(position, dtype=float).reshape(-1, 1)
        return JointSeries(t=t, names=('joint1_h',), position=position,
                           velocity=np.full_like(position, np.nan),
                           effort=np.full_like(position, np.nan))

    t_states = np.arange(0.0, 10.0, 0.01)
    t_commands = np.arange(2.0, 10.0, 0.01)       # the gait starts 2 s after the driver
    # the joint is 0.2 rad off for the first 2 s of the gait, 0.01 rad off after that
    measured = np.where(t_states < 4.0, 0.2, 0.01)
    run = Run(path=Path('synthetic'), t0_ns=0, duration_s=10.0, topics={},
              commands=series(t_commands, np.zeros_like(t_commands)),
              joint_states=series(t_states, measured), predicted=None, diagnostics=[])
    figures = tracking_figures(run)['joint1_h']
    assert figures['max_abs_rad'] == pytest.approx(0.2)
    assert 2.0 + WARMUP_S > 4.0  # the off seconds lie inside the warm-up
    assert figures['steady_max_abs_rad'] == pytest.approx(0.01)
