"""The plant driven offline (:mod:`fumsnake_sim.offline`), recorded as the stack's bag would be.

A rosbag2 (MCAP) with the topics a run of the simulated robot records, so the analysis tools
(``analyze``, ``identify``) read it as they read a live run, without ROS running:

==================================  =========  ==================================================
topic                               rate       content
==================================  =========  ==================================================
/fumsnake/joint_commands            100 Hz     the source's q, q', q'' (one trajectory point)
/joint_states                       100 Hz     measured angle and speed; effort = the servo's
                                               torque rounded to Present Load counts
                                               (full scale = the available stall torque / 1023)
/fumsnake/<link>/contact_wrench     50 Hz      the link's contact wrench (link frame, about its
                                               centre) with load-cell noise and a gain error
/fumsnake/plant/<link>/contact_wrench 50 Hz    the same, exact (ground truth)
/fumsnake/plant/joint_states        50 Hz      true angle, speed, delivered torque
/fumsnake/plant/odometry            50 Hz      link1's pose in the world
/diagnostics                        1 Hz       per servo (driver_node's names): temperature;
                                               ERROR once above the Temperature Limit (the
                                               RX-64's overheating alarm)
==================================  =========  ==================================================

Message stamps and log times are the plant's clock (``t0_ns`` + simulated time).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fumsnake_description import topics
from fumsnake_driver.rx64 import LOAD_FULL_SCALE
from fumsnake_runs.bag_writer import BagWriter, TopicInfo
from fumsnake_sim import offline
from fumsnake_sim.plant import Plant

#: The RX-64's Temperature Limit register default (its overheating alarm), deg C.
TEMPERATURE_LIMIT_C = 80.0
DEFAULT_T0_NS = 1_700_000_000 * 1_000_000_000
_DRIVER_LAW = offline.DriverLaw()


@dataclass(frozen=True)
class LoadCellNoise:
    """Noise of a link's measured contact force, N: per axis (``sigma_n``: two cells of
    0.01 N/count with 2 counts of noise each, ~0.03 N) and a per-link gain error drawn once
    (relative standard deviation ``gain_scatter``, the calibration's)."""

    sigma_n: float = 0.03
    gain_scatter: float = 0.025


class _Types:
    """``types.std_msgs__msg__Header`` for rosbags' ``types['std_msgs/msg/Header']``."""

    def __init__(self, types: dict):
        self._types = types

    def __getattr__(self, name: str):
        return self._types[name.replace('__', '/')]


def _stamp(msgs, t_ns):
    return msgs.builtin_interfaces__msg__Time(sec=t_ns // 1_000_000_000,
                                              nanosec=t_ns % 1_000_000_000)


def record(plant: Plant, source: offline.Source, duration_s: float, bag: Path, *,
           settle_s: float = 2.0, command_period_s: float = 0.01, truth_every: int = 2,
           seed: int = 0, noise: LoadCellNoise | None = None,
           law: offline.DriverLaw = _DRIVER_LAW, t0_ns: int = DEFAULT_T0_NS) -> dict:
    """Drive ``plant`` with ``source`` (as :func:`offline.run`) and write the bag ``bag``.

    Returns a summary: the samples of temperature (``t``, ``temperature_c``, (K, J)) and the
    plant's delivered torque, for studies that need them beside the bag.
    """
    from rosbags.typesys import Stores, get_typestore

    noise = noise or LoadCellNoise()
    store = get_typestore(Stores.ROS2_JAZZY)
    msgs = _Types(store.types)
    rng = np.random.default_rng(seed)
    robot = plant.robot
    joints = list(plant.joint_names)
    links = list(robot.link_names)
    full_scale = robot.servo_model.available_stall_torque_nm
    gain = 1.0 + noise.gain_scatter * rng.standard_normal(len(links))
    writer = BagWriter(Path(bag), fsync=False)
    channels = {}

    def channel(topic, msgtype):
        if topic not in channels:
            text, _ = store.generate_msgdef(msgtype, ros_version=2)
            channels[topic] = (writer.add_topic(TopicInfo(topic, msgtype,
                                                          store.hash_rihs01(msgtype)), text),
                               msgtype)
        return channels[topic]

    def write(topic, msgtype, msg, t_ns):
        cid, kind = channel(topic, msgtype)
        writer.write(cid, t_ns, bytes(store.serialize_cdr(msg, kind)))

    Header, JointState = msgs.std_msgs__msg__Header, msgs.sensor_msgs__msg__JointState
    Vector3 = msgs.geometry_msgs__msg__Vector3

    def header(t_ns, frame=''):
        return Header(stamp=_stamp(msgs, t_ns), frame_id=frame)

    steps = max(1, round(command_period_s / plant.dt_s))
    offline.start(plant, source(0.0).q, settle_s=settle_s, law=law)
    n = round(duration_s / command_period_s)
    diag_every = max(1, round(1.0 / command_period_s))
    times, temperatures, torques = [], [], []
    for k in range(n + 1):
        t = k * command_period_s
        t_ns = t0_ns + round(t * 1e9)
        sample = source(t)
        q = np.asarray(sample.q, dtype=float)
        qd = np.asarray(sample.qd, dtype=float)
        qdd = np.asarray(getattr(sample, 'qdd', np.zeros_like(q)), dtype=float)
        offline.command(plant, q, qd, law=law)
        point = msgs.trajectory_msgs__msg__JointTrajectoryPoint(
            positions=q, velocities=qd, accelerations=qdd, effort=np.zeros(0),
            time_from_start=msgs.builtin_interfaces__msg__Duration(sec=0, nanosec=0))
        write(topics.JOINT_COMMANDS, 'trajectory_msgs/msg/JointTrajectory',
              msgs.trajectory_msgs__msg__JointTrajectory(header=header(t_ns), joint_names=joints,
                                                         points=[point]), t_ns)
        torque = plant.joint_torques()
        counts = np.clip(np.round(torque / full_scale * LOAD_FULL_SCALE), -LOAD_FULL_SCALE,
                         LOAD_FULL_SCALE)
        position, velocity = plant.joint_positions(), plant.joint_velocities()
        write(topics.JOINT_STATES, 'sensor_msgs/msg/JointState',
              JointState(header=header(t_ns), name=joints, position=position,
                         velocity=velocity, effort=counts * full_scale / LOAD_FULL_SCALE), t_ns)
        times.append(t)
        temperatures.append(plant.servos.temperature_c.copy())
        torques.append(torque)
        if k % truth_every == 0:
            wrenches = plant.contact_wrenches()
            for i, link in enumerate(links):
                exact = wrenches[i]
                measured = exact[:3] * gain[i] + rng.normal(0.0, noise.sigma_n, 3)
                for topic, f in ((topics.contact_wrench(link), measured),
                                 (topics.contact_wrench(link, topics.PLANT_PREFIX), exact[:3])):
                    write(topic, 'geometry_msgs/msg/WrenchStamped',
                          msgs.geometry_msgs__msg__WrenchStamped(
                              header=header(t_ns, link),
                              wrench=msgs.geometry_msgs__msg__Wrench(
                                  force=Vector3(x=f[0], y=f[1], z=f[2]),
                                  torque=Vector3(x=exact[3], y=exact[4], z=exact[5]))), t_ns)
            write(topics.PLANT_JOINT_STATES, 'sensor_msgs/msg/JointState',
                  JointState(header=header(t_ns, 'world'), name=joints, position=position,
                             velocity=velocity, effort=torque), t_ns)
            write(topics.PLANT_ODOMETRY, 'nav_msgs/msg/Odometry',
                  _odometry(msgs, plant, header(t_ns, 'world')), t_ns)
        if k % diag_every == 0:
            write(topics.DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray',
                  _diagnostics(msgs, robot, plant, header(t_ns)), t_ns)
        if k < n:
            plant.step(steps)
    writer.close()
    return {'t': np.array(times), 'temperature_c': np.array(temperatures),
            'torque_nm': np.array(torques)}


def _odometry(msgs, plant: Plant, header):
    origins, rotations = plant.link_frames()
    quat = _quaternion(rotations[0])
    twist = plant.link_twists()[0]
    cov = np.zeros(36)
    vec = msgs.geometry_msgs__msg__Vector3
    return msgs.nav_msgs__msg__Odometry(
        header=header, child_frame_id='link1',
        pose=msgs.geometry_msgs__msg__PoseWithCovariance(
            pose=msgs.geometry_msgs__msg__Pose(
                position=msgs.geometry_msgs__msg__Point(x=origins[0, 0], y=origins[0, 1],
                                                        z=origins[0, 2]),
                orientation=msgs.geometry_msgs__msg__Quaternion(x=quat[0], y=quat[1],
                                                                z=quat[2], w=quat[3])),
            covariance=cov),
        twist=msgs.geometry_msgs__msg__TwistWithCovariance(
            twist=msgs.geometry_msgs__msg__Twist(linear=vec(x=twist[0], y=twist[1], z=twist[2]),
                                                 angular=vec(x=twist[3], y=twist[4],
                                                             z=twist[5])),
            covariance=cov))


def _quaternion(m: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix."""
    w = np.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2.0
    x = np.copysign(x, m[2, 1] - m[1, 2])
    y = np.copysign(y, m[0, 2] - m[2, 0])
    z = np.copysign(z, m[1, 0] - m[0, 1])
    return np.array([x, y, z, w])


def _diagnostics(msgs, robot, plant: Plant, header):
    status = []
    for i, name in enumerate(plant.joint_names):
        temperature = float(plant.servos.temperature_c[i])
        hot = temperature > TEMPERATURE_LIMIT_C
        status.append(msgs.diagnostic_msgs__msg__DiagnosticStatus(
            level=2 if hot else 0, name=f'driver_node: servo {plant.servo_ids[i]} '
            f'({name})', message='overheating alarm' if hot else 'ok',
            hardware_id=f'rx64-id{plant.servo_ids[i]}',
            values=[msgs.diagnostic_msgs__msg__KeyValue(key='temperature_c',
                                                        value=f'{temperature:.2f}')]))
    return msgs.diagnostic_msgs__msg__DiagnosticArray(header=header, status=status)
