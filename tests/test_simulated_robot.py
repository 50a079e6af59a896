"""End to end: 20 s of the simulated robot from the installed executables (scripts/stack.py, the
README's run command; the session's one run of it, tests/support/sim_runs.py), recorded,
analysed, and checked against the run itself.

Stated bounds: after a 3 s warm-up every joint tracks its command within 5 deg RMS and 15 deg at
worst. The servos are joints of the plant now, loaded by the floor: the RX-64's P loop with its
factory compliance slope (32 units, 26 N m/rad at full torque) droops by tau / k, 3.7 deg at the
1.7 N m peaks of joint2_v; offline (fumsnake_sim.offline, the driver's goal law, no stream lag)
the plant tracks within 2.0-3.4 deg RMS and 5.7 deg at worst, and the 100 Hz stream and the
driver's cycle add 20-30 ms of lag on 110 deg/s x 25 deg waves.
"""

import json
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
import yaml

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.mock.ground_truth import read_goal_writes, tally_of
import stack
from support.bags import read_bag, read_run
from support.sim_runs import DEFAULT_RUN_S, KERNELS_FILE, TRUTH_RATE_HZ
from support.workspace import REPO

pytestmark = [pytest.mark.integration, pytest.mark.stack]

STEADY_RMS_DEG = 5.0
STEADY_MAX_DEG = 15.0
#: Length of the simulated run, s, and the steady stretch at its end the gap checks need: the
#: last stream starts ~3-4 s into the bag on 2 cores (7 s once in CI, when the dynamics node
#: still started last, behind the seven others).
RUN_S = DEFAULT_RUN_S
STEADY_WINDOW_S = 3.0
ROBOT = load_robot_config('fumsnake5.yaml')
LINKS = ROBOT.link_names


def expected_topics():
    topics = {'/fumsnake/joint_commands', '/joint_states', '/diagnostics',
              '/fumsnake/predicted_effort', '/fumsnake/effort_residual',
              '/fumsnake/model/odometry', '/fumsnake/model/markers',
              '/fumsnake/head_camera/image_raw/compressed', '/fumsnake/head_camera/camera_info'}
    topics |= {'/fumsnake/plant/joint_states', '/fumsnake/plant/odometry',
               '/fumsnake/plant/link_poses'}
    for link in LINKS:
        topics |= {f'/fumsnake/{link}/contact_wrench', f'/fumsnake/{link}/cell_forces'}
        topics |= {f'/fumsnake/{link}/ir{k}' for k in range(1, 9)}
        topics.add(f'/fumsnake/plant/{link}/contact_wrench')
    return topics


def expected_statuses():
    names = {'gait_node: gait', 'driver_node: bus', 'link_sensors_node: bus',
             'camera_node: head camera', 'dynamics_node: model', 'mock_bus: bus',
             'mock_link_boards: bus', 'mock_camera: server', 'plant: world'}
    names |= {f'driver_node: servo {s.id} ({s.joint})' for s in ROBOT.servos}
    names |= {f'dynamics_node: {joint}' for joint in ROBOT.joint_names}
    names |= {f'link_sensors_node: {link} board' for link in LINKS}
    return names


@pytest.fixture(scope='module')
def run(default_run):
    return default_run


def test_every_node_ran_and_exited_cleanly(run):
    run_dir, _ = run
    codes = json.loads((run_dir / 'exit_codes.json').read_text())
    assert set(codes) == {exe for _, exe in stack.SIM_NODES}
    assert all(code == 0 for code in codes.values()), codes


def test_no_node_compiled_a_kernel_while_the_stack_ran(run):
    """The install's warm-up (fumsnake_dynamics.kernels, fumsnake_sim.kernels) covers every
    compiled kernel the nodes call: none was compiled, and none cached, during the run (a
    kernel left out compiles inside a starting node and stalls the stack)."""
    run_dir, _ = run
    kernels = json.loads((run_dir.parent / KERNELS_FILE).read_text())
    assert kernels['before'], 'the install was not warmed'
    changed = {name for name in set(kernels['before']) | set(kernels['after'])
               if kernels['before'].get(name) != kernels['after'].get(name)}
    assert not changed, f'compiled during the run: {sorted(changed)}'


def test_no_goal_beyond_the_limit_ever_reached_the_bus(run):
    run_dir, _ = run
    goals = [json.loads(line) for line in (run_dir / 'goals.jsonl').read_text().splitlines()
             if line.strip()]
    assert len(goals) > 8 * 500  # ~100 Hz x 8 servos
    worst = tally_of(read_goal_writes(run_dir / 'goals.jsonl'), ROBOT).max_abs_goal_deg
    assert set(worst) == set(ROBOT.servo_ids)
    assert max(worst.values()) <= math.degrees(ROBOT.joint_limit_rad) + 1e-9
    assert max(worst.values()) > 20.0  # the gait did reach the servos (25 deg waves)
    assert all(g['accepted'] for g in goals)


def _diagnostic_values(run_dir, name):
    """(stamp s since the bag start, key-values) of every report of status ``name``."""
    return [(d.t, d.values) for d in read_run(run_dir / 'bag').diagnostics if d.name == name]


#: Once every stream flows (~3-4 s into the bag on 2 cores), streams settle for this long
#: before gaps count: within ~2 s of that, while the eight processes finish starting (the
#: driver's bus loop process, the model's compiled kernels, the recorder's 60 subscriptions
#: being matched), one stall of ~0.3 s was seen in some runs.
SETTLE_S = 2.5
#: Largest hole between two samples a node produced (header stamps) of a >= 5 Hz stream.
MAX_STAMP_GAP_S = 0.25
#: Largest hole in what reached the recorder: a sample lost on the way holds up its reliable
#: stream until repaired, at the next DDS heartbeat (0.1 s with config/fastdds.xml).
MAX_RECEIVE_GAP_S = 0.5


class _Stream:
    def __init__(self):
        self.receive_s, self.stamp_s = [], []


@pytest.fixture(scope='module')
def streams(run) -> dict:
    """Every topic's receive times and header stamps (s since the bag's first message), read
    straight from the bag with rosbags (not through the analysis under test)."""
    run_dir, _ = run
    bag = read_bag(run_dir / 'bag')
    streams = {}
    for m in bag.messages:
        stream = streams.setdefault(m.topic, _Stream())
        stream.receive_s.append((m.receive_ns - bag.start_ns) * 1e-9)
        if m.stamp_ns is not None:
            stream.stamp_s.append((m.stamp_ns - bag.start_ns) * 1e-9)
    for stream in streams.values():
        stream.receive_s = np.sort(stream.receive_s)
        stream.stamp_s = np.sort(stream.stamp_s)
    return streams


def test_the_bag_holds_every_topic_without_gaps(run, streams):
    run_dir, _ = run
    summary = json.loads((run_dir / 'summary.json').read_text())
    recorded = json.loads((run_dir / 'recorded.json').read_text())['counts']
    topics = summary['topics']
    assert expected_topics() <= set(topics), expected_topics() - set(topics)
    for topic in expected_topics():
        assert topics[topic]['count'] == recorded[topic]  # the analysis read every message
    # /diagnostics gathers 1-2 Hz reports of many nodes: not one periodic stream
    streams = {topic: stream for topic, stream in streams.items()
               if topic in expected_topics() - {'/diagnostics'}}
    steady_from = max(stream.receive_s[0] for stream in streams.values()) + SETTLE_S
    assert steady_from < RUN_S - STEADY_WINDOW_S, 'the stack took too long to start'
    # the gait's commands and the driver's samples come at the rates the two nodes report
    # achieving (the gait's 100 Hz timer; one sample a bus cycle, at most 100 Hz): how fast the
    # host lets them run is a benchmark's figure (scripts/bench_gait.py, bench_driver.py)
    for topic, status, key, cap_hz in (
            ('/fumsnake/joint_commands', 'gait_node: gait', 'achieved_rate_hz', 100.0),
            ('/joint_states', 'driver_node: bus', 'loop_rate_hz', 100.0)):
        reported = [float(v[key]) for t, v in _diagnostic_values(run_dir, status)
                    if t > steady_from]
        stamps = streams[topic].stamp_s[streams[topic].stamp_s > steady_from]
        rate = (stamps.size - 1) / (stamps[-1] - stamps[0])
        assert len(reported) >= 2 and rate == pytest.approx(
            min(float(np.median(reported)), cap_hz), rel=0.1), (topic, rate, reported)
    for topic, stream in streams.items():
        if topics[topic]['rate_hz'] < 5.0:
            continue
        stamps = stream.stamp_s[stream.stamp_s > steady_from]
        received = stream.receive_s[stream.receive_s > steady_from]
        assert stamps.size > 10 and received.size > 10, topic
        gap = np.diff(stamps)
        assert gap.max() < MAX_STAMP_GAP_S, \
            f'{topic}: no sample stamped for {gap.max():.3f} s after {stamps[gap.argmax()]:.2f} s'
        gap = np.diff(received)
        assert gap.max() < MAX_RECEIVE_GAP_S, \
            f'{topic}: nothing received for {gap.max():.3f} s after {received[gap.argmax()]:.2f} s'


def test_no_command_published_between_two_reports_is_missing_from_the_bag(run):
    """gait_node counts what it publishes: between any two of its reports the bag has exactly
    that many commands (the recorder lost none)."""
    run_dir, _ = run
    bag = read_run(run_dir / 'bag')
    reports = [(d.t, int(d.values['published'])) for d in bag.diagnostics
               if d.name == 'gait_node: gait']
    stamps = bag.commands.t
    # the last report may arrive before the commands still in flight when the recording
    # stopped (one stream's backlog at the end is not a loss inside the run): the window ends
    # at a report half a second before the last recorded command
    reports = [(t, n) for t, n in reports if t <= stamps[-1] - 0.5]
    assert len(reports) >= 5
    (t1, n1), (t2, n2) = reports[1], reports[-1]
    assert np.count_nonzero((stamps > t1) & (stamps <= t2)) == n2 - n1


def test_camera_frames_in_order_and_only_the_reported_drops_missing(run):
    run_dir, _ = run
    indices, received_ns = [], []
    for m in read_bag(run_dir / 'bag').of('/fumsnake/head_camera/image_raw/compressed'):
        data = bytes(m.msg.data)
        marker = data.index(b'fumsnake-frame index=') + len(b'fumsnake-frame index=')
        indices.append(int(data[marker:data.index(b' ', marker)]))
        received_ns.append(m.receive_ns)
    streamed_s = (received_ns[-1] - received_ns[0]) * 1e-9
    assert streamed_s > 4.0  # the camera streamed for most of the run
    fps = yaml.safe_load((REPO / 'config' / 'sim.params.yaml').read_text())[
        'camera_node']['ros__parameters']['expected_fps']
    assert len(indices) > 0.8 * fps * streamed_s
    steps = np.diff(indices)
    assert np.all(steps >= 1), 'frames out of order or repeated'
    # every frame missing from the bag is one the camera path reported as dropped (the mock
    # camera skips frames when it falls behind, like a real one); the recorder lost none
    reports = _diagnostic_values(run_dir, 'camera_node: head camera')
    dropped = int(reports[-1][1]['dropped_frames'])
    assert int(np.sum(steps - 1)) <= dropped


def test_predicted_torques_and_every_diagnostic_are_present(run):
    run_dir, _ = run
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert expected_statuses() <= set(summary['diagnostics']), \
        expected_statuses() - set(summary['diagnostics'])
    for joint in ROBOT.joint_names:
        figures = summary['effort'][joint]
        peak = figures['peak_abs_predicted_nm']
        assert math.isfinite(peak) and 0.01 < peak < ROBOT.servo_model.stall_torque_nm
        # the measured effort is the plant's, not the prediction echoed back: the residual is
        # what the two engines disagree by (docs/dynamics.md 13), and the servos read the plant
        assert figures['residual_rms_nm'] > 0.05, (joint, figures)
        assert figures['measured_minus_plant_rms_nm'] < 0.5 * figures['rms_plant_nm'], \
            (joint, figures)
    odometry = summary['odometry']
    assert odometry is not None and odometry['plant']['speed_m_s'] > 0.0
    # the predictions cover the run once the model has settled
    assert summary['topics']['/fumsnake/predicted_effort']['count'] > 0.5 * \
        summary['topics']['/fumsnake/joint_commands']['count']


def test_joint_tracking_within_the_stated_bound(run):
    run_dir, _ = run
    tracking = json.loads((run_dir / 'summary.json').read_text())['tracking']
    assert set(tracking) == set(ROBOT.joint_names)
    for joint, figures in tracking.items():
        assert math.degrees(figures['steady_rms_rad']) <= STEADY_RMS_DEG, (joint, figures)
        assert math.degrees(figures['steady_max_abs_rad']) <= STEADY_MAX_DEG, (joint, figures)


def test_analysis_figures_match_the_bag(run):
    """Recompute one figure straight from the bag with rclpy's deserialiser."""
    run_dir, printed = run
    summary = json.loads((run_dir / 'summary.json').read_text())
    peaks = {name: 0.0 for name in ROBOT.joint_names}
    for m in read_bag(run_dir / 'bag').of('/joint_states'):
        msg = deserialize_message(m.raw, JointState)
        for name, position in zip(msg.name, msg.position, strict=True):
            peaks[name] = max(peaks[name], abs(position))
    for joint, peak in peaks.items():
        assert summary['tracking'][joint]['max_abs_measured_rad'] == pytest.approx(peak)
    for name in ('summary.txt', 'tracking.png', 'effort.png', 'risk.png'):
        assert (run_dir / name).stat().st_size > 0
    assert 'Mock bus ground truth' in (run_dir / 'summary.txt').read_text()
    assert 'Joint tracking' in printed


def test_status_line_showed_the_stack(run):
    run_dir, _ = run
    line = (run_dir / 'status.txt').read_text()
    assert 'sidewinding (walking)' in line
    assert 'driver' in line and 'Hz OK' in line
    assert 'peak N·m 1_h=' in line


#: A dynamic transform is taken at a stamp when it has samples at most this far before and
#: after it (tf2 interpolates between any two; a hole this long is a stalled publisher).
TF_MAX_GAP_S = 0.3


@pytest.fixture(scope='module')
def tf_bag(run):
    """The bag's TF tree, every other message's frame ids with their stamps, and the samples of
    the plant's /fumsnake/plant/link_poses (read with rosbags, not through the analysis)."""
    from support.tf_tree import TfTree

    run_dir, _ = run
    tree, frames, poses, tf_samples = TfTree(), [], {}, {}
    for m in read_bag(run_dir / 'bag').messages:
        msg = m.msg
        if m.topic in ('/tf', '/tf_static'):
            for t in msg.transforms:
                ns = t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec
                tree.add(t.header.frame_id, t.child_frame_id, ns,
                         static=m.topic == '/tf_static')
                tf_samples.setdefault((t.header.frame_id, t.child_frame_id), []).append(
                    (ns, t.transform))
            continue
        headers = [msg.header] if hasattr(msg, 'header') else []
        headers += [marker.header for marker in getattr(msg, 'markers', [])]
        for header in headers:
            if header.frame_id:
                ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
                frames.append((m.topic, header.frame_id, ns))
                if getattr(msg, 'child_frame_id', ''):
                    frames.append((m.topic, msg.child_frame_id, ns))
        if m.topic == '/fumsnake/plant/link_poses':
            poses[m.stamp_ns] = msg.poses
    tree.finish()
    return tree, frames, poses, tf_samples


def test_every_frame_id_has_a_tf_path_to_odom_at_its_stamp(tf_bag):
    """Every frame id of every message (headers, markers, odometry's child) has a transform to
    ``odom`` at the message's stamp, once every TF publisher is up and settled (as the gap
    checks: the start-up stall of ~0.3 s, SETTLE_S); before that (start-up) and after the last
    sample of some transform (the end) only whether the frame is known."""
    tree, frames, _, _ = tf_bag
    first_ns, last_ns = tree.span_ns()
    first_ns += round(SETTLE_S * 1e9)
    # as the gap checks: every stream, the TF publishers' too, flows for the last few seconds
    assert (last_ns - first_ns) * 1e-9 > STEADY_WINDOW_S, 'TF was up for too short a stretch'
    checked, failures = set(), {}
    for topic, frame, ns in frames:
        assert frame in tree.frames(), f'{topic}: unknown frame {frame!r}'
        if first_ns <= ns <= last_ns:
            checked.add((topic, frame))
            why = tree.path(frame, 'odom', ns, round(TF_MAX_GAP_S * 1e9))
            if why:
                failures.setdefault((topic, frame), why)
    assert not failures, failures
    seen = {(topic, frame) for topic, frame, _ in frames}
    assert checked == seen   # every topic's every frame had messages while TF was up
    assert {'odom', 'world', 'link1', 'link5_ir3', 'head_camera_optical',
            'plant/link1'} <= {frame for _, frame in seen}


def test_tf_rates_and_static_frames_as_documented(run, tf_bag):
    """docs/interfaces.md "TF tree": the bag's transforms are the table's (by index pattern),
    static ones on /tf_static, dynamic ones at the table's rate (±15 %), or at the value this
    run gave the parameter the table names for it (the plant's truth at TRUTH_RATE_HZ)."""
    from support.interfaces_doc import tf_rows
    from support.tf_tree import frame_pattern

    run_dir, _ = run
    set_here = stack.run_parameters(run_dir)
    assert float(set_here['plant']['publish_rate_hz']) == TRUTH_RATE_HZ
    tree, _, _, _ = tf_bag
    first_ns, last_ns = tree.span_ns()
    documented = {(r.parent, r.child): r for r in tf_rows()}
    bag = {}
    for child, edge in tree.edges.items():
        key = (frame_pattern(edge.parent), frame_pattern(child))
        bag.setdefault(key, []).append(edge)
    assert set(bag) == set(documented)
    for key, edges in bag.items():
        row = documented[key]
        assert all(e.static == (row.topic == '/tf_static') for e in edges), key
        for edge in edges:
            if edge.static:
                assert len(edge.stamps_ns) == 1, key   # published once, latched
                continue
            stamps = np.sort([s for s in edge.stamps_ns if first_ns <= s <= last_ns])
            # the rate a publisher keeps: its median step (a timer on a busy host skips
            # periods, and the mean rate of the plant's 50 Hz truth was once 42 Hz; ci69)
            rate = 1.0 / (np.median(np.diff(stamps)) * 1e-9)
            expected = float(set_here.get(row.publisher, {}).get(row.rate_parameter,
                                                                 row.rate_hz))
            assert rate == pytest.approx(expected, rel=0.15), (key, rate)
    n = len(LINKS)
    assert sum(1 for e in tree.edges.values() if e.static) == n * 16 + n + 2 + 1


def test_the_plants_tf_is_its_ground_truth(tf_bag):
    """world → plant/link<k> = the link_poses sample of the same stamp moved half a link along
    the link's x axis (its body frame at the centre)."""
    _, _, poses, tf_samples = tf_bag
    half = ROBOT.links.length_m / 2
    compared = 0
    for k, link in enumerate(LINKS):
        for ns, t in tf_samples[('world', f'plant/{link}')]:
            if ns not in poses:
                continue
            p = poses[ns][k]
            w, x, y, z = p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z
            x_axis = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])
            expected = np.array([p.position.x, p.position.y, p.position.z]) + half * x_axis
            got = t.translation
            np.testing.assert_allclose([got.x, got.y, got.z], expected, atol=1e-12)
            r = t.rotation
            assert (r.x, r.y, r.z, r.w) == pytest.approx((x, y, z, w), abs=1e-15)
            compared += 1
    assert compared > 5 * 10 * len(LINKS)
