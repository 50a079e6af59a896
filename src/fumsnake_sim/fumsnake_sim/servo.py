"""The RX-64 as its firmware and motor behave: setpoint, compliance, torque limit, heating.

Vectorised over the servos, in each servo's own frame (shaft angle from the centre, rad, CCW
positive; torque on the shaft, N·m), on the arrays of the plant port: a command row per servo in
the layout of :data:`~fumsnake_nodekit.plant_port.COMMAND_FIELDS` (the registers the mock bus
forwards) and a state row in that of :data:`~fumsnake_nodekit.plant_port.STATE_FIELDS`. The
law is compiled (numba, cached), because the plant runs it at every physics step.

The firmware (ROBOTIS e-Manual RX-64, "Compliance", "Moving Speed", "Torque Limit"):

- the position setpoint moves toward Goal Position at Moving Speed, never faster than the motor's
  no-load speed at the supply voltage (Moving Speed 0 = no speed control: the no-load speed);
  torque on starts it at the present position;
- the output (PWM duty ``u``, a fraction of the available stall torque) follows the compliance
  curve on the setpoint error ``e``: 0 inside the margin, then rising over the slope to the
  Torque Limit ``TL``, at least Punch outside the margin, clipped at ``TL``:
  ``u = sign(e) min(TL, max(punch, TL (|e| - margin) / slope))``;
- Torque Enable 0 = no drive at all (the shaft is free but for the gears' friction, which the
  plant puts on the joint).

The motor (a DC motor on that duty): ``tau = tau_stall u - (tau_stall / omega_0) omega``, so the
torque falls linearly with speed to zero at the no-load speed ``omega_0`` (back-EMF): a servo can
neither run faster than ``TL omega_0`` unloaded nor hold more than ``TL tau_stall``. This torque
is what the Present Load register reports (estimated from the drive: ∝ current).

Heating: the winding's I²R loss with ``I = tau / k_t`` (``k_t`` = rated stall torque / stall
current) drives a first-order temperature toward ``ambient + R_th I² R_w`` with the servo
model's thermal time constant. Saturation: how long the controller has been asking for more than
the Torque Limit ("the set torque cannot control the load"); the mock bus turns it into the
Overload condition after its ``overload_trip_s``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from numba import njit
import numpy as np

from fumsnake_description.robot_config import RobotConfig
from fumsnake_driver.rx64 import LOAD_FULL_SCALE, POSITION_UNIT_RAD, REGISTER_AT, Addr
from fumsnake_nodekit.plant_port import COMMAND_FIELDS, STATE_FIELDS
from fumsnake_sim.errors import SimConfigError

# column indices (the port's layout)
_C = {name: i for i, name in enumerate(COMMAND_FIELDS)}
_S = {name: i for i, name in enumerate(STATE_FIELDS)}
C_ENABLED, C_GOAL, C_SPEED, C_LIMIT = _C['torque_enabled'], _C['goal_rad'], _C['speed_rad_s'], \
    _C['torque_limit']
C_CW_MARGIN, C_CCW_MARGIN = _C['cw_margin_rad'], _C['ccw_margin_rad']
C_CW_SLOPE, C_CCW_SLOPE, C_PUNCH = _C['cw_slope_rad'], _C['ccw_slope_rad'], _C['punch']
C_EXTERNAL, C_STUCK = _C['external_torque_nm'], _C['stuck']
S_POSITION, S_VELOCITY, S_TORQUE = _S['position_rad'], _S['velocity_rad_s'], _S['torque_nm']
S_TEMPERATURE, S_SATURATED, S_TIME = _S['temperature_c'], _S['saturated_s'], _S['sim_time_s']


@dataclass(frozen=True)
class ServoElectromechanics:
    """One servo model's motor and thermal constants, at the supply voltage (SI)."""

    stall_torque_nm: float          # available at the supply voltage
    no_load_speed_rad_s: float      # at the supply voltage
    torque_constant_nm_a: float     # k_t: rated stall torque / stall current
    winding_resistance_ohm: float   # rated voltage / stall current
    thermal_resistance_k_w: float
    thermal_time_constant_s: float
    ambient_c: float

    @classmethod
    def from_config(cls, robot: RobotConfig) -> ServoElectromechanics:
        if robot.sim is None:
            raise SimConfigError('no `sim:` section, so no plant (see config/fumsnake5.yaml)',
                                 source=robot.source or robot.name, key='robot.sim')
        model, servo = robot.servo_model, robot.sim.servo
        return cls(stall_torque_nm=model.available_stall_torque_nm,
                   no_load_speed_rad_s=model.no_load_speed_rad_s,
                   torque_constant_nm_a=model.stall_torque_nm / servo.stall_current_a,
                   winding_resistance_ohm=model.rated_voltage_v / servo.stall_current_a,
                   thermal_resistance_k_w=servo.thermal_resistance_k_w,
                   thermal_time_constant_s=model.thermal_time_constant_s,
                   ambient_c=servo.ambient_c)

    @property
    def back_emf_nm_s(self) -> float:
        """Torque lost per rad/s of shaft speed, N·m·s: stall torque / no-load speed."""
        return self.stall_torque_nm / self.no_load_speed_rad_s

    def steady_rise_k(self, torque_nm: float) -> float:
        """Steady winding temperature rise at a constant torque, K."""
        current = torque_nm / self.torque_constant_nm_a
        return self.thermal_resistance_k_w * current * current * self.winding_resistance_ohm

    def packed(self) -> np.ndarray:
        """The constants in the order :func:`servo_law` reads them."""
        return np.array([self.stall_torque_nm, self.no_load_speed_rad_s, self.back_emf_nm_s,
                         self.thermal_resistance_k_w * self.winding_resistance_ohm
                         / self.torque_constant_nm_a ** 2,
                         self.thermal_time_constant_s, self.ambient_c])


def _factory(address: Addr) -> int:
    """A register's power-up value (``rx64.CONTROL_TABLE``)."""
    return REGISTER_AT[address].init


def factory_command(n: int, goal_rad=None) -> np.ndarray:
    """(n, len(COMMAND_FIELDS)): the RX-64's power-up registers (``rx64.CONTROL_TABLE``: torque
    off, margin 1, slope 32, punch 32, Torque Limit 100 %) with the goal at ``goal_rad``."""
    cmd = np.zeros((n, len(COMMAND_FIELDS)))
    cmd[:, C_GOAL] = 0.0 if goal_rad is None else goal_rad
    cmd[:, C_ENABLED] = _factory(Addr.TORQUE_ENABLE)
    cmd[:, C_LIMIT] = _factory(Addr.TORQUE_LIMIT) / LOAD_FULL_SCALE
    cmd[:, C_CW_MARGIN] = _factory(Addr.CW_COMPLIANCE_MARGIN) * POSITION_UNIT_RAD
    cmd[:, C_CCW_MARGIN] = _factory(Addr.CCW_COMPLIANCE_MARGIN) * POSITION_UNIT_RAD
    cmd[:, C_CW_SLOPE] = _factory(Addr.CW_COMPLIANCE_SLOPE) * POSITION_UNIT_RAD
    cmd[:, C_CCW_SLOPE] = _factory(Addr.CCW_COMPLIANCE_SLOPE) * POSITION_UNIT_RAD
    cmd[:, C_PUNCH] = _factory(Addr.PUNCH) / LOAD_FULL_SCALE
    return cmd


@njit(cache=True)
def servo_law(cmd, theta, omega, setpoint, was_enabled, state, par, dt, time_s):
    """One control step of every servo: returns nothing; writes the motor torque, temperature,
    saturation, angle, speed and time into ``state`` and advances ``setpoint``.

    ``par``: :meth:`ServoElectromechanics.packed`. ``theta``, ``omega``: shaft angle and speed.
    """
    stall, omega0, emf, heat_per_nm2, tau_th, ambient = par[0], par[1], par[2], par[3], \
        par[4], par[5]
    alpha = 1.0 - math.exp(-dt / tau_th)
    for i in range(cmd.shape[0]):
        enabled = cmd[i, C_ENABLED] > 0.5
        if enabled and not was_enabled[i]:
            setpoint[i] = theta[i]
        was_enabled[i] = enabled
        speed = cmd[i, C_SPEED]
        speed = omega0 if speed <= 0.0 else min(speed, omega0)
        step = speed * dt
        setpoint[i] += min(step, max(-step, cmd[i, C_GOAL] - setpoint[i]))
        error = setpoint[i] - theta[i]
        if error > 0.0:
            margin, slope = cmd[i, C_CCW_MARGIN], cmd[i, C_CCW_SLOPE]
        else:
            margin, slope = cmd[i, C_CW_MARGIN], cmd[i, C_CW_SLOPE]
        slope = max(slope, 1e-9)
        limit = min(1.0, max(0.0, cmd[i, C_LIMIT]))
        outside = abs(error) - margin
        demand = limit * outside / slope
        duty = 0.0
        if outside > 0.0 and limit > 0.0:
            duty = min(limit, max(cmd[i, C_PUNCH], demand))
            if error < 0.0:
                duty = -duty
        tau = stall * duty - emf * omega[i] if enabled else 0.0
        if enabled and limit > 0.0 and demand > limit:
            state[i, S_SATURATED] += dt
        else:
            state[i, S_SATURATED] = 0.0
        state[i, S_TORQUE] = tau
        target = ambient + heat_per_nm2 * tau * tau
        state[i, S_TEMPERATURE] += (target - state[i, S_TEMPERATURE]) * alpha
        state[i, S_POSITION] = theta[i]
        state[i, S_VELOCITY] = omega[i]
        state[i, S_TIME] = time_s


@njit(cache=True)
def drive_joints(qpos, qvel, qpos_index, dof_index, sign, zero_rad, cmd, setpoint, was_enabled,
                 state, par, dt, time_s, ctrl, actuator_index, theta, omega):
    """:func:`servo_law` on the joints of a MuJoCo state: the shafts' angle and speed from
    ``qpos``/``qvel`` (servo = ``sign`` joint + ``zero_rad``), the joint torque (motor plus the
    command's external load, joint frame) into ``ctrl``. ``theta``, ``omega``: scratch."""
    for i in range(cmd.shape[0]):
        theta[i] = sign[i] * qpos[qpos_index[i]] + zero_rad[i]
        omega[i] = sign[i] * qvel[dof_index[i]]
    servo_law(cmd, theta, omega, setpoint, was_enabled, state, par, dt, time_s)
    for i in range(cmd.shape[0]):
        ctrl[actuator_index[i]] = sign[i] * (state[i, S_TORQUE] + cmd[i, C_EXTERNAL])


class ServoBank:
    """``n`` servos' firmware state (setpoint, enable edge) around :func:`servo_law`.

    ``command`` and ``state`` are (n, fields) arrays in the port's layouts; pass the port's own
    blocks to share them with the mock bus without a copy.
    """

    def __init__(self, em: ServoElectromechanics, position_rad, *, command=None, state=None):
        position = np.asarray(position_rad, dtype=float)
        n = len(position)
        self.em = em
        self.par = em.packed()
        self.command = factory_command(n, position) if command is None else command
        self.state = np.zeros((n, len(STATE_FIELDS))) if state is None else state
        self.state[:, S_TEMPERATURE] = em.ambient_c
        self.state[:, S_POSITION] = position
        self.setpoint_rad = position.copy()
        self.was_enabled = np.zeros(n, dtype=np.bool_)

    def torque(self, theta_rad, omega_rad_s, dt_s: float, time_s: float = 0.0) -> np.ndarray:
        """Run one step of the law; the motor torque on each shaft (a view of ``state``)."""
        servo_law(self.command, theta_rad, omega_rad_s, self.setpoint_rad, self.was_enabled,
                  self.state, self.par, dt_s, time_s)
        return self.state[:, S_TORQUE]

    @property
    def torque_nm(self) -> np.ndarray:
        return self.state[:, S_TORQUE]

    @property
    def temperature_c(self) -> np.ndarray:
        return self.state[:, S_TEMPERATURE]

    @property
    def saturated_s(self) -> np.ndarray:
        return self.state[:, S_SATURATED]

    @property
    def external_torque_nm(self) -> np.ndarray:
        return self.command[:, C_EXTERNAL]

    def column(self, field: str) -> np.ndarray:
        return self.command[:, _C[field]]
