"""The plant: one MuJoCo world with the robot, its servos, the floor and the scene's bodies.

:class:`Plant` is deterministic: it advances by a fixed step (``sim.timestep_s``) when told to,
and knows no wall clock (the plant process, :mod:`fumsnake_sim.plant_process`, paces it in real
time). Everything the simulated hardware reports comes from it: the servos' shaft angle, speed,
motor torque, temperature and saturation (:mod:`fumsnake_sim.servo` on the registers the mock
bus forwards), the contacts on each link's shell (the mock link boards resolve them into their
load cells) and the IR rays from each sensor into the world; and the ground truth (link poses
and twists, contact wrenches, joint torques) for tests and analysis.

Frames: the world is REP-103 (z up, the floor at z = 0). A link's body frame has its origin at
the joint at the link's tail end, x along the link (the dynamics model's link frames); contact
points and wrenches are reported in the link frame of the sensors (the same axes, origin at the
link's centre: ``link_sensors.yaml``). Servo quantities are in the servo frame (see
:mod:`fumsnake_nodekit.plant_port`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import mujoco
from numba import njit
import numpy as np

from fumsnake_description.robot_config import RobotConfig
from fumsnake_nodekit.plant_port import MAX_CONTACTS_PER_LINK
from fumsnake_sim.servo import C_STUCK, ServoBank, ServoElectromechanics, drive_joints
from fumsnake_sim.world import FLOOR_GROUP, WORLD_GROUP, SensorMounts, World, mjcf

#: IR rays start this far behind the sensor's window (inside the shell, which they ignore), m.
RAY_BACKOFF_M = 0.01


@dataclass
class ServoState:
    """The servos now (arrays over the servos in joint order, servo frame, SI)."""

    position_rad: np.ndarray
    velocity_rad_s: np.ndarray
    torque_nm: np.ndarray
    temperature_c: np.ndarray
    saturated_s: np.ndarray


class Plant:
    """The robot in its world, stepped at a fixed step.

    Args:
        robot: the robot config (must have a ``sim:`` section).
        world: the scene's bodies and the start pose.
        mounts: where the IR rangers and load cells sit (none: no IR rays).
        ir_max_range_m: rays longer than this see nothing (inf).
        initial_joint_rad: joint angles at the start (default: straight); the body is placed on
            the floor and settles there under gravity (the servos start with torque off).
        command, state: (n_servos, fields) arrays in the port's layouts for the servos'
            registers and state (default: arrays of its own); the plant process passes the
            port's blocks, so the mock bus writes and reads them directly.
    """

    def __init__(self, robot: RobotConfig, *, world: World | None = None,
                 mounts: SensorMounts | None = None, ir_max_range_m: float = math.inf,
                 initial_joint_rad=None, command=None, state=None):
        self.robot = robot
        self.world = world = world or World()
        self.mounts = mounts = mounts or SensorMounts()
        self.ir_max_range_m = float(ir_max_range_m)
        self.xml = mjcf(robot, world, mounts)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.dt_s = float(self.model.opt.timestep)
        m = self.model
        self.joint_names = robot.joint_names
        self.n_servos = len(self.joint_names)
        self.n_links = robot.links.count
        joint_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.joint_names]
        self._qpos = np.array([m.jnt_qposadr[j] for j in joint_ids])
        self._dof = np.array([m.jnt_dofadr[j] for j in joint_ids])
        self._eq = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f'lock_{n}')
                             for n in self.joint_names])
        self._actuator = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR,
                                                     f'servo_{n}') for n in self.joint_names])
        self._link_body = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f'link{k}')
                                    for k in range(1, self.n_links + 1)])
        self._robot_geoms = {
            int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f'shell{k}')): k - 1
            for k in range(1, self.n_links + 1)}
        by_joint = {s.joint: s for s in robot.servos}
        self.sign = np.array([float(by_joint[n].sign) for n in self.joint_names])
        self.zero_rad = np.array([by_joint[n].zero_offset_rad for n in self.joint_names])
        self.servo_ids = tuple(by_joint[n].id for n in self.joint_names)
        self.half_length_m = 0.5 * robot.links.length_m
        if initial_joint_rad is not None:
            self.data.qpos[self._qpos] = np.asarray(initial_joint_rad, dtype=float)
        mujoco.mj_forward(self.model, self.data)
        self._drop_onto_floor()
        theta = self.servo_angle()
        self.em = ServoElectromechanics.from_config(robot)
        self.servos = ServoBank(self.em, theta, command=command, state=state)
        self.command = self.servos.command
        self.stuck = np.zeros(self.n_servos, dtype=bool)
        self._theta, self._omega = np.zeros(self.n_servos), np.zeros(self.n_servos)
        self._contact_forces = np.zeros((32, 3))
        self._link_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        for geom, k in self._robot_geoms.items():
            self._link_of_geom[geom] = k
        # the IR rangers in the link body frame (the mounts are from the link's centre)
        self._ir_positions = np.array([[self.half_length_m + p[0], p[1], p[2]]
                                       for p, _ in mounts.ir]).reshape(-1, 3)
        self._ir_directions = np.array([d for _, d in mounts.ir], dtype=float).reshape(-1, 3)
        # the scene's bodies, the geoms the IR rays may hit besides the floor: boxes, cylinders
        self._body_geoms = np.array([g for g in range(m.ngeom) if m.geom_group[g] == WORLD_GROUP],
                                    dtype=np.int64)
        self._body_types = np.array([_RAY_BOX if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
                                     else _RAY_CYLINDER for g in self._body_geoms],
                                    dtype=np.int64)
        self._body_sizes = np.asarray(m.geom_size)[self._body_geoms].copy()
        self._ray_geomid = np.zeros(1, dtype=np.int32)
        self._force6 = np.zeros(6)
        self.steps = 0

    # -- set-up --------------------------------------------------------------------------------
    def _drop_onto_floor(self) -> None:
        """Lift or lower the body so that its lowest shell point touches the floor."""
        radius = self.robot.links.radius_m
        lowest = math.inf
        for k in range(self.n_links):
            body = self._link_body[k]
            rot = self.data.xmat[body].reshape(3, 3)
            origin = self.data.xpos[body]
            for x in (radius, 2 * self.half_length_m - radius):
                lowest = min(lowest, (origin + rot[:, 0] * x)[2] - radius)
        self.data.qpos[2] -= lowest
        mujoco.mj_forward(self.model, self.data)

    # -- time ----------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps: the servos' law, then MuJoCo. A change of the
        commands' ``stuck`` column takes effect first."""
        stuck = self.command[:, C_STUCK] > 0.5
        if np.any(stuck != self.stuck):
            self.set_stuck(stuck)
        data, model, servos = self.data, self.model, self.servos
        for _ in range(n_steps):
            drive_joints(data.qpos, data.qvel, self._qpos, self._dof, self.sign, self.zero_rad,
                         servos.command, servos.setpoint_rad, servos.was_enabled, servos.state,
                         servos.par, self.dt_s, data.time, data.ctrl, self._actuator,
                         self._theta, self._omega)
            mujoco.mj_step(model, data)
            self.steps += 1

    # -- inputs --------------------------------------------------------------------------------
    def set_stuck(self, stuck) -> None:
        """Jam (True) or free each servo's output shaft: a jammed joint holds its angle."""
        stuck = np.asarray(stuck, dtype=bool)
        newly = stuck & ~self.stuck
        for i in np.flatnonzero(newly):
            self.model.eq_data[self._eq[i], 0] = self.data.qpos[self._qpos[i]]
        self.data.eq_active[self._eq] = stuck
        self.stuck = stuck.copy()
        self.command[:, C_STUCK] = stuck

    # -- outputs -------------------------------------------------------------------------------
    def servo_angle(self) -> np.ndarray:
        return self.sign * self.data.qpos[self._qpos] + self.zero_rad

    def servo_state(self) -> ServoState:
        s = self.servos
        return ServoState(self.servo_angle(), self.sign * self.data.qvel[self._dof],
                          s.torque_nm.copy(), s.temperature_c.copy(), s.saturated_s.copy())

    def set_command(self, field: str, values) -> None:
        """Set one register column of every servo (servo frame, SI: see the port's
        COMMAND_FIELDS)."""
        self.servos.column(field)[:] = values

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self._qpos].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self._dof].copy()

    def joint_torques(self) -> np.ndarray:
        """The torque each servo delivers to its joint (joint frame, N·m)."""
        return self.sign * self.servos.torque_nm

    def link_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """(origins (n, 3), rotations (n, 3, 3)) of the link frames in the world."""
        d = self.data
        return (d.xpos[self._link_body].copy(),
                d.xmat[self._link_body].reshape(-1, 3, 3).copy())

    def link_twists(self) -> np.ndarray:
        """(n, 6): linear velocity of each link frame's origin and angular velocity, world."""
        out = np.zeros((self.n_links, 6))
        vel = np.zeros(6)
        for k, body in enumerate(self._link_body):
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_XBODY, body, vel,
                                     0)
            out[k, :3], out[k, 3:] = vel[3:], vel[:3]
        return out

    def contacts(self) -> list[list[tuple[np.ndarray, np.ndarray]]]:
        """Per link: (point, force on the link) of every contact on its shell, in the link
        frame with its origin at the link's centre (m, N)."""
        d, m = self.data, self.model
        out: list[list] = [[] for _ in range(self.n_links)]
        n = d.ncon
        if not n:
            return out
        geoms = d.contact.geom[:n]
        link_of = self._link_of_geom
        k1, k2 = link_of[geoms[:, 0]], link_of[geoms[:, 1]]
        keep = np.flatnonzero((k1 >= 0) | (k2 >= 0))
        if not keep.size:
            return out
        force6 = self._force6
        local = np.empty((keep.size, 3))
        for row, i in enumerate(keep):
            mujoco.mj_contactForce(m, d, int(i), force6)
            local[row] = force6[:3]
        frames = d.contact.frame[keep].reshape(-1, 3, 3)
        # on the robot's geom (geom2 gets +f, geom1 the reaction)
        sign = np.where(k2[keep] >= 0, 1.0, -1.0)
        link = np.where(k2[keep] >= 0, k2[keep], k1[keep])
        world = sign[:, None] * np.einsum('kji,kj->ki', frames, local)
        rotations = d.xmat[self._link_body].reshape(-1, 3, 3)[link]
        origins = d.xpos[self._link_body][link]
        points = np.einsum('kji,kj->ki', rotations, d.contact.pos[keep] - origins)
        points[:, 0] -= self.half_length_m
        forces = np.einsum('kji,kj->ki', rotations, world)
        for row, k in enumerate(link):
            out[int(k)].append((points[row], forces[row]))
        return out

    def pack_contacts(self, counts: np.ndarray, packed: np.ndarray, wrench: np.ndarray) -> None:
        """:meth:`contacts` and :meth:`contact_wrenches` straight into the port's arrays
        (compiled: the plant process does it every 10 ms)."""
        d, m = self.data, self.model
        n = d.ncon
        forces = self._contact_forces
        if forces.shape[0] < n:
            forces = self._contact_forces = np.zeros((2 * n, 3))
        force6 = self._force6
        for i in range(n):
            mujoco.mj_contactForce(m, d, i, force6)
            forces[i] = force6[:3]
        if n:
            # contiguous copies: a slice of MuJoCo's contact records is a strided view, except
            # with one contact, where numpy calls it contiguous; each layout is a machine-code
            # version of its own, and the second was compiled the first time the gait lifted
            # the body onto one contact (~1 s inside the plant loop after a fresh build)
            geoms = np.ascontiguousarray(d.contact.geom[:n])
            frames = np.ascontiguousarray(d.contact.frame[:n])
            points = np.ascontiguousarray(d.contact.pos[:n])
        else:
            geoms = np.zeros((0, 2), dtype=np.int32)
            frames, points = np.zeros((0, 9)), np.zeros((0, 3))
        _pack_contacts(geoms, frames, points, forces, n, self._link_of_geom,
                       d.xpos[self._link_body], d.xmat[self._link_body], self.half_length_m,
                       counts, packed, wrench)

    def contact_wrenches(self, contacts=None) -> np.ndarray:
        """(n, 6): resultant contact force and torque about the centre of each link, link
        frame (N, N·m)."""
        contacts = self.contacts() if contacts is None else contacts
        out = np.zeros((self.n_links, 6))
        for k, items in enumerate(contacts):
            for point, force in items:
                out[k, :3] += force
                out[k, 3:] += _cross(point, force)
        return out

    def ir_ranges(self) -> np.ndarray:
        """(n_links, n_ir): distance along each IR ranger's beam to the world (the floor and
        the scene's bodies, not the robot), m; inf when nothing is within ``ir_max_range_m``.

        Compiled (:func:`_cast_rays`): the floor is the plane z = 0 and the scene's bodies are
        boxes and cylinders, whose exact ray intersections cost a few microseconds for every
        beam at once where ``mj_ray`` per beam from Python cost 3 us each (checked against
        ``mj_ray`` by the tests).
        """
        n_ir = len(self.mounts.ir)
        out = np.full((self.n_links, n_ir), np.inf)
        if n_ir:
            d = self.data
            bodies = self._body_geoms
            _cast_rays(d.xpos[self._link_body], d.xmat[self._link_body], self._ir_positions,
                       self._ir_directions, self._body_types, d.geom_xpos[bodies],
                       d.geom_xmat[bodies], self._body_sizes, self.ir_max_range_m, out)
        return out

    def ir_ranges_mujoco(self) -> np.ndarray:
        """:meth:`ir_ranges` with MuJoCo's own ``mj_ray`` per beam (the reference)."""
        n_ir = len(self.mounts.ir)
        out = np.full((self.n_links, n_ir), np.inf)
        d = self.data
        group = np.zeros(6, dtype=np.uint8)
        group[WORLD_GROUP] = group[FLOOR_GROUP] = 1
        for k, body in enumerate(self._link_body):
            rot = d.xmat[body].reshape(3, 3)
            for j in range(n_ir):
                beam = rot @ self._ir_directions[j]
                start = d.xpos[body] + rot @ self._ir_positions[j] - RAY_BACKOFF_M * beam
                dist = mujoco.mj_ray(self.model, d, start, beam, group, 1, -1,
                                     self._ray_geomid) - RAY_BACKOFF_M
                if -RAY_BACKOFF_M <= dist <= self.ir_max_range_m:
                    out[k, j] = max(0.0, dist)
        return out

    def total_mass_kg(self) -> float:
        return float(sum(self.model.body_mass[b] for b in self._link_body))


_RAY_BOX, _RAY_CYLINDER = 0, 1


@njit(cache=True)
def _cast_rays(link_pos, link_mat, sensor_pos, sensor_dir, types, geom_pos, geom_mat, sizes,
               reach, out):
    """Every link's rangers against the floor (z = 0) and the scene's boxes and cylinders
    (centre, row-major rotation, MuJoCo half-sizes): the nearest hit within ``reach`` into
    ``out`` (links, sensors); inf where none. A ranger inside a body reads 0."""
    for k in range(link_pos.shape[0]):
        for j in range(sensor_pos.shape[0]):
            p = np.zeros(3)
            v = np.zeros(3)
            for a in range(3):
                p[a] = link_pos[k, a]
                for b in range(3):
                    p[a] += link_mat[k, 3 * a + b] * sensor_pos[j, b]
                    v[a] += link_mat[k, 3 * a + b] * sensor_dir[j, b]
            best = np.inf
            if v[2] < -1e-12:
                best = max(0.0, -p[2] / v[2])
            for g in range(types.shape[0]):
                q = np.zeros(3)      # the ray in the body's frame
                w = np.zeros(3)
                for a in range(3):
                    for b in range(3):
                        q[a] += geom_mat[g, 3 * b + a] * (p[b] - geom_pos[g, b])
                        w[a] += geom_mat[g, 3 * b + a] * v[b]
                t = _ray_box(q, w, sizes[g]) if types[g] == _RAY_BOX else \
                    _ray_cylinder(q, w, sizes[g, 0], sizes[g, 1])
                if t < best:
                    best = t
            out[k, j] = best if best <= reach else np.inf


@njit(cache=True)
def _ray_box(q, w, half):
    """Entry distance of the ray q + t w (t >= 0) into the box |x_i| <= half_i; inf if none."""
    near, far = 0.0, np.inf
    for a in range(3):
        if abs(w[a]) < 1e-15:
            if abs(q[a]) > half[a]:
                return np.inf
        else:
            t1 = (-half[a] - q[a]) / w[a]
            t2 = (half[a] - q[a]) / w[a]
            if t1 > t2:
                t1, t2 = t2, t1
            near = max(near, t1)
            far = min(far, t2)
            if near > far:
                return np.inf
    return near


@njit(cache=True)
def _ray_cylinder(q, w, radius, half_height):
    """Entry distance of the ray into the upright cylinder x² + y² <= r², |z| <= h."""
    best = np.inf
    inside_side = q[0] * q[0] + q[1] * q[1] <= radius * radius
    if inside_side and abs(q[2]) <= half_height:
        return 0.0
    a = w[0] * w[0] + w[1] * w[1]
    if a > 1e-15:           # the side
        b = q[0] * w[0] + q[1] * w[1]
        c = q[0] * q[0] + q[1] * q[1] - radius * radius
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - math.sqrt(disc)) / a
            if t >= 0.0 and abs(q[2] + t * w[2]) <= half_height:
                best = t
    if abs(w[2]) > 1e-15:   # the caps
        for cap in (-half_height, half_height):
            t = (cap - q[2]) / w[2]
            if 0.0 <= t < best:
                x, y = q[0] + t * w[0], q[1] + t * w[1]
                if x * x + y * y <= radius * radius:
                    best = t
    return best


@njit(cache=True)
def _pack_contacts(geoms, frames, points, forces, n, link_of_geom, link_pos, link_mat, half,
                   counts, packed, wrench):
    """The contacts on each link's shell into the port's layout (see :func:`contacts_array`):
    point and force on the link in its centre frame, merged into the last slot past
    ``packed.shape[1]``; and the resultant wrench about the centre."""
    counts[:] = 0.0
    packed[:] = 0.0
    wrench[:] = 0.0
    slots = packed.shape[1]
    merged_weight = np.zeros(counts.shape[0])
    for i in range(n):
        k1, k2 = link_of_geom[geoms[i, 0]], link_of_geom[geoms[i, 1]]
        if k2 >= 0:
            k, sign = k2, 1.0
        elif k1 >= 0:
            k, sign = k1, -1.0
        else:
            continue
        fw = np.zeros(3)      # world force on the robot's geom: frame rows are the axes
        for a in range(3):
            for b in range(3):
                fw[a] += sign * frames[i, 3 * b + a] * forces[i, b]
        p = np.zeros(3)
        f = np.zeros(3)
        for a in range(3):    # link frame: R^T (x - origin), R^T f (xmat is row-major R)
            for b in range(3):
                p[a] += link_mat[k, 3 * b + a] * (points[i, b] - link_pos[k, b])
                f[a] += link_mat[k, 3 * b + a] * fw[b]
        p[0] -= half
        wrench[k, 0] += f[0]
        wrench[k, 1] += f[1]
        wrench[k, 2] += f[2]
        wrench[k, 3] += p[1] * f[2] - p[2] * f[1]
        wrench[k, 4] += p[2] * f[0] - p[0] * f[2]
        wrench[k, 5] += p[0] * f[1] - p[1] * f[0]
        c = int(counts[k])
        if c < slots:
            packed[k, c, :3] = p
            packed[k, c, 3:] = f
            counts[k] = c + 1
            if c == slots - 1:
                merged_weight[k] = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
        else:         # merge into the last slot at the force-weighted point
            w = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
            total = merged_weight[k] + w
            if total > 0.0:
                for a in range(3):
                    packed[k, slots - 1, a] = (packed[k, slots - 1, a] * merged_weight[k]
                                               + p[a] * w) / total
            packed[k, slots - 1, 3:] += f
            merged_weight[k] = total


def _cross(a, b) -> np.ndarray:
    """a x b for 3-vectors (np.cross costs tens of microseconds a call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def contacts_array(contacts) -> tuple[np.ndarray, np.ndarray]:
    """Pack :meth:`Plant.contacts` into the port's fixed arrays: counts (n,) and
    (n, MAX_CONTACTS_PER_LINK, 6); extra contacts of a link merge into its last slot at their
    force-weighted point."""
    n = len(contacts)
    counts = np.zeros(n)
    packed = np.zeros((n, MAX_CONTACTS_PER_LINK, 6))
    for k, items in enumerate(contacts):
        kept = items[:MAX_CONTACTS_PER_LINK]
        if len(items) > MAX_CONTACTS_PER_LINK:
            rest = items[MAX_CONTACTS_PER_LINK - 1:]
            force = sum(f for _, f in rest)
            weights = np.array([np.linalg.norm(f) for _, f in rest])
            point = (sum(w * p for w, (p, _) in zip(weights, rest, strict=True))
                     / max(weights.sum(), 1e-12))
            kept = items[:MAX_CONTACTS_PER_LINK - 1] + [(point, force)]
        counts[k] = len(kept)
        for j, (point, force) in enumerate(kept):
            packed[k, j, :3], packed[k, j, 3:] = point, force
    return counts, packed
