"""plant: the MuJoCo world with the servos, checked against physics worked out by hand.

The plant is deterministic (fixed step, no wall clock), so every test steps it directly.
"""

import math

import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_nodekit.plant_port import COMMAND_FIELDS
from fumsnake_sim.plant import Plant, contacts_array
from fumsnake_sim.scene_file import load_mounts
from fumsnake_sim.servo import ServoElectromechanics
from fumsnake_sim.world import SceneBody, StartPose, World

ROBOT = load_robot_config('fumsnake5.yaml')
EM = ServoElectromechanics.from_config(ROBOT)
G = ROBOT.ground.gravity_m_s2
WEIGHT_N = ROBOT.links.count * ROBOT.links.mass_kg * G
J = {name: i for i, name in enumerate(ROBOT.joint_names)}


def plant(**kw) -> Plant:
    p = Plant(ROBOT, **kw)
    p.step(500)        # settle on the floor, torque off
    return p


def world_forces(p: Plant) -> np.ndarray:
    """(n, 3): the contact force on each link in the world frame."""
    _, rotations = p.link_frames()
    wrenches = p.contact_wrenches()
    return np.einsum('kij,kj->ki', rotations, wrenches[:, :3])


def test_weight_rests_on_the_floor_link_by_link():
    p = plant()
    forces = world_forces(p)
    assert forces[:, 2].sum() == pytest.approx(WEIGHT_N, rel=1e-3)
    # a straight limp body: every link carries about its own weight (the chain is statically
    # indeterminate: the gears' friction and the soft contact share it within a few %), and
    # symmetrically about the middle; nothing pushes sideways
    np.testing.assert_allclose(forces[:, 2], ROBOT.links.mass_kg * G, rtol=5e-2)
    np.testing.assert_allclose(forces[:, 2], forces[::-1, 2], rtol=1e-6)
    np.testing.assert_allclose(forces[:, :2].sum(axis=0), 0.0, atol=1e-6)
    assert np.abs(forces[:, :2]).max() < 1e-3 * WEIGHT_N
    assert np.all(np.abs(p.joint_velocities()) < 1e-3)
    # the shell rests on the floor: link origins at the shell radius
    origins, _ = p.link_frames()
    np.testing.assert_allclose(origins[:, 2], ROBOT.links.radius_m, atol=2e-3)


def test_contact_points_lie_on_the_shell_bottom_and_pack_into_the_port_layout():
    p = plant()
    contacts = p.contacts()
    for items in contacts:
        assert items
        for point, force in items:
            assert point[2] == pytest.approx(-ROBOT.links.radius_m, abs=2e-3)
            assert abs(point[0]) <= ROBOT.links.length_m / 2
            assert force[2] > 0
    counts, packed = contacts_array(contacts)
    assert counts.tolist() == [len(c) for c in contacts]
    np.testing.assert_allclose(packed[:, :, 5].sum(axis=1), p.contact_wrenches()[:, 2])


def enable(p: Plant, **registers):
    p.set_command('torque_enabled', 1.0)
    p.set_command('goal_rad', p.servo_angle())
    for name, value in registers.items():
        p.set_command(name, value)


def run(p: Plant, seconds: float, record=None):
    rows = []
    for _ in range(round(seconds / p.dt_s)):
        p.step(1)
        if record is not None:
            rows.append(record(p))
    return np.array(rows)


def test_step_response_follows_the_moving_speed_and_never_beats_the_no_load_speed():
    """joint4_h turns the head in the ground plane (no gravity load, some floor friction): the
    joint follows the setpoint at Moving Speed (a P controller: it overshoots the ramp's speed
    for a moment at the start, catching up), and nothing drives it faster than the motor's
    no-load speed."""
    i = J['joint4_h']
    for speed in (1.0, 0.0):
        p = plant()
        enable(p)
        speeds = np.full(p.n_servos, 1e-3)
        speeds[i] = speed
        p.set_command('speed_rad_s', speeds)
        goal = p.servo_angle()
        goal[i] += math.radians(25)
        p.set_command('goal_rad', goal)
        rows = run(p, 1.5, lambda p: (p.servo_state().velocity_rad_s[i],
                                      p.servo_state().position_rad[i]))
        velocity = rows[:, 0]
        assert velocity.max() <= EM.no_load_speed_rad_s, speed
        assert rows[-1, 1] == pytest.approx(goal[i], abs=math.radians(1.5))
        if speed:   # the setpoint moves at 1 rad/s: so does the joint, past its start-up
            moving = velocity[(rows[:, 1] > goal[i] - math.radians(20))
                              & (rows[:, 1] < goal[i] - math.radians(5))]
            assert moving.mean() == pytest.approx(1.0, rel=0.05)


def jam(p: Plant, joint: str, goal_offset_rad: float, **registers):
    enable(p, **registers)
    stuck = np.zeros(p.n_servos)
    stuck[J[joint]] = 1.0
    p.set_command('stuck', stuck)
    goal = p.servo_angle()
    goal[J[joint]] += goal_offset_rad
    p.set_command('goal_rad', goal)


@pytest.mark.parametrize('limit', [1.0, 0.4])
def test_a_jammed_servo_saturates_at_the_torque_limit(limit):
    p = plant()
    i = J['joint2_h']
    limits = np.ones(p.n_servos)
    limits[i] = limit
    jam(p, 'joint2_h', math.radians(20), torque_limit=limits)
    angle = p.joint_positions()[i]
    run(p, 1.0)
    assert p.joint_positions()[i] == pytest.approx(angle, abs=1e-3)   # the jam holds
    assert p.servo_state().torque_nm[i] == pytest.approx(limit * EM.stall_torque_nm, rel=1e-6)
    # saturated since the setpoint passed margin + slope (at the no-load speed)
    ramp_s = (33 * math.radians(300 / 1023)) / EM.no_load_speed_rad_s
    assert p.servo_state().saturated_s[i] == pytest.approx(1.0 - ramp_s, abs=0.01)


def test_the_stop_holds_at_30_degrees_and_torque_off_is_a_free_joint():
    p = plant()
    i = J['joint4_h']
    push = np.zeros(p.n_servos)
    push[i] = 3.0                                 # N m forced on the shaft, torque off
    p.set_command('external_torque_nm', push)
    rows = run(p, 1.0, lambda p: (p.joint_positions()[i], p.servo_state().torque_nm[i]))
    assert np.all(rows[:, 1] == 0.0)             # no drive at all
    assert rows[:, 0].max() == pytest.approx(ROBOT.joint_limit_rad, abs=math.radians(1.0))
    assert rows[-1, 0] == pytest.approx(ROBOT.joint_limit_rad, abs=math.radians(0.5))


def test_gear_friction_holds_a_small_load_with_torque_off():
    p = plant()
    i = J['joint4_h']
    push = np.zeros(p.n_servos)
    push[i] = 0.5 * ROBOT.sim.servo.gear_friction_nm
    p.set_command('external_torque_nm', push)
    before = p.joint_positions()[i]
    run(p, 0.5)
    assert p.joint_positions()[i] == pytest.approx(before, abs=1e-3)


def test_heating_follows_the_delivered_torque():
    p = plant()
    jam(p, 'joint3_v', math.radians(20))
    run(p, 30.0)
    i = J['joint3_v']
    rise = EM.steady_rise_k(EM.stall_torque_nm)
    tau_th = ROBOT.servo_model.thermal_time_constant_s
    # at stall torque from ~0.03 s on: the first-order rise after 30 s
    expected = 25.0 + rise * (1 - math.exp(-(30.0 - 0.03) / tau_th))
    assert p.servo_state().temperature_c[i] == pytest.approx(expected, rel=5e-3)
    others = np.delete(p.servo_state().temperature_c, i)
    assert np.all(others < 30.0)


@pytest.mark.parametrize('direction', ['along', 'across'])
@pytest.mark.parametrize('push', [0.8, 1.1])
def test_coulomb_friction_is_anisotropic_along_the_link(direction, push):
    """A horizontal force on every link of a straight body turned 30 deg, applied at the floor
    (so the round shell is not rolled): below mu N nothing slides; above it the body slides
    with the acceleration (F / m - mu g), whatever the direction of the body."""
    mu = ROBOT.sim.friction_along if direction == 'along' else ROBOT.sim.friction_across
    m = ROBOT.links.mass_kg
    yaw = math.radians(30)
    axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    side = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    unit = axis if direction == 'along' else side
    force = push * mu * m * G * unit
    p = plant(world=World((), StartPose(0.0, 0.0, 30.0)))
    enable(p)                                   # the joints held straight by their servos
    start, _ = p.link_frames()
    for body in p._link_body:
        lever = np.array([0.0, 0.0, -p.data.xipos[body][2]])     # CG -> floor
        p.data.xfrc_applied[body, :3] = force
        p.data.xfrc_applied[body, 3:] = np.cross(lever, force)
    seconds = 1.0
    run(p, seconds)
    moved = (p.link_frames()[0] - start).mean(axis=0) @ unit
    expected = 0.5 * max(0.0, push - 1.0) * mu * G * seconds ** 2
    assert moved == pytest.approx(expected, rel=0.05, abs=1e-3)


def test_ir_rays_see_the_floor_and_a_wall_where_the_geometry_puts_them():
    mounts, reach = load_mounts(ROBOT, '')
    wall_y = 0.5
    world = World((SceneBody('wall', 'box', (0.5, wall_y + 0.05, 0.3), size_m=(3.0, 0.1, 0.6)),))
    p = plant(world=world, mounts=mounts, ir_max_range_m=reach)
    ranges = p.ir_ranges()
    names = [f'ir{k}' for k in range(1, 9)]
    left = [names.index('ir1'), names.index('ir5')]     # looking +y (link frame = world here)
    down = [names.index('ir4'), names.index('ir8')]
    up = [names.index('ir2'), names.index('ir6')]
    origins, _ = p.link_frames()
    radius = ROBOT.links.radius_m
    for k in range(p.n_links):
        sensor_y = origins[k][1] + radius
        assert ranges[k, left] == pytest.approx(wall_y - sensor_y, abs=1e-3)
        assert ranges[k, down] == pytest.approx(0.0, abs=2e-3)   # lying on the floor
        assert np.all(np.isinf(ranges[k, up]))                    # nothing above


def test_the_same_commands_give_the_same_world():
    runs = []
    for _ in range(2):
        p = plant()
        enable(p)
        goal = p.servo_angle() + 0.2 * np.sin(np.arange(p.n_servos))
        p.set_command('goal_rad', goal)
        run(p, 0.5)
        runs.append((p.data.qpos.copy(), p.servo_state().torque_nm))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_command_columns_are_the_port_layout():
    p = plant()
    assert p.command.shape == (p.n_servos, len(COMMAND_FIELDS))
    with pytest.raises(KeyError):
        p.set_command('goal_deg', 0.0)


def test_the_compiled_packing_equals_the_contacts_link_by_link():
    """pack_contacts (what the plant process writes) against contacts()/contact_wrenches()
    (numpy), with the port's slots forced to overflow so the merge is exercised too."""
    world = World((SceneBody('wall', 'box', (0.5, 0.2, 0.3), size_m=(3.0, 0.1, 0.6)),))
    p = plant(world=world, initial_joint_rad=np.radians([20, -10, 15, 5, -25, 20, 10, 0]))
    enable(p)
    run(p, 0.3)
    contacts = p.contacts()
    for slots in (8, 1):
        counts = np.zeros(p.n_links)
        packed = np.zeros((p.n_links, slots, 6))
        wrench = np.zeros((p.n_links, 6))
        p.pack_contacts(counts, packed, wrench)
        np.testing.assert_allclose(wrench, p.contact_wrenches(contacts), atol=1e-9)
        for k, items in enumerate(contacts):
            assert counts[k] == min(len(items), slots)
            np.testing.assert_allclose(packed[k, :, 3:].sum(axis=0),
                                       np.sum([f for _, f in items], axis=0), atol=1e-9)
            if len(items) <= slots:
                for j, (point, force) in enumerate(items):
                    np.testing.assert_allclose(packed[k, j], np.concatenate([point, force]),
                                               atol=1e-9)


def test_the_compiled_packing_is_one_version_whatever_the_contact_count():
    """Resting (many contacts) and lifted clear of the floor (none): one compiled version of
    the packing, so no compiling happens mid-run the first time the count changes kind."""
    import mujoco

    from fumsnake_sim.plant import _pack_contacts

    p = plant()
    counts, wrench = np.zeros(p.n_links), np.zeros((p.n_links, 6))
    packed = np.zeros((p.n_links, 8, 6))
    assert p.data.ncon > 1
    p.pack_contacts(counts, packed, wrench)
    assert counts.sum() == p.data.ncon
    base = p.model.jnt_qposadr[p.model.joint('base').id]
    p.data.qpos[base + 2] += 0.5            # link1's free joint: the whole body 0.5 m up
    mujoco.mj_forward(p.model, p.data)
    assert p.data.ncon == 0
    p.pack_contacts(counts, packed, wrench)
    assert counts.sum() == 0 and not wrench.any()
    assert len(_pack_contacts.signatures) == 1, _pack_contacts.signatures


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_compiled_ir_rays_equal_mujocos_own(seed):
    """ir_ranges (compiled ray-box, ray-cylinder and floor intersections) against mj_ray beam
    by beam, on a bent body among seeded random boxes and posts (kept clear of the body: a
    sensor inside an obstacle cannot happen)."""
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(0, 2 * math.pi)
    centres = np.array([[(k + 0.5) * 0.2 * math.cos(yaw), (k + 0.5) * 0.2 * math.sin(yaw)]
                        for k in range(ROBOT.links.count)])
    bodies = []
    while len(bodies) < 16:
        i = len(bodies)
        centre = rng.uniform(-0.9, 0.9, 2) + centres[2]
        if i % 2:
            h, radius = rng.uniform(0.1, 0.6), rng.uniform(0.03, 0.2)
            body = SceneBody(f'post{i}', 'cylinder', (*centre, h / 2), radius_m=radius,
                             height_m=h, yaw_deg=rng.uniform(0, 90))
        else:
            size = tuple(rng.uniform(0.05, 0.6, 3))
            radius = 0.5 * math.hypot(size[0], size[1])
            body = SceneBody(f'box{i}', 'box', (*centre, size[2] / 2), size_m=size,
                             yaw_deg=rng.uniform(0, 90))
        if np.min(np.linalg.norm(centres - centre, axis=1)) > radius + 0.25:
            bodies.append(body)
    mounts, reach = load_mounts(ROBOT, '')
    joints = rng.uniform(-0.3, 0.3, len(ROBOT.joint_names))
    p = Plant(ROBOT, world=World(tuple(bodies), StartPose(0.0, 0.0, math.degrees(yaw))),
              mounts=mounts, ir_max_range_m=reach, initial_joint_rad=joints)
    p.step(50)
    fast, reference = p.ir_ranges(), p.ir_ranges_mujoco()
    assert np.array_equal(np.isinf(fast), np.isinf(reference))
    finite = np.isfinite(reference)
    # more than the floor: the downward rangers (ir4, ir8) of every link see the floor
    assert finite.sum() > 2 * ROBOT.links.count + 5
    np.testing.assert_allclose(fast[finite], reference[finite], atol=1e-9)
