"""The robot's URDF, generated from the robot config (one source of truth): pure text, no rclpy.

Frames (REP-103: x forward, y left, z up; REP-105 names as rviz and Foxglove expect):

- ``link<k>`` (1 = tail .. n = head), the root ``link1``: the body frame of link ``k``, origin at
  the link's centre (its CG, where the link boards' sensors and contact wrench are given:
  ``link_sensors.yaml``), x along the link towards the head, z up when the robot lies flat.
  Carries the link's inertial (mass at the centre, solid-cylinder inertia of ``radius_m``, as
  the dynamics model), and its shell as a capsule (cylinder plus two end spheres; URDF has no
  capsule) for visual and collision.
- ``link<k>_dh``: the dynamics model's DH frame of link ``k`` (fumsnake_dynamics
  ``model/robot.py``: origin at the link's tail-end joint, x along the link, y *down* and z left
  at the zero pose, Craig's modified DH).
  ``link<k>`` = ``link<k>_dh`` · Trans_x(L/2) · Rot_x(+90°).
- universal joint ``i`` (``i = 1 .. n-1``) as two revolute joints in DH order: ``joint<i>_h``
  (parent ``link<i>``, at its head end, about z: bends in the ground plane, positive = head left)
  into the cross ``ujoint<i>`` (the paper's frame of joint<i>_h, REP-103 oriented), then
  ``joint<i>_v`` (about the cross's y axis: positive lowers the head; expressed as the z axis of
  the DH frame ``link<i+1>_dh``, its child). Both with the ``±joint_limit`` stops and the servo
  model's torque (stall torque at the supply voltage) and no-load speed as effort and velocity
  limits. The cross has no mass (the model's joints are massless).
- fixed sensor frames ``link<k>_ir<j>`` and ``link<k>_cell<j>`` (``link_sensors.yaml``: x along
  the beam / the measured force), ``head_camera`` (at the head's front end, x forward) and
  ``head_camera_optical`` (REP-103 optical: z forward, x right, y down).

This module never imports rclpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import sys
from xml.sax.saxutils import quoteattr

import numpy as np

from fumsnake_description.config_reader import ConfigReader
from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import (
    RobotConfig,
    load_robot_config,
    read_yaml,
    resolve_config_path,
)

DEFAULT_LINK_SENSORS = 'link_sensors.yaml'
HEAD_CAMERA_FRAME = 'head_camera'
HEAD_CAMERA_OPTICAL_FRAME = 'head_camera_optical'
_HALF_PI = math.pi / 2.0
#: MuJoCo compiler options for the URDF (MuJoCo reads URDF; see :func:`urdf`).
MUJOCO_COMPILER = ('fusestatic="false" discardvisual="false" boundmass="1e-9" '
                   'boundinertia="1e-15"')


@dataclass(frozen=True)
class SensorMount:
    """A link board's sensor: where it sits in the link frame (m) and which way it looks."""

    name: str                               # 'ir1' .. 'ir8', 'cell1' .. 'cell8'
    position_m: tuple[float, float, float]
    direction: tuple[float, float, float]   # unit vector: the frame's x axis


def read_sensor_mounts(path: str | Path | None = None) -> tuple[SensorMount, ...]:
    """The IR rangers' and load cells' mounts of ``link_sensors.yaml`` (same on every link).

    Only the geometry is read here (fumsnake_sensors.calibration validates the whole file; the
    tests check the two agree).

    Raises:
        ConfigError: the file is missing, or a mount lacks a name, position or direction.
    """
    resolved = resolve_config_path(path or DEFAULT_LINK_SENSORS)
    top = ConfigReader(read_yaml(resolved), '', str(resolved))
    section = top.child('link_sensors')
    top.done()
    return read_mounts(section, 'ir_sensors') + read_mounts(section, 'cells')


def read_mounts(section: ConfigReader, name: str, *,
                count: int | None = None) -> tuple[SensorMount, ...]:
    """The list of mounts under ``name`` (``count`` of them if given): each a unique
    identifier ``name``, a ``position_m`` and a non-zero ``direction`` (normalised here)."""
    mounts = []
    for entry in section.list(name, length=count):
        label = entry.str('name')
        if not label.isidentifier():
            entry.fail(f'must be an identifier, got {label!r}', entry.path('name'))
        position = entry.vector('position_m', 3)
        direction = np.array(entry.vector('direction', 3))
        norm = float(np.linalg.norm(direction))
        if norm < 1e-9:
            entry.fail('must not be the zero vector', entry.path('direction'))
        entry.done()
        mounts.append(SensorMount(label, position, tuple(float(v) for v in direction / norm)))
    if len({m.name for m in mounts}) != len(mounts):
        section.fail('sensor names must be unique', section.path(name))
    return tuple(mounts)


def rotation_x_to(direction: Sequence[float]) -> np.ndarray:
    """Rotation whose x axis is ``direction``, z as close to the parent's z as possible (a
    sensor looking straight up or down: y = the parent's y), as fumsnake_sensors' frames."""
    x = np.asarray(direction, dtype=float)
    x = x / np.linalg.norm(x)
    y = np.cross([0.0, 0.0, 1.0], x)
    if np.linalg.norm(y) < 1e-9:
        y = np.array([0.0, 1.0, 0.0])
    y = y / np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def rpy_of(rot: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw of a rotation (``R = Rz(yaw) Ry(pitch) Rx(roll)``)."""
    r = np.asarray(rot, dtype=float)
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if math.hypot(r[0, 0], r[1, 0]) > 1e-12:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:   # gimbal lock: put it all into roll
        roll = math.atan2(-r[1, 2], r[1, 1])
        yaw = 0.0
    return tuple(_clean(v) for v in (roll, pitch, yaw))


def _clean(value: float) -> float:
    """Exact 0 and +-pi/2, +-pi where rounding left a last-bit residue."""
    for exact in (0.0, _HALF_PI, -_HALF_PI, math.pi, -math.pi):
        if abs(value - exact) < 1e-15:
            return exact
    return value


def _num(value: float) -> str:
    value = float(value)
    return '0' if value == 0.0 else repr(value)   # repr: shortest exact round trip


def _vec(values) -> str:
    return ' '.join(_num(v) for v in values)


def _origin(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>'


def _fixed(name: str, parent: str, child: str, xyz, rpy=(0.0, 0.0, 0.0)) -> list[str]:
    return [f'  <joint name={quoteattr(name)} type="fixed">',
            f'    <parent link="{parent}"/>', f'    <child link="{child}"/>',
            f'    {_origin(xyz, rpy)}', '  </joint>']


def _shell(tag: str, length: float, radius: float) -> list[str]:
    """Capsule along x centred on the origin: a cylinder between the end spheres' centres."""
    half = length / 2.0 - radius
    out = []
    if half > 0.0:
        out += [f'    <{tag}>', f'      {_origin(rpy=(0.0, _HALF_PI, 0.0))}',
                f'      <geometry><cylinder radius="{_num(radius)}" length="{_num(2 * half)}"/>'
                '</geometry>']
        if tag == 'visual':
            out.append('      <material name="shell"/>')
        out.append(f'    </{tag}>')
    for x in (-half, half):
        out += [f'    <{tag}>', f'      {_origin((x, 0.0, 0.0))}',
                f'      <geometry><sphere radius="{_num(radius)}"/></geometry>']
        if tag == 'visual':
            out.append('      <material name="shell"/>')
        out.append(f'    </{tag}>')
    return out


def urdf(robot: RobotConfig, mounts: Sequence[SensorMount] = ()) -> str:
    """The URDF text of ``robot`` with the sensor frames of ``mounts`` on every link."""
    links = robot.links
    length, radius, mass = links.length_m, links.radius_m, links.mass_kg
    half = length / 2.0
    axial = 0.5 * mass * radius * radius
    transverse = mass * (3.0 * radius * radius + length * length) / 12.0
    limit = robot.joint_limit_rad
    effort = robot.servo_model.available_stall_torque_nm
    velocity = robot.servo_model.no_load_speed_rad_s
    names = robot.link_names
    source = Path(robot.source).name if robot.source else robot.name
    out = ['<?xml version="1.0"?>',
           f'<!-- Generated by fumsnake_description.urdf from {source}: do not edit; '
           'regenerate with `ros2 run fumsnake_description urdf`. -->',
           f'<robot name={quoteattr(robot.name)}>',
           '  <material name="shell"><color rgba="0.2 0.4 0.8 1"/></material>',
           '  <material name="cross"><color rgba="0.6 0.6 0.6 1"/></material>',
           # MuJoCo's URDF extension (other parsers ignore it): keep every frame as a body,
           # and give the massless crosses a token mass (MuJoCo rejects massless moving bodies)
           f'  <mujoco><compiler {MUJOCO_COMPILER}/></mujoco>']
    for k, name in enumerate(names, start=1):
        out += [f'  <link name="{name}">', '    <inertial>', f'      {_origin()}',
                f'      <mass value="{_num(mass)}"/>',
                f'      <inertia ixx="{_num(axial)}" ixy="0" ixz="0" iyy="{_num(transverse)}" '
                f'iyz="0" izz="{_num(transverse)}"/>', '    </inertial>']
        out += _shell('visual', length, radius)
        out += _shell('collision', length, radius)
        out += ['  </link>', f'  <link name="{name}_dh"/>']
        # link<k> = link<k>_dh Trans_x(L/2) Rot_x(+90): for link1 (the root) its DH frame is
        # the child, for the others the parent (the frame joint<k-1>_v moves)
        if k == 1:
            out += _fixed(f'{name}_dh_joint', name, f'{name}_dh', (-half, 0.0, 0.0),
                          (-_HALF_PI, 0.0, 0.0))
        else:
            out += _fixed(f'{name}_joint', f'{name}_dh', name, (half, 0.0, 0.0),
                          (_HALF_PI, 0.0, 0.0))
        for mount in mounts:
            frame = f'{name}_{mount.name}'
            out += [f'  <link name="{frame}"/>']
            out += _fixed(f'{frame}_joint', name, frame, mount.position_m,
                          rpy_of(rotation_x_to(mount.direction)))
    limits = (f'<limit lower="{_num(-limit)}" upper="{_num(limit)}" effort="{_num(effort)}" '
              f'velocity="{_num(velocity)}"/>')
    for i in range(1, links.count):
        cross = f'ujoint{i}'
        out += [f'  <link name="{cross}">', '    <visual>',
                f'      <geometry><sphere radius="{_num(0.25 * radius)}"/></geometry>',
                '      <material name="cross"/>', '    </visual>', '  </link>',
                f'  <joint name="joint{i}_h" type="revolute">',
                f'    <parent link="link{i}"/>', f'    <child link="{cross}"/>',
                f'    {_origin((half, 0.0, 0.0))}', '    <axis xyz="0 0 1"/>',
                f'    {limits}', '  </joint>',
                f'  <joint name="joint{i}_v" type="revolute">',
                f'    <parent link="{cross}"/>', f'    <child link="link{i + 1}_dh"/>',
                f'    {_origin(rpy=(-_HALF_PI, 0.0, 0.0))}', '    <axis xyz="0 0 1"/>',
                f'    {limits}', '  </joint>']
    head = names[-1]
    out += [f'  <link name="{HEAD_CAMERA_FRAME}"/>',
            *_fixed(f'{HEAD_CAMERA_FRAME}_joint', head, HEAD_CAMERA_FRAME, (half, 0.0, 0.0)),
            f'  <link name="{HEAD_CAMERA_OPTICAL_FRAME}"/>',
            *_fixed(f'{HEAD_CAMERA_OPTICAL_FRAME}_joint', HEAD_CAMERA_FRAME,
                    HEAD_CAMERA_OPTICAL_FRAME, (0.0, 0.0, 0.0), (-_HALF_PI, 0.0, -_HALF_PI)),
            '</robot>']
    return '\n'.join(out) + '\n'


def robot_urdf(robot_config: str | Path | None = None,
               link_sensors: str | Path | None = None) -> str:
    """The URDF of a robot file (None: the default robot) with ``link_sensors.yaml``'s frames."""
    return urdf(load_robot_config(robot_config), read_sensor_mounts(link_sensors))


def main(argv=None) -> int:
    """``ros2 run fumsnake_description urdf [ROBOT.yaml] [--link-sensors FILE]``: print it."""
    import argparse
    parser = argparse.ArgumentParser(description='Print the URDF of a robot file.')
    parser.add_argument('robot_config', nargs='?', default=None,
                        help='robot config file or installed name (default: the default robot)')
    parser.add_argument('--link-sensors', default=None,
                        help=f'link sensors file (default: {DEFAULT_LINK_SENSORS})')
    parser.add_argument('-o', '--output', default=None, help='write to this file, not stdout')
    args = parser.parse_args(argv)
    try:
        text = robot_urdf(args.robot_config, args.link_sensors)
    except ConfigError as exc:
        print(f'urdf: {exc}', file=sys.stderr)
        return 1
    if args.output:
        Path(args.output).write_text(text, encoding='utf-8')
    else:
        sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
