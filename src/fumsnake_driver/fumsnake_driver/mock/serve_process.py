"""The mock bus served from a child process: the emulated servos share no GIL with rclpy.

:class:`MockBusProcess` (in the ``mock_bus`` node's process) starts :func:`run_mock_bus` in a
child process (``spawn``: a fresh interpreter, no DDS threads) that owns the
:class:`~fumsnake_driver.mock.emulated_bus.MockBus`, its
:class:`~fumsnake_driver.mock.pty_server.PtyServer` and the external loads. In the node's
process the serving thread waited for the GIL behind the ROS executor and DDS callbacks at every
wake-up: a status packet then left up to a few hundred microseconds after its wire time (p90
~100 us, p97 ~230 us measured), where a real servo answers on time whatever the host does. This
is the same split as the driver's bus loop
(:mod:`fumsnake_driver.bus_process`). Two one-way pipes carry tuples:

node -> server
    ``('faults', Faults, supply_voltage_v)``, ``('present', bool)``, ``('snapshot', seq)``,
    ``('stop',)``.
server -> node
    ``('started', pty name)`` or ``('failed', text)`` once, ``('goal_writes', [GoalWrite])``
    every :data:`REPORT_PERIOD_S`, ``('status', dict)`` likewise, ``('snapshot', seq, dict)``
    (registers of every servo, after the goal writes before it), ``('stopped',)`` last.

The server ignores SIGINT/SIGTERM (the node's process group gets them; the node stops it) and
ends on ``('stop',)`` or when the node's end of the pipe closes. No rclpy here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import logging
import signal
import sys
import threading
import time

from fumsnake_description.robot_config import RobotConfig
from fumsnake_driver import rx64
from fumsnake_driver.mock.emulated_bus import Faults, MockBus
from fumsnake_driver.mock.emulated_servo import ServoPhysics
from fumsnake_driver.mock.ground_truth import GoalWrite
from fumsnake_driver.mock.loads import servo_torques
from fumsnake_driver.mock.plant_link import PlantLink
from fumsnake_driver.mock.pty_server import PtyServer
from fumsnake_nodekit.child_process import ChildProcess
from fumsnake_nodekit.os_scheduling import (
    ANY_CPU,
    GIL_SWITCH_INTERVAL_S,
    keep_threads_off_cpu,
    set_thread_nice,
)
from fumsnake_nodekit.plant_port import wait_and_attach

_LOG = logging.getLogger('fumsnake_driver.mock')
#: Period of the external-load update, s.
LOAD_PERIOD_S = 0.02
#: Period of the goal-write batches and status reports to the node, s.
REPORT_PERIOD_S = 0.1
#: How long the node waits for the server to answer a snapshot or stop, s.
REPLY_TIMEOUT_S = 5.0
#: How long the node waits for the server process to start (a fresh interpreter importing
#: numpy and the servo law): a launch starts nine nodes at once, and on a busy 2-core host the
#: child took more than 5 s (the soak saw mock_bus exit with "did not start within 5.0 s").
#: The plant waits as long for its own process. 30 s were not enough either on a host at load
#: 30-50 (several whole simulated robots and test suites on 2 cores): the soak's mock_bus and
#: plant exited at start, and nothing of the servo bus could be judged.
START_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class MockBusSpec:
    """Everything the serving process needs to build the bus."""

    config: RobotConfig
    servo_ids: tuple[int, ...]
    link_path: str
    baud: int = 1_000_000
    wire_timing: bool = True
    physics: ServoPhysics = field(default_factory=ServoPhysics)
    seed: int = 0
    initial_positions: dict = field(default_factory=dict)
    nice: int = 0
    cpu: int = ANY_CPU
    #: port file of the simulated robot's plant ('' = each servo's own physics, gravity loads)
    plant_port: str = ''
    #: load an ``overload_ids`` servo is forced with, as a multiple of its stall torque
    overload_factor: float = 1.5


def plant_link(spec: MockBusSpec) -> PlantLink:
    """The servos of ``spec`` on the plant's port: each servo ID of the robot config at its
    joint's row (the plant's joint order). Raises ConfigError when there is no port."""
    port = wait_and_attach(spec.plant_port)
    joints = spec.config.joint_names
    if port.shape.n_servos != len(joints):
        raise ValueError(f'plant port {spec.plant_port} has {port.shape.n_servos} servos, the '
                         f'robot config {len(joints)}: plant and mock bus need the same robot')
    rows = {s.id: joints.index(s.joint) for s in spec.config.servos if s.id in spec.servo_ids}
    return PlantLink(port, rows, overload_factor=spec.overload_factor)


class _Server:
    """The child's side: the bus, its pty, the loads, the pipe to the node."""

    def __init__(self, spec: MockBusSpec, rx, tx):
        self.spec = spec
        self.rx, self.tx = rx, tx
        self.plant = plant_link(spec) if spec.plant_port else None
        self.bus = MockBus(list(spec.servo_ids), baud=spec.baud, wire_timing=spec.wire_timing,
                           physics=spec.physics, seed=spec.seed,
                           initial_positions=spec.initial_positions, plant=self.plant)
        self.server = PtyServer(self.bus, spec.link_path, nice=spec.nice, cpu=spec.cpu)
        self.load_source = 'gravity' if self.plant is None else 'plant'
        self.stopped = False

    def handle(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == 'faults':
            faults, volts = msg[1], msg[2]
            self.bus.set_faults(faults)
            for servo in self.bus.servos:
                servo.supply_voltage_v = volts
        elif kind == 'present':
            self.server.set_present(msg[1])
        elif kind == 'snapshot':
            self.tx.send(('goal_writes', self.bus.take_goal_writes()))
            self.tx.send(('snapshot', msg[1], self.snapshot()))
        elif kind == 'stop':
            self.stopped = True

    def update_loads(self) -> None:
        """Without a plant: the gravity-only load at the servos' positions."""
        if self.plant is None:
            positions = {s.id: s.position for s in self.bus.servos}
            self.bus.set_external_torques(servo_torques(self.spec.config, positions))

    def snapshot(self) -> dict:
        servos = self.bus.servos
        return {'present_position': {s.id: s.get(rx64.Addr.PRESENT_POSITION) for s in servos},
                'goal_position': {s.id: s.get(rx64.Addr.GOAL_POSITION) for s in servos},
                'torque_enable': {s.id: s.get(rx64.Addr.TORQUE_ENABLE) for s in servos},
                'torque_limit': {s.id: s.get(rx64.Addr.TORQUE_LIMIT) for s in servos}}

    def status(self) -> dict:
        return {'present': self.server.present, 'pty': self.server.slave_name,
                'stats': dict(vars(self.bus.stats)), 'thread_errors': self.server.errors,
                'last_thread_error': self.server.last_error, 'load_source': self.load_source,
                'plant_age_s': self.plant.age_s() if self.plant is not None else None}

    def run(self) -> None:
        next_load = next_report = time.monotonic()
        while not self.stopped:
            now = time.monotonic()
            if now >= next_load:
                next_load = now + LOAD_PERIOD_S
                self.update_loads()
            if now >= next_report:
                next_report = now + REPORT_PERIOD_S
                self.tx.send(('goal_writes', self.bus.take_goal_writes()))
                self.tx.send(('status', self.status()))
            if self.rx.poll(max(0.0, min(next_load, next_report) - time.monotonic())):
                self.handle(self.rx.recv())


def run_mock_bus(spec: MockBusSpec, faults: Faults, supply_voltage_v: float, present: bool,
                 rx, tx) -> None:
    """The serving process's main: serve until told to stop or the node's pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    logging.basicConfig(level=logging.WARNING, format='[mock_bus server] %(message)s')
    # This thread (loads, reports) shares the GIL with the serving thread: it must never keep
    # it long, and never while it waits for a CPU behind other processes' threads.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    # The server stays in the node's session (launched with the driver, one scheduling group:
    # see docs/driver.md); the niceness ranks its threads within it.
    if spec.nice and not set_thread_nice(spec.nice):
        _LOG.warning('cannot set the niceness of the mock bus server to %d (needs '
                     'CAP_SYS_NICE): it runs at normal priority', spec.nice)
    try:
        server = _Server(spec, rx, tx)
        server.handle(('faults', faults, supply_voltage_v))
        server.server.start()
        # the serving thread has its CPU (if pinned) to itself within this process
        keep_threads_off_cpu(spec.cpu, except_ids=(server.server.thread_id,))
        if not present:
            server.server.set_present(False)
    except Exception as exc:
        tx.send(('failed', f'{type(exc).__name__}: {exc}'))
        return
    try:
        tx.send(('started', server.server.slave_name))
        server.run()
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the node is gone
    finally:
        server.server.stop()  # the symlink goes with it
        if server.plant is not None:  # the servos lose power: a limp body in the plant
            server.plant.detach(spec.servo_ids)
        try:
            tx.send(('goal_writes', server.bus.take_goal_writes()))
            tx.send(('stopped',))
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass


class MockBusProcess(ChildProcess):
    """The node's handle on the serving process.

    Args:
        on_goal_writes: called (from a receiver thread) with each batch of goal writes.
        on_exit: called (from the receiver thread) with a text if the server dies.

    Raises:
        RuntimeError: the server did not start (its reason in the message).
    """

    def __init__(self, spec: MockBusSpec, faults: Faults, supply_voltage_v: float,
                 present: bool, *, on_goal_writes: Callable[[Sequence[GoalWrite]], None],
                 on_exit: Callable[[str], None]):
        self.spec = spec
        self._on_goal_writes = on_goal_writes
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._status: dict = {'present': present, 'pty': '', 'stats': {}, 'thread_errors': 0,
                              'last_thread_error': '',
                              'load_source': 'plant' if spec.plant_port else 'gravity',
                              'plant_age_s': None}
        self._snapshots: dict[int, dict] = {}
        self._seq = 0
        super().__init__(run_mock_bus, (spec, faults, supply_voltage_v, present),
                         name='mock bus server', on_message=self._on_message, on_exit=on_exit,
                         start_timeout_s=START_TIMEOUT_S)
        self._status['pty'] = self.info

    # -- inputs --------------------------------------------------------------------------------
    def set_faults(self, faults: Faults, supply_voltage_v: float) -> None:
        self.send(('faults', faults, supply_voltage_v))

    def set_present(self, present: bool) -> None:
        self.send(('present', present))

    # -- outputs -------------------------------------------------------------------------------
    @property
    def status(self) -> dict:
        """The server's last status report (present, pty, bus stats, thread errors, loads)."""
        with self._lock:
            return self._status

    def snapshot(self, timeout_s: float = REPLY_TIMEOUT_S) -> dict:
        """The registers of every servo now; the goal writes before it have been delivered to
        ``on_goal_writes`` when this returns. Raises TimeoutError."""
        with self._lock:
            self._seq += 1
            seq = self._seq
        self.send(('snapshot', seq))
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while seq not in self._snapshots:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.stopped.is_set():
                    raise TimeoutError('the mock bus server did not answer a snapshot request')
                self._changed.wait(min(remaining, 0.1))
            return self._snapshots.pop(seq)

    def _on_message(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == 'goal_writes':
            if msg[1]:
                self._on_goal_writes(msg[1])
        elif kind == 'status':
            with self._lock:
                self._status = msg[1]
        elif kind == 'snapshot':
            with self._changed:
                self._snapshots[msg[1]] = msg[2]
                self._changed.notify_all()

    def stop(self, timeout_s: float = REPLY_TIMEOUT_S) -> None:
        """Stop the server (its pty and symlink go) and wait for its last goal writes."""
        super().stop(timeout_s)
