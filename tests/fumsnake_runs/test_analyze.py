"""analyze: the figures of a synthetic bag with known lag, residual, gap and risk flags."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fumsnake_runs.analyze import main
from fumsnake_runs.bag import BagError, read_run
from fumsnake_runs.figures import summarize
from support.workspace import REPO

T0_NS = 1_700_000_000 * 10**9
W = 2 * math.pi * 0.5
LAG_S = 0.04
JOINTS = ['joint1_h', 'joint1_v']


def commanded(t):
    return np.array([0.3 * math.sin(W * t), 0.1])


TOPIC_TYPES = {'cmd': ('/fumsnake/joint_commands', 'trajectory_msgs/msg/JointTrajectory'),
               'js': ('/joint_states', 'sensor_msgs/msg/JointState'),
               'pred': ('/fumsnake/predicted_effort', 'sensor_msgs/msg/JointState'),
               'diag': ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')}


def events():
    """(t, key, CDR bytes) of every message of the synthetic run, in time order.

    The messages are built and serialised with rosbags' own types (rclpy's
    serialize_message pads some types with trailing bytes; DDS traffic does not)."""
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

    out = []
    for k in range(501):  # 5 s of commands at 100 Hz
        t = k * 0.01
        out.append((t, 'cmd', JointTrajectory(t, commanded(t))))
        out.append((t, 'pred', JointState(t, [], [0.5 * math.sin(W * t), 1.0])))
    for k in range(250):  # measured at 50 Hz, 40 ms behind, with a gap at 3.0-3.5 s
        t = k * 0.02
        if 3.0 < t < 3.5:
            continue
        out.append((t, 'js', JointState(t, commanded(t - LAG_S),
                                        [0.5 * math.sin(W * t), 1.2])))
    for k in range(6):  # 1 Hz; joint1_v at WARN from 2 s to 4 s
        t = float(k)
        out.append((t, 'diag', DiagnosticArray(t, 1 if 2 <= k < 4 else 0)))
    return [(t, key, typestore.serialize_cdr(msg, msg.__msgtype__))
            for t, key, msg in sorted(out, key=lambda e: e[0])]


def receive_ns(t):
    return T0_NS + round(t * 1e9) + 1000


def write_bag(path, storage='MCAP'):
    """The synthetic run, written by rosbags (MCAP: one chunk, no CRC)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin[storage]) as writer:
        conns = {key: writer.add_connection(topic, msgtype, typestore=typestore)
                 for key, (topic, msgtype) in TOPIC_TYPES.items()}
        for t, key, raw in events():
            writer.write(conns[key], receive_ns(t), raw)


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


def test_a_sqlite3_bag_is_read_by_rosbags(bag, tmp_path, capsys):
    sqlite = tmp_path / 'sqlite'
    write_bag(sqlite, storage='SQLITE3')
    run = read_run(sqlite)
    assert run.recovery.complete and not run.recovery.checked
    a, b = summarize(run), summarize(read_run(bag))
    assert a['topics'] == b['topics'] and a['tracking'] == b['tracking']
    assert main([str(sqlite), '--no-plots']) == 0
    assert 'Bag: complete (read by rosbags, not checked)' in capsys.readouterr().out


def test_not_a_bag(tmp_path):
    with pytest.raises(BagError, match='not a readable rosbag2'):
        read_run(tmp_path)
    assert main([str(tmp_path / 'missing')]) == 2


def write_goals(path, values):
    path.write_text(''.join(json.dumps({'t_s': 0.01 * k, 'id': 1, 'value': v, 'accepted': True})
                            + '\n' for k, v in enumerate(values)))


def test_the_mock_bus_ground_truth_ends_the_summary(bag, tmp_path, capsys):
    out, goals = tmp_path / 'analysis', tmp_path / 'goals.jsonl'
    write_goals(goals, [512, 614, 600])
    assert main([str(bag), '--out', str(out), '--no-plots', '--goals', str(goals),
                 '--config', str(REPO / 'config' / 'fumsnake5.yaml')]) == 0
    text = (out / 'summary.txt').read_text()
    assert text.endswith('Mock bus ground truth: 3 goal writes; largest |joint goal| 29.91 deg '
                         '(limit 30)\n  servo 1 (joint1_h): 29.91 deg\n')
    assert text in capsys.readouterr().out
    truth = json.loads((out / 'summary.json').read_text())['mock_bus_ground_truth']
    assert truth['goal_writes'] == 3 and truth['goal_max'] == {'1': 614}


def test_the_ground_truth_is_written_even_when_the_bag_is_unreadable(tmp_path, capsys):
    out, goals = tmp_path / 'analysis', tmp_path / 'goals.jsonl'
    write_goals(goals, [512])
    assert main([str(tmp_path / 'missing'), '--out', str(out), '--goals', str(goals),
                 '--config', 'fumsnake5.yaml']) == 2
    text = (out / 'summary.txt').read_text()
    assert text.startswith(f'Analysis of {tmp_path / "missing"} failed:\n')
    assert 'not a readable rosbag2' in text and 'Mock bus ground truth: 1 goal writes' in text
    assert 'not a readable rosbag2' in capsys.readouterr().err


def test_goals_need_a_robot_config_and_a_missing_goal_file_is_no_writes(bag, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main([str(bag), '--goals', str(tmp_path / 'goals.jsonl')])
    assert '--goals and --config go together' in capsys.readouterr().err
    out = tmp_path / 'analysis'
    assert main([str(bag), '--out', str(out), '--no-plots', '--goals',
                 str(tmp_path / 'goals.jsonl'), '--config', 'fumsnake5.yaml']) == 0
    assert 'Mock bus ground truth: no goal writes recorded' in (out / 'summary.txt').read_text()
    assert main([str(bag), '--out', str(out), '--no-plots', '--goals',
                 str(tmp_path / 'goals.jsonl'), '--config', 'no_such_robot.yaml']) == 2
    assert 'analyze: the ground truth:' in capsys.readouterr().err


def test_the_tracking_warm_up_counts_from_the_first_command_not_the_first_measurement():
    """The driver reports joint states before the gait starts; the warm-up begins with the
    first measurement that has a command to compare with."""
    from fumsnake_runs.bag import JointSeries, Run
    from fumsnake_runs.figures import WARMUP_S, tracking_figures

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


# --- bags the recorder did not close, or that are damaged (issue 17) ----------------------

CHUNK_S = 0.5


def write_chunked_bag(path):
    """The synthetic run as the recorder writes it: a chunk closed every 0.5 s of receive time
    (0-0.5 s, 0.5-1 s, ...), metadata.yaml at the close."""
    from rosbags.typesys import Stores, get_typestore

    from fumsnake_runs.bag_writer import BagWriter, TopicInfo

    typestore = get_typestore(Stores.ROS2_JAZZY)
    writer = BagWriter(path, fsync=False)
    ids = {key: writer.add_topic(TopicInfo(topic, msgtype, typestore.hash_rihs01(msgtype)),
                                 typestore.generate_msgdef(msgtype, ros_version=2)[0])
           for key, (topic, msgtype) in TOPIC_TYPES.items()}
    chunk = 0
    for t, key, raw in events():
        if t >= (chunk + 1) * CHUNK_S - 1e-9:
            writer.close_chunk()
            chunk = int(t / CHUNK_S + 1e-9)
        writer.write(ids[key], receive_ns(t), raw)
    writer.close()


@pytest.fixture(scope='module')
def chunked(tmp_path_factory):
    path = tmp_path_factory.mktemp('chunked') / 'run'
    write_chunked_bag(path)
    return path


def chunk_at(bag, t):
    """The mcap library's index entry of the chunk that starts at receive time t."""
    from mcap.reader import make_reader
    [mcap] = bag.glob('*.mcap')
    with mcap.open('rb') as stream:
        indexes = make_reader(stream).get_summary().chunk_indexes
    return next(c for c in indexes if c.message_start_time == receive_ns(t))


def counts_where(keep):
    """Messages per topic of the construction whose time t passes ``keep``."""
    out = {}
    for t, key, _ in events():
        if keep(t):
            topic = TOPIC_TYPES[key][0]
            out[topic] = out.get(topic, 0) + 1
    return out


def damaged_copy(chunked, tmp_path, damage, *, crashed=False):
    import shutil
    bag = tmp_path / 'run'
    shutil.copytree(chunked, bag)
    [mcap] = bag.glob('*.mcap')
    mcap.write_bytes(damage(bytearray(mcap.read_bytes())))
    if crashed:
        (bag / 'metadata.yaml').unlink()
    return bag


def test_the_chunked_bag_is_complete_and_reads_as_the_rosbags_one(chunked, bag, capsys):
    assert main([str(chunked), '--no-plots']) == 0
    assert 'Bag: complete (every chunk checked)' in capsys.readouterr().out
    a, b = summarize(read_run(chunked)), summarize(read_run(bag))
    assert a['topics'] == b['topics'] and a['tracking'] == b['tracking']


def test_a_bag_whose_recorder_was_killed_is_analysed_up_to_its_last_complete_chunk(
        chunked, tmp_path, capsys):
    index = chunk_at(chunked, 3.0)           # killed while writing the 3.0-3.5 s chunk
    cut = index.chunk_start_offset + index.chunk_length // 3
    bag = damaged_copy(chunked, tmp_path, lambda data: data[:cut], crashed=True)
    out = tmp_path / 'analysis'
    assert main([str(bag), '--out', str(out), '--no-plots']) == 3
    printed = capsys.readouterr()
    [line] = printed.err.splitlines()        # one line, no traceback
    assert line.startswith(f'analyze: {bag}: partial bag: ')
    assert 'run_0.mcap was not closed' in line and 'no metadata.yaml' in line
    assert (f'incomplete chunk in run_0.mcap at byte {index.chunk_start_offset} '
            f'({cut - index.chunk_start_offset} bytes, 3.00-3.49 s)') in line
    summary = json.loads((out / 'summary.json').read_text())
    want = counts_where(lambda t: t < 3.0)
    assert {t: f['count'] for t, f in summary['topics'].items()} == want
    assert summary['recording']['complete'] is False
    assert summary['recording']['lost_messages'] is None    # the file cannot say
    text = (out / 'summary.txt').read_text()
    assert 'Bag: PARTIAL' in text and '/joint_states: read up to 2.98 s' in text
    # the partial analysis: the tracking lag is still there
    assert summary['tracking']['joint1_h']['lag_s'] == pytest.approx(LAG_S, abs=1e-9)


def test_a_damaged_chunk_is_named_and_everything_before_and_after_is_analysed(
        chunked, tmp_path, capsys):
    index = chunk_at(chunked, 2.0)

    def flip(data):
        data[index.chunk_start_offset + index.chunk_length // 2] ^= 0x10
        return data

    bag = damaged_copy(chunked, tmp_path, flip)
    out = tmp_path / 'analysis'
    assert main([str(bag), '--out', str(out)]) == 3
    [line] = capsys.readouterr().err.splitlines()
    assert (f'damaged chunk in run_0.mcap at byte {index.chunk_start_offset} '
            f'({index.chunk_length} bytes, 2.00-2.49 s,') in line
    assert 'CRC mismatch' in line
    lost = counts_where(lambda t: 2.0 - 1e-9 <= t < 2.5 - 1e-9)
    assert f'Lost: {sum(lost.values())} messages on 4 topics' in line
    summary = json.loads((out / 'summary.json').read_text())
    want = counts_where(lambda t: not 2.0 - 1e-9 <= t < 2.5 - 1e-9)
    assert {t: f['count'] for t, f in summary['topics'].items()} == want
    assert summary['recording']['lost_messages'] == lost
    # the hole shows in the analysis of what was read: a second gap in the joint states
    js = [t for t, key, _ in events() if key == 'js' and not 2.0 - 1e-9 <= t < 2.5 - 1e-9]
    assert summary['topics']['/joint_states']['gaps'] == 2
    assert summary['topics']['/joint_states']['max_interval_s'] == pytest.approx(
        max(np.diff(js)), abs=1e-6)
    for name in ('tracking.png', 'effort.png', 'risk.png'):
        assert (out / name).stat().st_size > 0


def test_read_run_raises_on_a_partial_bag_unless_asked_for_what_can_be_read(chunked, tmp_path):
    from fumsnake_runs.errors import DamagedBag

    index = chunk_at(chunked, 1.0)
    bag = damaged_copy(chunked, tmp_path, lambda data: data[:index.chunk_start_offset + 50],
                       crashed=True)
    with pytest.raises(DamagedBag, match='was not closed') as raised:
        read_run(bag)
    assert raised.value.recovery.message_count == sum(counts_where(lambda t: t < 1.0).values())
    run = read_run(bag, partial=True)
    assert run.recovery is not None and not run.recovery.complete
    assert run.duration_s == pytest.approx(0.99, abs=1e-6)


def test_nothing_readable_is_exit_2_with_one_line(chunked, tmp_path, capsys):
    bag = damaged_copy(chunked, tmp_path, lambda data: b'\0' * len(data))
    assert main([str(bag)]) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith('analyze: ') and 'not an MCAP file' in line


def test_random_damage_never_answers_with_a_traceback(chunked, tmp_path, capsys):
    """Seeded damage anywhere: exit 0, 2 or 3 and at most one line on stderr, every time."""
    rng = np.random.default_rng(3)
    seen = set()
    for trial in range(40):
        def damage(data, trial=trial):
            if trial % 2:
                at = int(rng.integers(0, len(data)))
                data[at:at + 32] = rng.integers(0, 256, 32, dtype=np.uint8).tobytes()
                return data
            return data[:int(rng.integers(0, len(data)))]

        bag = damaged_copy(chunked, tmp_path / str(trial), damage, crashed=trial % 4 == 0)
        code = main([str(bag), '--out', str(tmp_path / f'out{trial}'), '--no-plots'])
        err = capsys.readouterr().err.splitlines()
        assert code in (0, 2, 3)
        assert len(err) == (code != 0) and all(e.startswith('analyze: ') for e in err)
        seen.add(code)
    assert 3 in seen
