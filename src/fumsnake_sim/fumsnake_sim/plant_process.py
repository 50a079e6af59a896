"""The plant stepped in real time in a process of its own, behind its port file.

:class:`PlantProcess` (in the ``plant`` node's process) starts :func:`run_plant` in a child
process (``spawn``: a fresh interpreter with no DDS threads, so the physics shares no GIL with
rclpy). The child builds the :class:`~fumsnake_sim.plant.Plant` on the port's servo blocks (the
mock bus reads and writes them directly), and every :data:`TICK_S` advances it to the wall clock
(times ``real_time_factor``), writes the link sensing (contacts, IR ranges) every
``sensing_period_s`` and the ground truth every ``truth_period_s``, and beats the port's
heartbeat. Falling more than :data:`MAX_LAG_S` behind (a stalled machine), it slips: the lost
time is counted, never raced through.

Pipes: node -> child ``('stop',)``; child -> node ``('started', info)`` or ``('failed', text)``
once, then ``('status', dict)`` every :data:`STATUS_PERIOD_S`, ``('stopped',)`` last. No rclpy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import logging
import os
import signal
import threading
import time

import numpy as np

from fumsnake_description.robot_config import load_robot_config
from fumsnake_nodekit.child_process import ChildProcess
from fumsnake_nodekit.plant_port import PlantPort, PortShape
from fumsnake_sim.plant import Plant
from fumsnake_sim.scene_file import load_world_and_mounts
from fumsnake_sim.servo import factory_command

_LOG = logging.getLogger('fumsnake_sim.plant')
#: Wall-clock period of the stepping loop, s (the servos' law runs at every physics step).
TICK_S = 0.002
#: Behind the wall clock by more than this, the plant slips instead of catching up, s.
MAX_LAG_S = 0.05
STATUS_PERIOD_S = 1.0
#: Default niceness of the stepping thread (the mock bus's serving thread runs at the same).
PLANT_NICE = -10
#: How long the node waits for its stepping process to start (as long as the mock bus waits for
#: its server: fumsnake_driver.mock.serve_process.START_TIMEOUT_S), s.
REPLY_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class PlantSpec:
    """Everything the plant process needs (files by path or installed name)."""

    robot_config: str
    port_path: str
    scene: str = ''
    sensors_config: str = ''
    real_time_factor: float = 1.0
    #: the contacts under the load cells (the boards are polled at 100 Hz)
    sensing_period_s: float = 0.01
    #: the IR rays: as often as the boards are polled, so a poll's ranges are at most this old
    #: (a beam sweeping a wall at 0.6 m/s moves its range 6 mm in 10 ms)
    ir_period_s: float = 0.01
    #: the ground truth (published at 25 Hz by default)
    truth_period_s: float = 0.02
    settle_s: float = 0.5
    #: niceness of the stepping thread: the world runs on time whatever the host does (as the
    #: mock servos answer on time); below 0 needs CAP_SYS_NICE, else a warning
    nice: int = PLANT_NICE


class PlantRunner:
    """The child's loop around the plant and its port (also used in-process by tests)."""

    def __init__(self, spec: PlantSpec):
        self.spec = spec
        robot = load_robot_config(spec.robot_config or None)
        world, mounts, ir_max = load_world_and_mounts(robot, spec.scene, spec.sensors_config)
        n_ir = len(mounts.ir)
        self.port = PlantPort.create(spec.port_path,
                                     PortShape(len(robot.joint_names), robot.links.count, n_ir))
        self.plant = Plant(robot, world=world, mounts=mounts, ir_max_range_m=ir_max,
                           command=self.port.command, state=self.port.state)
        # the power-up registers until a mock bus attaches (torque off: a limp body)
        self.port.command[:] = factory_command(self.plant.n_servos, self.plant.servo_angle())
        self.slipped_s = 0.0
        self.overruns = 0
        self.step_cpu_s = 0.0
        self._sense_every = max(1, round(spec.sensing_period_s / self.plant.dt_s))
        self._ir_every = max(1, round(spec.ir_period_s / self.plant.dt_s))
        self._truth_every = max(1, round(spec.truth_period_s / self.plant.dt_s))
        self.plant.step(max(0, round(spec.settle_s / self.plant.dt_s)))
        self.write_sensing()
        self.write_truth()
        self.port.set_header(running=1.0)

    def write_sensing(self, *, rays: bool = True) -> None:
        port = self.port
        self.plant.pack_contacts(port.n_contacts, port.contacts, port.contact_wrench)
        if rays:
            port.ir_range_m[:] = self.plant.ir_ranges()
        port.set_header(sensing_wall_s=time.monotonic())

    def write_truth(self) -> None:
        plant, port = self.plant, self.port
        origins, rotations = plant.link_frames()
        port.link_pose[:, :3] = origins
        port.link_pose[:, 3:] = plant.data.xquat[plant._link_body]
        port.link_twist[:] = plant.link_twists()
        port.joint_position_rad[:] = plant.joint_positions()
        port.joint_velocity_rad_s[:] = plant.joint_velocities()
        port.joint_torque_nm[:] = plant.joint_torques()
        port.set_header(truth_wall_s=time.monotonic())

    def advance(self, n_steps: int) -> None:
        """``n_steps`` physics steps with the sensing and truth written on their schedules."""
        plant = self.plant
        start = time.process_time()
        left = n_steps
        while left:
            # to the next sensing or truth write (a multiple of its period), at most what is left
            due = min(self._sense_every - plant.steps % self._sense_every,
                      self._truth_every - plant.steps % self._truth_every, left)
            plant.step(due)
            left -= due
            if plant.steps % self._sense_every == 0:
                self.write_sensing(rays=plant.steps % self._ir_every == 0)
            if plant.steps % self._truth_every == 0:
                self.write_truth()
        self.step_cpu_s += time.process_time() - start
        self.port.set_header(sim_time_s=plant.time_s, heartbeat_s=time.monotonic(),
                             steps=plant.steps)

    def status(self) -> dict:
        plant = self.plant
        return {'sim_time_s': plant.time_s, 'steps': plant.steps, 'slipped_s': self.slipped_s,
                'overruns': self.overruns, 'step_cpu_s': self.step_cpu_s,
                'temperature_c': plant.servos.temperature_c.tolist(),
                'saturated_s': plant.servos.saturated_s.tolist(),
                'contact_force_z_n': float(np.sum(self.port.contact_wrench[:, 2])),
                'attached': int(np.sum(self.port.command_column('attached') > 0.5))}

    def run(self, should_stop: Callable[[], bool], report: Callable[[dict], None]) -> None:
        """Step in real time until ``should_stop()``; ``report(status)`` every second."""
        dt = self.plant.dt_s
        rate = self.spec.real_time_factor
        wall0, sim0 = time.monotonic(), self.plant.time_s
        next_status = wall0 + STATUS_PERIOD_S
        while not should_stop():
            now = time.monotonic()
            target = sim0 + (now - wall0) * rate
            lag = target - self.plant.time_s
            if lag > MAX_LAG_S * rate:
                slip = lag - dt
                self.slipped_s += slip
                self.overruns += 1
                sim0 -= slip
                lag = dt
            steps = int(lag / dt + 1e-9)
            if steps:
                self.advance(steps)
            if now >= next_status:
                next_status = now + STATUS_PERIOD_S
                report(self.status())
            time.sleep(max(0.0, TICK_S - (time.monotonic() - now)))

    def close(self) -> None:
        self.port.set_header(running=0.0)
        self.port.close()


def run_plant(spec: PlantSpec, rx, tx) -> None:
    """The plant process's main: run until told to stop or the node's pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    logging.basicConfig(level=logging.WARNING, format='[plant] %(message)s')
    if spec.nice and not _set_nice(spec.nice):
        _LOG.warning("cannot set the plant's niceness to %d (needs CAP_SYS_NICE): it runs at "
                     'normal priority and may fall behind on a busy host', spec.nice)
    try:
        runner = PlantRunner(spec)
    except Exception as exc:  # process top level: the reason goes to the node
        tx.send(('failed', f'{type(exc).__name__}: {exc}'))
        return
    stop = threading.Event()

    def listen():
        try:
            while not stop.is_set():
                if rx.poll(0.1) and rx.recv()[0] == 'stop':
                    break
        except (EOFError, OSError):
            pass
        stop.set()

    threading.Thread(target=listen, name='plant-rx', daemon=True).start()
    try:
        tx.send(('started', {'port': str(runner.port.path), 'dt_s': runner.plant.dt_s,
                             'mass_kg': runner.plant.total_mass_kg(),
                             'n_servos': runner.plant.n_servos}))
        runner.run(stop.is_set, lambda status: tx.send(('status', status)))
    except (BrokenPipeError, ConnectionResetError, OSError):
        pass
    finally:
        runner.close()
        try:
            tx.send(('stopped',))
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass


def _set_nice(nice: int) -> bool:
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except OSError:
        return False
    return True


class PlantProcess(ChildProcess):
    """The node's handle on the plant process (its status reports as :attr:`status`).

    Raises:
        RuntimeError: the plant did not start (its reason in the message).
    """

    def __init__(self, spec: PlantSpec, *, on_exit: Callable[[str], None]):
        self.spec = spec
        self._lock = threading.Lock()
        self._status: dict = {}
        super().__init__(run_plant, (spec,), name='plant process', on_message=self._on_status,
                         on_exit=on_exit, start_timeout_s=REPLY_TIMEOUT_S)

    def _on_status(self, msg: tuple) -> None:
        if msg[0] == 'status':
            with self._lock:
                self._status = msg[1]

    @property
    def status(self) -> dict:
        with self._lock:
            return dict(self._status)
