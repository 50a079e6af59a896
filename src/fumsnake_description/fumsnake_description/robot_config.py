"""The robot configuration: schema, validation and the one loader every package uses.

A robot file (``config/fumsnake5.yaml``, ``config/paper_sim.yaml``) describes the links, the
universal joints they form, the servos that drive each joint axis, the servo ratings and the
ground model. Joint names are derived from the link count: for a robot of ``n`` links there are
``n - 1`` universal joints ``i = 1 .. n-1`` (1 at the tail), each with a horizontal axis
``joint<i>_h`` (bends the body in the ground plane, first in the paper's DH order) and a vertical
axis ``joint<i>_v``. Everything is in SI units once loaded (angles in radians).

This module never imports rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any

import yaml

from fumsnake_description.config_reader import ConfigReader
from fumsnake_description.errors import ConfigError

PACKAGE_NAME = 'fumsnake_description'
DEFAULT_ROBOT_CONFIG = 'fumsnake5.yaml'
MAX_SERVO_ID = 253  # Protocol 1.0: 0..253 (254 is the broadcast ID)
#: The model's ground friction laws (``ground.friction``): the paper's viscous Eq. 6, a
#: regularised Coulomb term, or both summed (docs/dynamics.md, "Identification").
FRICTION_LAWS = ('viscous', 'coulomb', 'both')
DEFAULT_FRICTION_LAW = 'viscous'
#: Coulomb coefficients when the file gives none (only allowed with ``friction: viscous``).
DEFAULT_COULOMB_COEFFICIENT = 0.0
#: Speed below which the regularised Coulomb force fades to zero linearly, m/s:
#: ``F = -mu N v / sqrt(|v|^2 + eps^2)``.
DEFAULT_COULOMB_REGULARISATION_M_S = 0.01


@dataclass(frozen=True)
class LinkSpec:
    """Geometry and mass of every link (all links are equal)."""

    count: int
    length_m: float
    mass_kg: float
    radius_m: float


@dataclass(frozen=True)
class ServoModel:
    """Ratings of the servo model that drives every joint axis."""

    name: str
    model_number: int
    stall_torque_nm: float
    rated_voltage_v: float
    supply_voltage_v: float
    no_load_speed_rpm: float
    continuous_torque_fraction: float
    peak_torque_fraction: float
    thermal_time_constant_s: float   # first-order heating of the servo (I²t model), s
    #: winding temperature at which the servo's overheating alarm shuts it down, °C (RX-64:
    #: Temperature Limit, register 11, factory value 80 °C, its operating maximum)
    temperature_limit_c: float = 80.0
    #: the ambient the robot works in, °C: the heating budget is the rise from it to the limit
    ambient_c: float = 25.0
    #: steady winding temperature rise above ambient when running at the continuous rating
    #: (I²t heating level 1), K
    continuous_rise_k: float = 24.6

    def heating_level_for(self, temperature_c: float) -> float:
        """The I²t heating level (1 = steady at the continuous rating) whose steady winding
        temperature is ``temperature_c``: the rise scales with the level (I² R)."""
        return (temperature_c - self.ambient_c) / self.continuous_rise_k

    @property
    def available_stall_torque_nm(self) -> float:
        """Stall torque at the supply voltage (torque scales linearly with voltage), N·m."""
        return self.stall_torque_nm * self.supply_voltage_v / self.rated_voltage_v

    @property
    def no_load_speed_rad_s(self) -> float:
        """No-load speed at the supply voltage, rad/s."""
        rpm = self.no_load_speed_rpm * self.supply_voltage_v / self.rated_voltage_v
        return rpm * 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class ServoSpec:
    """One servo: its bus ID, the joint axis it drives, direction sign and zero offset."""

    id: int
    joint: str
    sign: int
    zero_offset_rad: float


@dataclass(frozen=True)
class GroundModel:
    """Spring-damper ground (paper Eq. 5) and anisotropic friction: the paper's viscous Eq. 6,
    a regularised Coulomb term ``-mu N v / sqrt(|v|^2 + eps^2)`` along / across the link, or
    both (``friction``)."""

    stiffness_n_m: float
    damping_n_s_m: float
    friction_tangential_s_m: float
    friction_normal_s_m: float
    gravity_m_s2: float
    friction: str = DEFAULT_FRICTION_LAW
    coulomb_tangential: float = DEFAULT_COULOMB_COEFFICIENT   # mu_t along the link
    coulomb_normal: float = DEFAULT_COULOMB_COEFFICIENT       # mu_n across the link
    coulomb_regularisation_m_s: float = DEFAULT_COULOMB_REGULARISATION_M_S


@dataclass(frozen=True)
class SimServo:
    """Electromechanics of one servo in the simulated robot's plant (beyond its ratings)."""

    stall_current_a: float          # at the servo model's rated voltage (torque ∝ current)
    thermal_resistance_k_w: float   # steady winding temperature rise per watt of I²R heat
    ambient_c: float
    armature_kg_m2: float           # rotor inertia seen at the output shaft (× gear ratio²)
    gear_friction_nm: float         # Coulomb friction of the gear train at the output shaft


@dataclass(frozen=True)
class SimSpec:
    """The simulated robot's plant (fumsnake_sim, MuJoCo): its own contact, not the model's.

    MuJoCo's soft Coulomb contact between the link shells (capsules) and the floor or the
    scene's bodies, anisotropic along / across each link (``friction_along`` /
    ``friction_across``), and the servos' motor, heating and gear train.
    """

    timestep_s: float
    friction_along: float           # Coulomb coefficient, sliding along the link axis
    friction_across: float          # Coulomb coefficient, sliding across the link
    obstacle_friction: float        # Coulomb coefficient against the scene's bodies (isotropic)
    contact_timeconst_s: float      # soft contact: MuJoCo solref time constant
    contact_dampratio: float        # soft contact: MuJoCo solref damping ratio
    servo: SimServo


@dataclass(frozen=True)
class RobotConfig:
    """A validated robot description. Build it with :func:`load_robot_config`."""

    name: str
    links: LinkSpec
    joint_limit_rad: float
    servo_model: ServoModel
    servos: tuple[ServoSpec, ...]
    ground: GroundModel
    source: str = ''
    #: The simulated robot's plant; None when the file has no ``sim:`` section.
    sim: SimSpec | None = None

    @property
    def n_universal_joints(self) -> int:
        return self.links.count - 1

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint axes in the paper's DH order: joint1_h, joint1_v, joint2_h, ... (tail first)."""
        return joint_names_for(self.links.count)

    @property
    def n_joints(self) -> int:
        return 2 * self.n_universal_joints

    @property
    def link_names(self) -> tuple[str, ...]:
        """Link frame names, link1 at the tail."""
        return tuple(f'link{i}' for i in range(1, self.links.count + 1))

    @property
    def servo_ids(self) -> tuple[int, ...]:
        return tuple(servo.id for servo in self.servos)

    def servo_for_joint(self, joint: str) -> ServoSpec:
        for servo in self.servos:
            if servo.joint == joint:
                return servo
        raise KeyError(joint)


def joint_names_for(link_count: int) -> tuple[str, ...]:
    """Joint axis names for a robot of ``link_count`` links, in DH order."""
    names = []
    for i in range(1, link_count):
        names.extend((f'joint{i}_h', f'joint{i}_v'))
    return tuple(names)


def parse_robot_config(data: Any, *, source: str = '<memory>') -> RobotConfig:
    """Validate a parsed robot file (the mapping under ``robot:``) into a :class:`RobotConfig`.

    Raises:
        ConfigError: naming the key and the reason for the first problem found.
    """
    top = ConfigReader(data, '', source)
    robot = top.child('robot')
    top.done()

    links_reader = robot.child('links')
    links = LinkSpec(
        count=links_reader.int('count', low=2, high=64),
        length_m=links_reader.float('length_m', low=0.0, low_exclusive=True),
        mass_kg=links_reader.float('mass_kg', low=0.0, low_exclusive=True),
        radius_m=links_reader.float('radius_m', low=0.0),
    )
    links_reader.done()
    if links.radius_m >= links.length_m:
        links_reader.fail('radius_m must be smaller than length_m', 'robot.links.radius_m')

    limit_deg = robot.float('joint_limit_deg', low=0.0, high=90.0, low_exclusive=True)

    model_reader = robot.child('servo_model')
    servo_model = ServoModel(
        name=model_reader.str('name'),
        model_number=model_reader.int('model_number', low=0, high=65535),
        stall_torque_nm=model_reader.float('stall_torque_nm', low=0.0, low_exclusive=True),
        rated_voltage_v=model_reader.float('rated_voltage_v', low=0.0, low_exclusive=True),
        supply_voltage_v=model_reader.float('supply_voltage_v', low=0.0, low_exclusive=True),
        no_load_speed_rpm=model_reader.float('no_load_speed_rpm', low=0.0, low_exclusive=True),
        continuous_torque_fraction=model_reader.float(
            'continuous_torque_fraction', low=0.0, high=1.0, low_exclusive=True),
        peak_torque_fraction=model_reader.float(
            'peak_torque_fraction', low=0.0, high=1.0, low_exclusive=True),
        thermal_time_constant_s=model_reader.float('thermal_time_constant_s', low=0.0,
                                                   low_exclusive=True),
        temperature_limit_c=model_reader.float('temperature_limit_c', low=10.0, high=99.0,
                                               default=ServoModel.temperature_limit_c),
        ambient_c=model_reader.float('ambient_c', low=-40.0, high=80.0,
                                     default=ServoModel.ambient_c),
        continuous_rise_k=model_reader.float('continuous_rise_k', low=0.0, low_exclusive=True,
                                             default=ServoModel.continuous_rise_k),
    )
    model_reader.done()
    if servo_model.temperature_limit_c <= servo_model.ambient_c:
        model_reader.fail('must be above ambient_c', 'robot.servo_model.temperature_limit_c')
    if servo_model.peak_torque_fraction < servo_model.continuous_torque_fraction:
        model_reader.fail('must be >= continuous_torque_fraction',
                          'robot.servo_model.peak_torque_fraction')

    joints = joint_names_for(links.count)
    servos = []
    seen_ids: dict[int, str] = {}
    seen_joints: dict[str, str] = {}
    for entry in robot.list('servos'):
        servo = ServoSpec(
            id=entry.int('id', low=0, high=MAX_SERVO_ID),
            joint=entry.str('joint'),
            sign=entry.int('sign', choices=(-1, 1)),
            zero_offset_rad=math.radians(entry.float('zero_offset_deg', low=-150.0, high=150.0)),
        )
        entry.done()
        if servo.joint not in joints:
            entry.fail(f'unknown joint {servo.joint!r}; a robot of {links.count} links has '
                       f'{list(joints)}', f'{entry.key}.joint')
        if servo.id in seen_ids:
            entry.fail(f'servo ID {servo.id} already used by {seen_ids[servo.id]}',
                       f'{entry.key}.id')
        if servo.joint in seen_joints:
            entry.fail(f'joint {servo.joint!r} already driven by {seen_joints[servo.joint]}',
                       f'{entry.key}.joint')
        seen_ids[servo.id] = entry.key
        seen_joints[servo.joint] = entry.key
        servos.append(servo)
    missing = [j for j in joints if j not in seen_joints]
    if missing:
        robot.fail(f'no servo drives joint(s) {missing}', 'robot.servos')
    order = {name: i for i, name in enumerate(joints)}
    servos.sort(key=lambda s: order[s.joint])

    ground = _parse_ground(robot.child('ground'))
    sim = _parse_sim(robot.child('sim')) if 'sim' in robot.data else None
    if sim is not None:
        _check_sim_heating(robot, servo_model, sim.servo)

    config = RobotConfig(
        name=robot.str('name'),
        links=links,
        joint_limit_rad=math.radians(limit_deg),
        servo_model=servo_model,
        servos=tuple(servos),
        ground=ground,
        source=source,
        sim=sim,
    )
    robot.done()
    return config


def _parse_ground(reader: ConfigReader) -> GroundModel:
    friction = reader.choice('friction', FRICTION_LAWS, default=DEFAULT_FRICTION_LAW)
    coulomb = {}
    for name in ('coulomb_tangential', 'coulomb_normal'):
        if reader.has(name):
            coulomb[name] = reader.float(name, low=0.0, high=5.0)
        elif friction != 'viscous':
            reader.fail(f'required with friction: {friction}', reader.path(name))
    regularisation = reader.float('coulomb_regularisation_m_s', low=0.0, high=1.0,
                                  low_exclusive=True, default=DEFAULT_COULOMB_REGULARISATION_M_S)
    ground = GroundModel(
        stiffness_n_m=reader.float('stiffness_n_m', low=0.0),
        damping_n_s_m=reader.float('damping_n_s_m', low=0.0),
        friction_tangential_s_m=reader.float('friction_tangential_s_m', low=0.0),
        friction_normal_s_m=reader.float('friction_normal_s_m', low=0.0),
        gravity_m_s2=reader.float('gravity_m_s2', low=0.0),
        friction=friction,
        coulomb_regularisation_m_s=regularisation,
        **coulomb,
    )
    reader.done()
    return ground


def continuous_rise_of(servo_model: ServoModel, sim_servo: SimServo) -> float:
    """The steady winding rise (K) at the continuous rating of a plant servo: its I²R heat
    (``I = tau / k_t``, ``k_t`` = rated stall torque / stall current, winding resistance = rated
    voltage / stall current) times its thermal resistance."""
    torque = servo_model.continuous_torque_fraction * servo_model.available_stall_torque_nm
    current = torque * sim_servo.stall_current_a / servo_model.stall_torque_nm
    resistance = servo_model.rated_voltage_v / sim_servo.stall_current_a
    return sim_servo.thermal_resistance_k_w * current * current * resistance


def _check_sim_heating(robot: ConfigReader, servo_model: ServoModel,
                       sim_servo: SimServo) -> None:
    """The plant's servo heats as the servo model says (one description of the winding)."""
    rise = continuous_rise_of(servo_model, sim_servo)
    if abs(rise - servo_model.continuous_rise_k) > 0.02 * servo_model.continuous_rise_k:
        robot.fail(f"{servo_model.continuous_rise_k:g} K, but the plant's servo (sim.servo) "
                   f'rises {rise:.3g} K at the continuous rating',
                   'robot.servo_model.continuous_rise_k')
    if sim_servo.ambient_c != servo_model.ambient_c:
        robot.fail(f'{sim_servo.ambient_c:g} C, but servo_model.ambient_c is '
                   f'{servo_model.ambient_c:g} C', 'robot.sim.servo.ambient_c')


def _parse_sim(reader: ConfigReader) -> SimSpec:
    servo_reader = reader.child('servo')
    servo = SimServo(
        stall_current_a=servo_reader.float('stall_current_a', low=0.0, low_exclusive=True),
        thermal_resistance_k_w=servo_reader.float('thermal_resistance_k_w', low=0.0,
                                                  low_exclusive=True),
        ambient_c=servo_reader.float('ambient_c', low=-40.0, high=80.0),
        armature_kg_m2=servo_reader.float('armature_kg_m2', low=0.0),
        gear_friction_nm=servo_reader.float('gear_friction_nm', low=0.0),
    )
    servo_reader.done()
    sim = SimSpec(
        timestep_s=reader.float('timestep_s', low=1e-5, high=0.01),
        friction_along=reader.float('friction_along', low=0.0, high=5.0),
        friction_across=reader.float('friction_across', low=0.0, high=5.0),
        obstacle_friction=reader.float('obstacle_friction', low=0.0, high=5.0),
        contact_timeconst_s=reader.float('contact_timeconst_s', low=0.0, low_exclusive=True),
        contact_dampratio=reader.float('contact_dampratio', low=0.0, low_exclusive=True),
        servo=servo,
    )
    reader.done()
    if sim.contact_timeconst_s < 2.0 * sim.timestep_s:
        reader.fail(f'must be at least 2 x timestep_s ({2.0 * sim.timestep_s} s): MuJoCo '
                    'cannot resolve a stiffer contact', f'{reader.key}.contact_timeconst_s')
    return sim


def load_robot_config(path: str | Path | None = None) -> RobotConfig:
    """Load and validate a robot file.

    Args:
        path: a file path, or a bare file name (``'paper_sim.yaml'``) looked up in the installed
            ``share/fumsnake_description/config`` and then in the source tree's ``config/``.
            None or ``''`` means :data:`DEFAULT_ROBOT_CONFIG`.

    Raises:
        ConfigError: the file is missing, is not YAML, or fails validation.
    """
    resolved = resolve_config_path(path or DEFAULT_ROBOT_CONFIG)
    return parse_robot_config(read_yaml(resolved), source=str(resolved))


def read_yaml(path: Path, error: type[ConfigError] = ConfigError) -> object:
    """The parsed YAML of a config file; ``error`` (a :class:`ConfigError`) naming the file
    when it cannot be read or is not YAML."""
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise error(f'cannot read: {exc.strerror}', source=str(path)) from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f'not valid YAML: {exc}', source=str(path)) from exc


def config_dirs() -> list[Path]:
    """Folders searched for bare config file names, installed share first."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory(PACKAGE_NAME)) / 'config')
    except (ImportError, LookupError, ValueError, OSError):  # OSError: AMENT_PREFIX_PATH unset
        pass  # not installed through colcon / ament: fall back to the source tree
    dirs.append(Path(__file__).resolve().parents[1] / 'config')
    return dirs


def resolve_config_path(path: str | Path) -> Path:
    """Resolve a config path or bare file name (see :func:`load_robot_config`)."""
    candidate = Path(path).expanduser()
    if candidate.is_absolute() or candidate.parent != Path('.') or candidate.exists():
        if not candidate.exists():
            raise ConfigError('no such file', source=str(candidate))
        return candidate
    for folder in config_dirs():
        if (folder / candidate).is_file():
            return folder / candidate
    raise ConfigError(f'not found in {[str(d) for d in config_dirs()]}', source=str(path))
