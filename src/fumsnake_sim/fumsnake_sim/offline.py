"""The plant driven offline: a joint source commanded the way driver_node commands the servos.

No ROS, no wall clock, no serial bytes: every ``command_period_s`` the servos get the goal and
Moving Speed that ``driver_node`` would write for the source's sample (:class:`DriverLaw`), and
the plant steps. Deterministic, so tests, benchmarks and the comparison of the dynamics model
with the plant (``run_plant``, docs/dynamics.md "The model against the plant") run it as fast
as the machine allows. A *settled* start holds the source's ``t = 0`` pose with the servos on
for ``settle_s`` before the clock starts (as ``simulate`` settles the model), so a gait that
starts moving at once (Eq. 20) does not start from a body in the air.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fumsnake_sim.plant import Plant


@dataclass(frozen=True)
class DriverLaw:
    """What driver_node writes per command: the goal, and a Moving Speed of the commanded speed
    with a margin plus a catch-up on the measured error (its ``DriverSettings`` defaults,
    checked by the tests)."""

    speed_margin: float = 1.2
    tracking_gain_per_s: float = 8.0
    min_speed_rad_s: float = 0.3

    def speed(self, velocity_rad_s: np.ndarray, error_rad: np.ndarray,
              max_speed_rad_s: float) -> np.ndarray:
        speed = np.maximum(np.abs(velocity_rad_s) * self.speed_margin
                           + self.tracking_gain_per_s * np.abs(error_rad),
                           self.min_speed_rad_s)
        return np.minimum(speed, max_speed_rad_s)


@dataclass
class PlantRun:
    """Samples of an offline run, one per command (arrays over time, joint order)."""

    t: np.ndarray                 # (K,) s from the start of the source
    command_rad: np.ndarray       # (K, J) the source's positions
    position_rad: np.ndarray      # (K, J) the joints' true angles
    torque_nm: np.ndarray         # (K, J) what each servo delivers to its joint (joint frame)
    temperature_c: np.ndarray     # (K, J)
    tail_position_m: np.ndarray   # (K, 3) origin of link1, world
    centre_m: np.ndarray          # (K, 3) mean of the link centres, world
    contact_force_z_n: np.ndarray  # (K,) vertical contact force on the whole body, world


Source = Callable[[float], object]   # t -> an object with q, qd (joint order, rad, rad/s)


def start(plant: Plant, q_rad, *, settle_s: float, law: DriverLaw = DriverLaw()) -> None:
    """Torque on, holding the joint angles ``q_rad``, and ``settle_s`` of settling."""
    plant.set_command('torque_enabled', 1.0)
    plant.set_command('goal_rad', plant.sign * np.asarray(q_rad, dtype=float) + plant.zero_rad)
    plant.set_command('speed_rad_s', law.min_speed_rad_s)
    if settle_s > 0:
        plant.step(round(settle_s / plant.dt_s))


def command(plant: Plant, q_rad, qd_rad_s, *, law: DriverLaw = DriverLaw()) -> None:
    """Write what driver_node writes for one command: goal and Moving Speed of every servo."""
    goal = plant.sign * np.asarray(q_rad, dtype=float) + plant.zero_rad
    plant.set_command('goal_rad', goal)
    plant.set_command('speed_rad_s', law.speed(np.asarray(qd_rad_s, dtype=float),
                                               goal - plant.servo_angle(),
                                               plant.em.no_load_speed_rad_s))


def run(plant: Plant, source: Source, duration_s: float, *, command_period_s: float = 0.01,
        settle_s: float = 2.0, law: DriverLaw = DriverLaw()) -> PlantRun:
    """Drive ``plant`` with ``source`` for ``duration_s`` (after a settled start)."""
    steps = max(1, round(command_period_s / plant.dt_s))
    start(plant, source(0.0).q, settle_s=settle_s, law=law)
    rows = []
    n = round(duration_s / command_period_s)
    for k in range(n + 1):
        t = k * command_period_s
        sample = source(t)
        q = np.asarray(sample.q, dtype=float)
        command(plant, q, sample.qd, law=law)
        origins, rotations = plant.link_frames()
        centres = origins + plant.half_length_m * rotations[:, :, 0]
        wrenches = plant.contact_wrenches()
        force_z = float(np.einsum('kj,kj->k', rotations[:, 2, :], wrenches[:, :3]).sum())
        rows.append((t, q, plant.joint_positions(), plant.joint_torques(),
                     plant.servos.temperature_c.copy(), origins[0].copy(),
                     centres.mean(axis=0), force_z))
        if k < n:
            plant.step(steps)
    cols = list(zip(*rows, strict=True))
    return PlantRun(np.array(cols[0]), np.array(cols[1]), np.array(cols[2]), np.array(cols[3]),
                    np.array(cols[4]), np.array(cols[5]), np.array(cols[6]), np.array(cols[7]))
