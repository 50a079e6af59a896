"""The wire between the simulated robot's plant and its mock hardware: one shared-memory file.

The plant (``fumsnake_sim``: a MuJoCo world with the robot, its servos, the floor and the scene's
bodies) owns the physics. The mock servo bus (``fumsnake_driver``) and the mock link boards
(``fumsnake_sensors``) are only the hardware's wire formats in front of it: the servos' control
tables and the boards' frames. They meet in a file that every process maps (``/dev/shm`` by
default), so one physics world at one clock is behind every mock, with no message on the way:

========================  =========  ==========  =============================================
block                     writer     reader      per
========================  =========  ==========  =============================================
header                    plant      everyone    magic, layout version, counts, pid, sim time,
                                                 heartbeat (monotonic wall time of the step)
servo commands            mock bus   plant       servo: the RAM registers in SI units, in the
                                                 servo's own frame (:data:`COMMAND_FIELDS`)
servo states              plant      mock bus    servo: shaft angle, speed, motor torque,
                                                 temperature, saturation (:data:`STATE_FIELDS`)
contacts, IR ranges       plant      link boards link: contact points and forces on the shell,
                                                 IR ranges (link frame, origin at the centre)
ground truth              plant      plant node  link poses and twists, contact wrenches
========================  =========  ==========  =============================================

The servo frame is the servo's shaft angle from its 150° centre (rad, CCW positive) and the
torque on that shaft; the plant maps it to the joint with the robot config's ``sign`` and
``zero_offset_deg``, as the robot's mechanics do. Units are SI everywhere.

Concurrency: each block has one writer. Every value is an aligned float64, written whole; a
reader may see the values of one block from two consecutive physics steps (1 ms apart), which
nothing here needs to exclude. Pure: numpy and mmap only (no rclpy, no mujoco), so the mocks can
import it on a machine without the plant.
"""

from __future__ import annotations

from dataclasses import dataclass
import mmap
import os
from pathlib import Path
import time

import numpy as np

from fumsnake_description.errors import ConfigError

#: First word of a port file (exact in a float64: b'FSP1' as an integer).
MAGIC = 0x31505346
LAYOUT_VERSION = 1
#: Contact points kept per link (MuJoCo gives 2 per capsule on the floor; more merge).
MAX_CONTACTS_PER_LINK = 8
#: How long a mock waits at start for the plant's port to appear and run (the nodes of a launch
#: file start together; the plant needs a few seconds), s.
ATTACH_WAIT_S = 30.0
#: Default folder of port files: tmpfs where there is one.
DEFAULT_DIR = Path('/dev/shm') if Path('/dev/shm').is_dir() else Path('/tmp')

HEADER_FIELDS = ('magic', 'version', 'n_servos', 'n_links', 'n_ir', 'plant_pid', 'sim_time_s',
                 'heartbeat_s', 'steps', 'running',
                 'sensing_wall_s',   # monotonic time the contacts and IR ranges were written
                 'truth_wall_s')     # monotonic time the ground truth was written
#: Written by the mock bus from each servo's control table (servo frame, SI).
COMMAND_FIELDS = (
    'attached',          # 1 once a mock bus writes this servo's registers (else: torque off)
    'torque_enabled',    # Torque Enable (24), 0 or 1
    'goal_rad',          # Goal Position (30) as shaft angle from the centre
    'speed_rad_s',       # Moving Speed (32); 0 = no speed control (as fast as the motor can)
    'torque_limit',      # Torque Limit (34) / 1023: fraction of the available stall torque
    'cw_margin_rad', 'ccw_margin_rad',   # Compliance Margin (26, 27)
    'cw_slope_rad', 'ccw_slope_rad',     # Compliance Slope (28, 29)
    'punch',             # Punch (48) / 1023: least output outside the margin
    'stuck',             # fault switch: the output shaft is jammed (1) or free (0)
    'external_torque_nm',  # fault switch: a load forced on the shaft (servo frame)
)
#: Written by the plant every physics step (servo frame, SI).
STATE_FIELDS = (
    'position_rad',      # shaft angle from the centre
    'velocity_rad_s',
    'torque_nm',         # the torque the motor delivers (∝ current: what Present Load reports)
    'temperature_c',     # winding temperature from its I²R heating
    'saturated_s',       # how long the output has been at the torque limit without holding
    'sim_time_s',
)


def _offsets(n_servos: int, n_links: int, n_ir: int) -> dict[str, tuple[int, tuple]]:
    """(offset in float64 words, shape) of every array, in file order."""
    shapes = {
        'header': (len(HEADER_FIELDS),),
        'command': (n_servos, len(COMMAND_FIELDS)),
        'state': (n_servos, len(STATE_FIELDS)),
        'n_contacts': (n_links,),
        'contacts': (n_links, MAX_CONTACTS_PER_LINK, 6),   # point (3), force on link (3)
        'ir_range_m': (n_links, n_ir),                      # inf: nothing within reach
        'link_pose': (n_links, 7),       # world: x y z of the link frame, quaternion w x y z
        'link_twist': (n_links, 6),      # world: linear velocity of the origin, angular
        'contact_wrench': (n_links, 6),  # link frame about its centre: force, torque
        'joint_position_rad': (n_servos,),   # joint frame (ground truth, DH order)
        'joint_velocity_rad_s': (n_servos,),
        'joint_torque_nm': (n_servos,),      # delivered, joint frame
    }
    out, offset = {}, 0
    for name, shape in shapes.items():
        out[name] = (offset, shape)
        offset += int(np.prod(shape))
    out['_size'] = (offset, ())
    return out


@dataclass(frozen=True)
class PortShape:
    n_servos: int
    n_links: int
    n_ir: int


class PlantPort:
    """A mapped port file: named numpy views on its blocks.

    Build with :meth:`create` (the plant) or :meth:`attach` (a mock); :meth:`close` unmaps
    (and, for the creator, removes the file).
    """

    def __init__(self, path: Path, mm: mmap.mmap, shape: PortShape, *, owner: bool):
        self.path = path
        self.shape = shape
        self._mm = mm
        self._owner = owner
        layout = _offsets(shape.n_servos, shape.n_links, shape.n_ir)
        words = np.frombuffer(mm, dtype=np.float64, count=layout['_size'][0])
        self._words = words
        for name, (offset, array_shape) in layout.items():
            if name != '_size':
                size = int(np.prod(array_shape))
                setattr(self, name, words[offset:offset + size].reshape(array_shape))
        self._header_index = {f: i for i, f in enumerate(HEADER_FIELDS)}
        self.command_index = {f: i for i, f in enumerate(COMMAND_FIELDS)}
        self.state_index = {f: i for i, f in enumerate(STATE_FIELDS)}

    # -- opening -------------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path, shape: PortShape) -> PlantPort:
        """A new, zeroed port file at ``path`` (replacing an old one atomically)."""
        path = Path(path)
        size = _offsets(shape.n_servos, shape.n_links, shape.n_ir)['_size'][0] * 8
        tmp = path.with_name(path.name + f'.{os.getpid()}.tmp')
        with open(tmp, 'wb') as f:
            f.truncate(size)
        fd = os.open(tmp, os.O_RDWR)
        try:
            mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        port = cls(path, mm, shape, owner=True)
        port.header[:] = 0.0
        port.set_header(magic=float(MAGIC), version=float(LAYOUT_VERSION),
                        n_servos=shape.n_servos, n_links=shape.n_links, n_ir=shape.n_ir,
                        plant_pid=os.getpid())
        port.ir_range_m[:] = np.inf
        os.replace(tmp, path)
        return port

    @classmethod
    def attach(cls, path: str | Path) -> PlantPort:
        """Map an existing port file.

        Raises:
            ConfigError: no such file, or not a port of this layout.
        """
        path = Path(path)
        try:
            fd = os.open(path, os.O_RDWR)
        except OSError as exc:
            raise ConfigError(f'no plant port here ({exc.strerror}): is the plant running?',
                              source=str(path)) from exc
        try:
            size = os.fstat(fd).st_size
            header_size = len(HEADER_FIELDS) * 8
            if size < header_size:
                raise ConfigError('not a plant port (too short)', source=str(path))
            mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        header = np.frombuffer(mm, dtype=np.float64, count=len(HEADER_FIELDS))
        if int(header[0]) != MAGIC or int(header[1]) != LAYOUT_VERSION:
            del header
            mm.close()
            raise ConfigError(f'not a plant port of layout {LAYOUT_VERSION}', source=str(path))
        shape = PortShape(int(header[2]), int(header[3]), int(header[4]))
        del header
        expected = _offsets(shape.n_servos, shape.n_links, shape.n_ir)['_size'][0] * 8
        if size < expected:
            mm.close()
            raise ConfigError(f'plant port truncated ({size} of {expected} bytes)',
                              source=str(path))
        return cls(path, mm, shape, owner=False)

    def close(self) -> None:
        for name in list(vars(self)):
            if isinstance(getattr(self, name), np.ndarray):
                delattr(self, name)
        try:
            self._mm.close()
        except BufferError:
            pass  # a view is still held by a caller: the mapping goes with the process
        if self._owner:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass

    # -- header --------------------------------------------------------------------------------
    def set_header(self, **values: float) -> None:
        for name, value in values.items():
            self.header[self._header_index[name]] = float(value)

    def header_value(self, name: str) -> float:
        return float(self.header[self._header_index[name]])

    @property
    def sim_time_s(self) -> float:
        return self.header_value('sim_time_s')

    def age_s(self, now_monotonic_s: float, of: str = 'heartbeat_s') -> float:
        """Wall time since the plant's last step (``of`` = ``'heartbeat_s'``), or since it
        wrote its sensing (``'sensing_wall_s'``) or ground truth (``'truth_wall_s'``); inf
        before the first."""
        beat = self.header_value(of)
        return now_monotonic_s - beat if beat > 0.0 else float('inf')

    # -- servos --------------------------------------------------------------------------------
    def command_column(self, field: str) -> np.ndarray:
        return self.command[:, self.command_index[field]]

    def state_column(self, field: str) -> np.ndarray:
        return self.state[:, self.state_index[field]]


def wait_and_attach(path: str | Path, timeout_s: float = ATTACH_WAIT_S,
                    period_s: float = 0.1) -> PlantPort:
    """:meth:`PlantPort.attach` once the plant's port exists and its plant runs.

    Raises:
        ConfigError: nothing (or no running plant) at ``path`` within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            port = PlantPort.attach(path)
        except ConfigError:
            if time.monotonic() >= deadline:
                raise
        else:
            if port.header_value('running') > 0.5 or time.monotonic() >= deadline:
                return port
            port.close()
        time.sleep(period_s)


def default_port_path(name: str = 'fumsnake_plant') -> Path:
    """Where a port named ``name`` lives by default."""
    return DEFAULT_DIR / name
