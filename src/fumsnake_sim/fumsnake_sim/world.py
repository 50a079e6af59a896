"""The plant's world as MJCF: the robot of the robot config on a floor, with the scene's bodies.

Pure text (no mujoco import), built from one description:

- **links** (robot config ``links``): ``link1`` (tail) carries a free joint; link ``k`` lies along
  its body's x axis from the body origin (the joint at its tail end) to ``x = length_m``, as in
  the dynamics model (docs/dynamics.md, Sect. 1). Mass at the centre, solid-cylinder inertia of
  ``radius_m``; the shell is a capsule of ``radius_m`` spanning the link (its caps end at the
  joints).
- **universal joints**: link ``k+1`` hangs at ``x = length_m`` of link ``k`` on two hinges in DH
  order, ``joint<k>_h`` about z (bends in the ground plane; positive bends the head left) then
  ``joint<k>_v`` about the rotated y (positive lowers the head), each with the ``±joint_limit``
  stop, the servo's rotor inertia (armature) and its gears' friction (``sim.servo``). Each has a
  motor actuator (the plant computes the servo's torque, :mod:`fumsnake_sim.servo`) and an
  equality constraint that locks it when the servo is jammed (``stuck_ids``), off by default.
- **contact**: MuJoCo's own soft Coulomb contact. Shell on floor: an explicit capsule-plane pair
  per link whose friction is ``friction_along`` / ``friction_across`` (capsule-plane contacts
  have their first tangent along the capsule axis, so the anisotropy follows each link); shell
  on a scene body: ``obstacle_friction``. No self-collision (the ±30° joints keep the links apart).
- **sensors**: a site per IR ranger and load cell (``link_sensors.yaml``: positions from the
  link's centre) and the head camera at the head's front end, looking along +x.
- **scene bodies** (the scene file's ``world:`` section, :func:`parse_world`): boxes and
  cylinders, fixed or free (with a mass), that the shell touches and the IR rays see.

Geom groups: 0 = the scene's bodies, 1 = the robot's shell, 2 = the floor; the IR rays see the
floor and the scene's bodies, never the shell.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any

from fumsnake_description.config_reader import ConfigReader
from fumsnake_description.robot_config import RobotConfig
from fumsnake_sensors.mock.scripted_scene import MOCK_SECTIONS, PLANT_SECTION
from fumsnake_sim.errors import SimConfigError

#: Geom groups: the scene's bodies, the robot's shell, the floor (the IR rays see bodies and
#: floor, never the shell; the plant intersects the floor plane itself).
WORLD_GROUP, ROBOT_GROUP, FLOOR_GROUP = 0, 1, 2
#: contype / conaffinity bits: robot shells touch scene bodies, the floor only through pairs.
_ROBOT_BITS, _BODY_BITS = (1, 2), (2, 1)


@dataclass(frozen=True)
class SceneBody:
    """A body of the scene: a box (``size_m`` = full extents) or an upright cylinder."""

    name: str
    shape: str                              # 'box' | 'cylinder'
    position_m: tuple[float, float, float]  # centre, world frame
    yaw_deg: float = 0.0
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float = 0.0
    height_m: float = 0.0
    mass_kg: float = 0.0                    # 0 = fixed in the world


@dataclass(frozen=True)
class StartPose:
    """Where the tail link lies at the start (the body straight, along the yaw)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class World:
    """The scene file's ``world:`` section."""

    bodies: tuple[SceneBody, ...] = ()
    start: StartPose = field(default_factory=StartPose)


def parse_world(data: Any, *, source: str = '<memory>') -> World:
    """The ``scene.world`` section of a scene file (None or absent: an empty floor).

    Format::

        scene:
          world:
            start: {x_m: 0.0, y_m: 0.0, yaw_deg: 0.0}
            bodies:
              - {name: wall, shape: box, size_m: [0.1, 2.0, 0.3], position_m: [1.0, 0.0, 0.15]}
              - {name: post, shape: cylinder, radius_m: 0.05, height_m: 0.4,
                 position_m: [0.5, 0.6, 0.2], mass_kg: 0.0}

    The rest of ``scene:`` is the mock link boards'
    (:mod:`fumsnake_sensors.mock.scripted_scene`); a key that neither reads, here or in
    ``world:``, is an error.

    Raises:
        SimConfigError: naming the key and the reason.
    """
    if data is None:
        return World()
    top = ConfigReader(data, '', source, error=SimConfigError)
    root = top.child('scene', optional=True)
    top.done()
    root.ignore(*MOCK_SECTIONS)   # the mock link boards' (fumsnake_sensors.mock.scripted_scene)
    world = root.child(PLANT_SECTION, optional=True)
    root.done()
    start_reader = world.child('start', optional=True)
    start = StartPose(*(start_reader.float(name, default=0.0)
                        for name in ('x_m', 'y_m', 'yaw_deg')))
    start_reader.done()
    bodies: list[SceneBody] = []
    for entry in world.list('bodies', optional=True):
        name = entry.str('name')
        if not name.isidentifier() or name in {b.name for b in bodies}:
            entry.fail(f'must be a unique identifier, got {name!r}', entry.path('name'))
        shape = entry.choice('shape', ('box', 'cylinder'))
        common = {'name': name, 'shape': shape, 'position_m': entry.vector('position_m', 3),
                  'yaw_deg': entry.float('yaw_deg', default=0.0),
                  'mass_kg': entry.float('mass_kg', low=0.0, default=0.0)}   # 0 = fixed
        if shape == 'box':
            body = SceneBody(**common, size_m=entry.vector('size_m', 3, positive=True))
        else:
            body = SceneBody(**common, radius_m=entry.float('radius_m', positive=True),
                             height_m=entry.float('height_m', positive=True))
        entry.done()
        bodies.append(body)
    world.done()
    return World(tuple(bodies), start)


@dataclass(frozen=True)
class SensorMounts:
    """Where the link boards' sensors sit, from each link's centre (link frame, m)."""

    ir: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = ()
    cells: tuple[tuple[float, float, float], ...] = ()


def _f(values) -> str:
    return ' '.join(f'{float(v):.9g}' for v in values)


def mjcf(robot: RobotConfig, world: World | None = None,
         mounts: SensorMounts | None = None) -> str:
    """The MJCF text of the plant (see the module docstring)."""
    world = world or World()
    mounts = mounts or SensorMounts()
    if robot.sim is None:
        raise SimConfigError('no `sim:` section, so no plant', source=robot.source or robot.name,
                             key='robot.sim')
    sim, links = robot.sim, robot.links
    length, radius, mass = links.length_m, links.radius_m, links.mass_kg
    axial = 0.5 * mass * radius * radius
    transverse = mass * (3.0 * radius * radius + length * length) / 12.0
    limit_deg = math.degrees(robot.joint_limit_rad)
    gravity = robot.ground.gravity_m_s2
    solref = f'{sim.contact_timeconst_s:.9g} {sim.contact_dampratio:.9g}'
    # the joints' metal stops, a jammed gear train and the gears' friction: as stiff as the
    # step resolves (MuJoCo needs a time constant of at least two steps)
    stiff = f'{2.0 * sim.timestep_s:.9g} 1'
    yaw = math.radians(world.start.yaw_deg)
    start_quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    lines = [
        f'<mujoco model="{robot.name}_plant">',
        '  <compiler angle="degree" autolimits="true"/>',
        f'  <option timestep="{sim.timestep_s:.9g}" gravity="0 0 {-gravity:.9g}" '
        'integrator="implicitfast" cone="elliptic"/>',
        '  <visual><global offwidth="640" offheight="480"/></visual>',
        '  <default>',
        f'    <geom solref="{solref}" friction="{sim.obstacle_friction:.9g} 0.005 0.0001"/>',
        '  </default>',
        '  <worldbody>',
        '    <light pos="0 0 3" dir="0 0 -1" directional="true"/>',
        f'    <geom name="floor" type="plane" size="0 0 0.05" group="{FLOOR_GROUP}" '
        'contype="0" conaffinity="2" rgba="0.6 0.6 0.55 1"/>',
    ]
    for body in world.bodies:
        lines += _scene_body(body)
    indent = '    '
    for k in range(1, links.count + 1):
        if k == 1:
            start = (world.start.x_m, world.start.y_m, radius)
            lines.append(f'{indent}<body name="link1" pos="{_f(start)}" '
                         f'quat="{_f(start_quat)}">')
            lines.append(f'{indent}  <freejoint name="base"/>')
        else:
            lines.append(f'{indent}<body name="link{k}" pos="{length:.9g} 0 0">')
            for axis_name, axis in (('h', '0 0 1'), ('v', '0 1 0')):
                lines.append(
                    f'{indent}  <joint name="joint{k - 1}_{axis_name}" type="hinge" '
                    f'axis="{axis}" range="{-limit_deg:.9g} {limit_deg:.9g}" '
                    f'armature="{sim.servo.armature_kg_m2:.9g}" '
                    f'frictionloss="{sim.servo.gear_friction_nm:.9g}" '
                    f'solreflimit="{stiff}" solreffriction="{stiff}"/>')
        lines.append(f'{indent}  <inertial pos="{length / 2:.9g} 0 0" mass="{mass:.9g}" '
                     f'diaginertia="{_f((axial, transverse, transverse))}"/>')
        lines.append(f'{indent}  <geom name="shell{k}" type="capsule" '
                     f'fromto="{_f((radius, 0, 0, length - radius, 0, 0))}" '
                     f'size="{radius:.9g}" group="{ROBOT_GROUP}" contype="{_ROBOT_BITS[0]}" '
                     f'conaffinity="{_ROBOT_BITS[1]}" rgba="0.2 0.4 0.8 1"/>')
        centre = length / 2
        for j, (position, _) in enumerate(mounts.ir, start=1):
            p = (centre + position[0], position[1], position[2])
            lines.append(f'{indent}  <site name="link{k}_ir{j}" pos="{_f(p)}" size="0.005"/>')
        for j, position in enumerate(mounts.cells, start=1):
            p = (centre + position[0], position[1], position[2])
            lines.append(f'{indent}  <site name="link{k}_cell{j}" pos="{_f(p)}" size="0.004"/>')
        if k == links.count:
            # looking along +x (MuJoCo cameras look along their -z): x -> -z, z -> y
            lines.append(f'{indent}  <camera name="head_camera" pos="{length:.9g} 0 0" '
                         'xyaxes="0 -1 0 0 0 1" fovy="47"/>')
        indent += '  '
    for _ in range(links.count):
        indent = indent[:-2]
        lines.append(f'{indent}</body>')
    lines.append('  </worldbody>')
    lines.append('  <contact>')
    for k in range(1, links.count + 1):
        lines.append(f'    <pair name="floor{k}" geom1="shell{k}" geom2="floor" condim="3" '
                     f'friction="{sim.friction_along:.9g} {sim.friction_across:.9g} 0.005 '
                     f'0.0001 0.0001" solref="{solref}"/>')
    lines.append('  </contact>')
    lines.append('  <equality>')
    for name in robot.joint_names:
        lines.append(f'    <joint name="lock_{name}" joint1="{name}" active="false" '
                     f'solref="{stiff}"/>')
    lines.append('  </equality>')
    lines.append('  <actuator>')
    for name in robot.joint_names:
        lines.append(f'    <motor name="servo_{name}" joint="{name}"/>')
    lines.append('  </actuator>')
    lines.append('</mujoco>')
    return '\n'.join(lines) + '\n'


def _scene_body(body: SceneBody) -> list[str]:
    yaw = math.radians(body.yaw_deg)
    quat = _f((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))
    if body.shape == 'box':
        geom = f'type="box" size="{_f(s / 2 for s in body.size_m)}"'
    else:
        geom = f'type="cylinder" size="{body.radius_m:.9g} {body.height_m / 2:.9g}"'
    lines = [f'    <body name="{body.name}" pos="{_f(body.position_m)}" quat="{quat}">']
    if body.mass_kg > 0:
        lines.append(f'      <freejoint name="{body.name}_free"/>')
    mass = f' mass="{body.mass_kg:.9g}"' if body.mass_kg > 0 else ''
    lines.append(f'      <geom name="{body.name}" {geom}{mass} group="{WORLD_GROUP}" '
                 f'contype="{_BODY_BITS[0]}" conaffinity="{_BODY_BITS[1]}" '
                 'rgba="0.7 0.4 0.3 1"/>')
    lines.append('    </body>')
    return lines
