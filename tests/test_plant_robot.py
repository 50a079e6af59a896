"""The simulated robot on its plant: what the mocks report is physics, checked from the bag.

Two runs of scripts/stack.py (the README's run command) with the installed executables:

- the session's default run (tests/support/sim_runs.py, shared with
  tests/test_simulated_robot.py; the plant's truth at 50 Hz): the measured efforts are the
  plant's servo torques and follow the gait; the load cells carry the robot's weight;
- a wall across the snake's path (a scene file of this test): the IR ranges to it match the
  geometry of the plant's ground truth, and once the body pushes into it the dynamics node's
  unexpected-load flag rises on the joints that push, from physics alone (no fault switch).
"""

import functools
import json
import math

import numpy as np
import pytest
import yaml

from fumsnake_description.robot_config import load_robot_config
from fumsnake_sensors.calibration import load_link_sensors_config
from support import bags
from support.sim_runs import TRUTH_RATE_HZ, run_sim

pytestmark = [pytest.mark.integration, pytest.mark.stack]

ROBOT = load_robot_config('fumsnake5.yaml')
SENSORS = load_link_sensors_config('', ROBOT)
WEIGHT_N = ROBOT.links.count * ROBOT.links.mass_kg * ROBOT.ground.gravity_m_s2
GAIT_PERIOD_S = 360.0 / 110.0      # Eq. 21: omega = 110 deg/s
#: Gait start-up (ramp) and the nodes' start: steady from here on (s into the bag), in a run
#: whose joints walk by WALKING_BY_S; a stack that came up later (:func:`late_s`) shifts it.
STEADY_FROM_S = 8.0
#: The joints reach WALKING_ANGLE_RAD (Eq. 21's amplitude is 25 deg, 0.44 rad) ~2.2 s into the
#: bag; on a loaded 2-core machine the driver's first /joint_states once came at 6.8 s and the
#: joints walked from 9.3 s.
WALKING_BY_S = 6.0
WALKING_ANGLE_RAD = 0.3
@functools.cache
def late_s(run_dir) -> float:
    """How much later than WALKING_BY_S this run's measured joints began to walk (0 if not):
    the stack's start-up time depends on the machine's load, the physics after it does not.
    Read once per run (two tests share each run)."""
    states = read_bag(run_dir, {'/joint_states'})['/joint_states']
    swing = np.abs(np.array([m.position for m in states.msgs])).max(axis=1)
    walking = np.flatnonzero(swing > WALKING_ANGLE_RAD)
    assert walking.size, 'the joints never walked'
    return max(0.0, float(states.t[walking[0]]) - WALKING_BY_S)


class Series:
    """One topic's messages: header stamps and the recorder's receive times (s since the bag's
    start), and the messages."""

    def __init__(self):
        self.t, self.received, self.msgs = [], [], []


def read_bag(run_dir, topics) -> dict[str, Series]:
    """``topics``' messages of the run's bag (read once per session, tests/support/bags.py),
    ordered by their header stamps."""
    bag = bags.read_bag(run_dir / 'bag')
    out = {}
    for m in bag.of(*topics):
        series = out.setdefault(m.topic, Series())
        series.t.append((m.stamp_ns - bag.start_ns) * 1e-9)
        series.received.append((m.receive_ns - bag.start_ns) * 1e-9)
        series.msgs.append(m.msg)
    for series in out.values():
        order = np.argsort(series.t, kind='stable')
        series.t = np.array(series.t)[order]
        series.received = np.array(series.received)[order]
        series.msgs = [series.msgs[i] for i in order]
    return out


def quaternion_matrix(q) -> np.ndarray:
    """The rotation matrix of a geometry_msgs Quaternion."""
    return rotation_matrices(np.array([q.w, q.x, q.y, q.z]))


def rotation_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4), w first."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)],
        -2)


def pose_arrays(poses: Series) -> tuple[np.ndarray, np.ndarray]:
    """Every sample's link frames as arrays, made once per series: origins (N, n, 3) and
    quaternions (N, n, 4), w first (the IR check asks for some 30 000 moments)."""
    if not hasattr(poses, 'arrays'):
        poses.arrays = (
            np.array([[[p.position.x, p.position.y, p.position.z] for p in m.poses]
                      for m in poses.msgs]),
            np.array([[[p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z]
                       for p in m.poses] for m in poses.msgs]))
    return poses.arrays


def poses_at(poses: Series, t: float, links=slice(None)):
    """The plant's link frames at ``t`` (origins (n, 3), rotations (n, 3, 3); of ``links``
    only when given), interpolated between the two samples around it (linear, normalised
    quaternion), and the interval."""
    i = int(np.clip(np.searchsorted(poses.t, t), 1, len(poses.t) - 1))
    t0, t1 = poses.t[i - 1], poses.t[i]
    a = float(np.clip((t - t0) / (t1 - t0), 0.0, 1.0)) if t1 > t0 else 0.0
    origins, quaternions = pose_arrays(poses)
    x0, x1 = origins[i - 1, links], origins[i, links]
    q0, q1 = quaternions[i - 1, links], quaternions[i, links]
    q1 = np.where((np.sum(q0 * q1, axis=-1) >= 0)[..., None], q1, -q1)
    q = (1 - a) * q0 + a * q1
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return (1 - a) * x0 + a * x1, rotation_matrices(q), t1 - t0


# --- the plant's truth against what the mocks report -------------------------------------


@pytest.fixture(scope='module')
def truth_run(default_run):
    """The session's default run, the plant's truth at TRUTH_RATE_HZ (until 2026-12 a run of
    its own, the plant alone behind the mocks: ``--without dynamics_node``, whose node list
    tests/scripts/test_stack.py checks)."""
    run_dir, _ = default_run
    return run_dir


def test_the_measured_efforts_are_the_plants_torques_and_follow_the_gait(truth_run):
    bag = read_bag(truth_run, {'/joint_states', '/fumsnake/plant/joint_states'})
    measured, truth = bag['/joint_states'], bag['/fumsnake/plant/joint_states']
    assert len(measured.t) > 500 and len(truth.t) > 300
    names = list(measured.msgs[0].name)
    assert names == list(ROBOT.joint_names)
    effort = np.array([m.effort for m in measured.msgs])
    steady_from_s = STEADY_FROM_S + late_s(truth_run)
    true = np.array([m.effort for m in truth.msgs])
    # compare where the truth brackets a measurement within 25 ms (the plant node publishes
    # every 20 ms; a stalled moment of either stream would be interpolated across, not seen)
    after = np.clip(np.searchsorted(truth.t, measured.t), 1, len(truth.t) - 1)
    bracketed = ((truth.t[after] - truth.t[after - 1] < 0.025)
                 & (measured.t > steady_from_s) & (measured.t < truth.t[-1]))
    assert np.count_nonzero(bracketed) > 300
    t = measured.t[bracketed]
    for j, name in enumerate(names):
        seen = effort[bracketed, j]
        expected = np.interp(t, truth.t, true[:, j])
        scale = np.sqrt(np.mean(expected ** 2))
        assert scale > 0.1, f'{name}: the plant hardly loads it ({scale:.3f} N m RMS)'
        # Present Load (0.1 % of the stall torque) of the same physics, sampled 0-20 ms apart:
        # the torque has content faster than that (the position loop, stick-slip on the
        # floor), so the two samplings differ by ~10-20 % RMS and correlate at 0.96-0.99
        error = np.sqrt(np.mean((seen - expected) ** 2))
        assert error < 0.3 * scale, (name, error, scale)
        assert np.corrcoef(seen, expected)[0, 1] > 0.9, name
        # the load repeats with the gait's period
        keep = t + GAIT_PERIOD_S <= t[-1]
        lagged = np.interp(t[keep] + GAIT_PERIOD_S, t, seen)
        assert np.corrcoef(seen[keep], lagged)[0, 1] > 0.6, name


def test_the_load_cells_carry_the_robots_weight(truth_run):
    links = ROBOT.link_names
    topics = {f'/fumsnake/{link}/contact_wrench' for link in links}
    bag = read_bag(truth_run, topics | {'/fumsnake/plant/link_poses'})
    poses = bag['/fumsnake/plant/link_poses']
    end_s = poses.t[-1] - 0.5
    steady_from_s = STEADY_FROM_S + late_s(truth_run)
    # each link's vertical load: the time average of every reading of its cells in the steady
    # stretch, each turned to the world by the link's pose at its stamp (the cells sample a
    # spiky spring-damper contact, 0.4 x the weight RMS per reading: averaging every reading
    # rather than those next to a truth sample halves the run-to-run spread, ~1 % here)
    vertical_n, seconds = [], np.arange(steady_from_s, end_s - 1.0, 1.0)
    per_second = np.zeros(len(seconds))
    for k, link in enumerate(links):
        series = bag[f'/fumsnake/{link}/contact_wrench']
        steady = [(t, m) for t, m in zip(series.t, series.msgs, strict=True)
                  if steady_from_s < t < end_s]
        assert len(steady) > 300, (link, len(steady))    # ~90 a second over >= 6 s
        t = np.array([t for t, _ in steady])
        z = np.array([(poses_at(poses, t)[1][k] @ [m.wrench.force.x, m.wrench.force.y,
                                                   m.wrench.force.z])[2] for t, m in steady])
        vertical_n.append(np.mean(z))
        per_second += [np.mean(z[(t >= a) & (t < a + 1.0)]) for a in seconds]
    assert sum(vertical_n) == pytest.approx(WEIGHT_N, rel=0.05), \
        f'1 s means / weight: {np.round(per_second / WEIGHT_N, 3)}'


def test_the_servos_report_the_plants_temperature_and_every_stream_is_there(truth_run):
    summary = json.loads((truth_run / 'summary.json').read_text())
    topics = set(summary['topics'])
    assert {'/fumsnake/plant/joint_states', '/fumsnake/plant/odometry',
            '/fumsnake/plant/link_poses'} <= topics
    assert 'plant: world' in summary['diagnostics']
    assert summary['diagnostics']['plant: world']['worst'] in ('OK', 'WARN')


# --- a wall across the path ---------------------------------------------------------------

#: The wall's face (x of its side towards the snake), its extent, and the run: the first shell
#: reaches the face some 10 s after the joints start walking, and the run goes on long enough
#: after it for the body to push and the flag to rise (a 32 s run ended before it did, once).
#: At 0.15 m the body once reached it 9.96 s into the bag, before the 2 s of steady free walking
#: the flag's test compares with (the stack up sooner since its byte code is compiled once).
WALL_FACE_X = -0.20
WALL_HALF_WIDTH_M, WALL_HEIGHT_M = 2.0, 1.0
WALL_S = 40
#: The dynamics node's unexpected-load threshold for this run: above what the model and the
#: plant disagree by in free motion on this gait (max 1.6 N m at joint2_v after the start,
#: docs/dynamics.md "The model against the plant"), so only something the model does not know
#: of can raise it.
RESIDUAL_THRESHOLD_NM = 1.8
#: The nine processes are started and their streams settled (the bag's streams all flow from
#: ~3-4 s on 2 cores; while they start, a mock's reply can wait behind them and its reading then
#: comes later than its poll's stamp).
STACK_UP_S = 6.0
#: Beams further than this from the wall's normal are not compared: at grazing incidence the
#: range changes by tan(incidence) x range per radian the link turns, and the 6 deg beam of a
#: real ranger has no single range there.
MAX_INCIDENCE_DEG = 60.0
RESIDUAL_HOLD_S = 0.2
#: The stretch before an unexpected-load flag whose measured effort caused it, s (the hold, the
#: dynamics node's reporting period, and the stroke of the gait that pushed).
FLAG_CAUSE_S = 2.0


@pytest.fixture(scope='module')
def wall_run(colcon_install, tmp_path_factory):
    folder = tmp_path_factory.mktemp('wall')
    scene = folder / 'wall_scene.yaml'
    scene.write_text(yaml.safe_dump({'scene': {'noise_counts': 1.0, 'seed': 3, 'world': {
        'start': {'x_m': 0.0, 'y_m': 0.0, 'yaw_deg': 0.0},
        'bodies': [{'name': 'wall', 'shape': 'box',
                    'size_m': [0.1, 2 * WALL_HALF_WIDTH_M, WALL_HEIGHT_M],
                    'position_m': [WALL_FACE_X - 0.05, 0.0, WALL_HEIGHT_M / 2]}]}}}))
    run_dir, _ = run_sim(
        colcon_install, folder / 'runs', '--scene', str(scene),
        '--set', f'plant:publish_rate_hz:={TRUTH_RATE_HZ}',
        '--set', f'dynamics_node:residual_threshold_nm:={RESIDUAL_THRESHOLD_NM}',
        '--set', f'dynamics_node:residual_hold_s:={RESIDUAL_HOLD_S}',
        # the flag from the wall's physics alone: the governor would lower the gait as the
        # body pushes (the unexplained load eats the budget)
        '--set', 'dynamics_node:governor_enabled:=false',
        '--no-plots',   # its tests read the bag (the default run's figures are checked)
        duration_s=WALL_S)
    return run_dir


def wall_distance(origin, direction) -> float:
    """Along a ray, the distance to the wall's face (inf if it looks away, passes beside or
    over the wall, or hits the floor first)."""
    if direction[0] >= -1e-9:
        return math.inf
    d = (WALL_FACE_X - origin[0]) / direction[0]
    hit = origin + d * direction
    if abs(hit[1]) > WALL_HALF_WIDTH_M or not 0.0 <= hit[2] <= WALL_HEIGHT_M:
        return math.inf
    floor = -origin[2] / direction[2] if direction[2] < -1e-9 else math.inf
    return d if d < floor else math.inf


def first_contact_s(poses: Series) -> float:
    """When a shell first reaches the wall's face (the plant's ground truth); inf if never."""
    for t, msg in zip(poses.t, poses.msgs, strict=True):
        if _shell_min_x(msg, ROBOT.links.length_m, ROBOT.links.radius_m) <= WALL_FACE_X + 2e-3:
            return float(t)
    return math.inf


def _expected_range(poses: Series, t: float, k: int, mount, half: float, *,
                    max_incidence_deg: float = MAX_INCIDENCE_DEG):
    """The wall's range along link ``k``'s ``mount`` beam from the truth at ``t``; None where
    the truth stream stalled around ``t`` or the beam meets the wall further than
    ``max_incidence_deg`` from its normal."""
    origins, rotations, interval = poses_at(poses, t, k)
    if interval > 0.03:              # the truth stream stalled here: no reference
        return None
    rot = rotations
    point = origins + rot @ (np.array(mount.position_m) + [half, 0.0, 0.0])
    beam = rot @ np.array(mount.direction)
    if -beam[0] < math.cos(math.radians(max_incidence_deg)):
        return None                  # grazing: the 6 deg beam has no one range
    return wall_distance(point, beam)


#: When a range was sensed, against its poll's stamp: the plant casts the rays every 10 ms
#: (``ir_period_s``) and may run up to 50 ms behind the wall clock before it slips
#: (``MAX_LAG_S``), so the ranges a board answers with can be some 60 ms older than the poll
#: (a range matching the geometry of 68 ms before its stamp, 6 mm from the -60 ms moment, was
#: seen twice on a loaded host). Their latest moment is not a guess: the board answers after the
#: poll, and no range was sensed after the recorder received it, however late a busy host ran
#: the mock board (the old bound, the poll's +20 ms, once left a range 10 mm off). A range is the
#: geometry at some moment from ``SENSED_EARLIEST_S`` before its stamp to its receipt (the
#: beams sweep the wall at up to 0.8 m/s, so 10 ms of age is 8 mm).
SENSED_EARLIEST_S = -0.1
#: The grid the window is searched on, s.
SENSED_STEP_S = 0.002
#: ... to within this: one count of noise is 1.6 mm of range at 0.6-0.8 m (the IR curve).
SENSED_ERROR_M = 0.005
#: The share of ranges that may lie beyond SENSED_ERROR_M (at least one), and how far, m: one of
#: 40-141 a run is seen now and then on a clean-clone run (10.2 mm at 0.64 m, link2 ir6 9.4 s
#: into the run, 1.5 s before the body reached the wall; 3.4 mm is the worst of three quiet runs)
SENSED_STRAYS = 0.03
SENSED_STRAY_M = 0.02


def test_ir_ranges_to_the_wall_match_the_geometry_while_approaching(wall_run):
    links = ROBOT.link_names
    topics = {f'/fumsnake/{link}/ir{k}' for link in links for k in range(1, 9)}
    bag = read_bag(wall_run, topics | {'/fumsnake/plant/link_poses'})
    poses = bag['/fumsnake/plant/link_poses']
    contact_s = first_contact_s(poses)
    stack_up_s = STACK_UP_S + late_s(wall_run)
    half = ROBOT.links.length_m / 2
    at_stamp, in_window, worst = [], [], None
    for k, link in enumerate(links):
        for j, mount in enumerate(SENSORS.ir_sensors):
            series = bag[f'/fumsnake/{link}/ir{j + 1}']
            for t, received, msg in zip(series.t, series.received, series.msgs, strict=True):
                if t < stack_up_s:
                    continue
                if t >= contact_s:
                    break
                if not SENSORS.ir_min_range_m <= msg.range <= SENSORS.ir_max_range_m:
                    continue
                expected = _expected_range(poses, t, k, mount, half)
                if expected is None or not (SENSORS.ir_min_range_m + 0.01 <= expected
                                            <= SENSORS.ir_max_range_m - 0.01):
                    continue
                # the moments of the window (SENSED_EARLIEST_S before the stamp to the receipt)
                # the truth has a reference for (the stamp's among them), at any incidence:
                # the grazing cut-off picks which readings are compared, but the plant casts
                # one exact ray, and the moment a reading was sensed can lie just past the
                # cut-off while its stamp lies inside (a range that matched the geometry 14 ms
                # before its stamp at 60.2 deg was once taken for 5 mm off)
                moments_s = np.arange(t + SENSED_EARLIEST_S, max(received, t) + 1e-9,
                                      SENSED_STEP_S)
                window = [e for e in (_expected_range(poses, moment, k, mount, half,
                                                      max_incidence_deg=90.0)
                                      for moment in moments_s) if e is not None]
                at_stamp.append(abs(msg.range - expected))
                in_window.append(min(abs(msg.range - e) for e in [expected, *window]))
                if worst is None or in_window[-1] > worst[0]:
                    worst = (in_window[-1], f'{link} ir{j + 1} at {t:.2f} s, received '
                                            f'{received - t:+.3f} s: {msg.range:.3f} m')
    # enough readings for the check to mean something: 40-141 in a run (the ~5 s of approach;
    # how many beams face the wall depends on the body's heading as it arrives)
    assert len(at_stamp) >= 20, len(at_stamp)
    # each range is the geometry of a moment its sensing can be from, to within the noise; but
    # for a stray few (SENSED_STRAYS), never further than SENSED_STRAY_M: what the reference
    # does not model (the beam grazing another link's shell near the wall, a host that ran the
    # plant later than its slip allows) is rare, a wrong pipeline (stamps, rays, the range
    # curve) moves every reading
    off = np.array(in_window)
    strays = int(np.sum(off >= SENSED_ERROR_M))
    assert strays <= max(1, SENSED_STRAYS * len(off)), \
        f'{strays} of {len(off)} ranges {SENSED_ERROR_M * 1e3:g} mm or more off the geometry ' \
        f'(worst {worst[0]:.4f} m: {worst[1]})'
    assert worst[0] < SENSED_STRAY_M, f'{worst[0]:.4f} m off the geometry ({worst[1]})'
    # and at the poll's stamp itself, typically within the noise too (10 ms of age at most)
    assert np.median(at_stamp) < 0.002, f'median {np.median(at_stamp):.4f} m at the stamps'


def test_pushing_into_the_wall_raises_the_unexpected_load_flag_from_physics(wall_run):
    run = bags.read_run(wall_run / 'bag')
    poses = read_bag(wall_run, {'/fumsnake/plant/link_poses'})['/fumsnake/plant/link_poses']
    contact_s = first_contact_s(poses)
    assert contact_s < WALL_S - 6.0, 'the body did not reach the wall in time'
    steady_from_s = STEADY_FROM_S + late_s(wall_run)
    assert contact_s > steady_from_s + 2.0
    flags = {}
    for d in run.diagnostics:
        if d.name.startswith('dynamics_node: joint') and d.values.get('unexpected_load') == \
                'True':
            flags.setdefault(d.name.split(': ')[1], []).append(d.t)
    before = {j: ts for j, ts in flags.items() if any(steady_from_s < t < contact_s for t in ts)}
    after = {j: ts for j, ts in flags.items() if any(t > contact_s for t in ts)}
    assert not before, f'flagged before the wall: {before}'
    assert after, 'no joint flagged after the body reached the wall'
    # the flagged joints are the ones the wall loads: in the FLAG_CAUSE_S before a joint's first
    # flag after the contact its servo measured more than it ever did walking free (2.4-2.6 vs
    # 1.6-1.8 N m on joint3_v, the one flagged, 14-17 s into the push; its RMS over the whole
    # push hardly rises: the wall loads it in the push's strokes, not all the time)
    states = run.joint_states
    for joint, ts in after.items():
        j = states.names.index(joint)
        flag_s = min(t for t in ts if t > contact_s)
        free = (states.t > steady_from_s) & (states.t < contact_s)
        cause = (states.t > flag_s - FLAG_CAUSE_S) & (states.t <= flag_s)
        free_max = np.nanmax(np.abs(states.effort[free, j]))
        cause_max = np.nanmax(np.abs(states.effort[cause, j]))
        assert cause_max > free_max, (joint, flag_s, free_max, cause_max)


def _shell_min_x(msg, length, radius) -> float:
    out = math.inf
    for pose in msg.poses:
        rot = quaternion_matrix(pose.orientation)
        origin = np.array([pose.position.x, pose.position.y, pose.position.z])
        for x in (radius, length - radius):
            out = min(out, (origin + rot[:, 0] * x)[0] - radius)
    return out
