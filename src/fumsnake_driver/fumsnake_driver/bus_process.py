"""The driver's bus loop in a child process: no thread of the node competes with it for the GIL.

:class:`BusProcess` (in the node's process) starts :func:`run_bus_loop` in a child process
(``spawn``: a fresh interpreter, no rclpy, no DDS threads) that owns the
:class:`~fumsnake_driver.controller.Controller` and its serial port and cycles as fast as
``loop_rate_hz`` (or the bus) allows. An executor callback of the node costs ~0.5 ms of Python
(a 100 Hz command stream); in the same process, every status packet that arrived during one
waited for the GIL. The two processes talk through two one-way pipes, in tuples:

node -> bus loop
    ``('command', names, positions, velocities, stamp_s)`` (already validated by the node),
    ``('hold',)`` (forget the command: the node refuses the topic's commands),
    ``('torque', enabled, seq)``, ``('stop',)``.
bus loop -> node
    ``('sample', JointSample)`` at most at the publish rate (a
    :class:`~fumsnake_nodekit.pacing.RateGate`), ``('health', BusHealth)`` every
    ``health_period_s`` and at once when a servo's jam was found or cleared,
    ``('applied', seq)`` after the cycle whose start sent a torque request,
    ``('error', text)`` when the controller's last error changes ('' once it clears),
    ``('failed', text)`` for an unexpected exception in a cycle (the loop goes on),
    ``('warning', text)`` (e.g. its priority could not be raised).

The loop reads its inputs once per cycle (non-blocking ``poll``), at most
:data:`MAX_INPUTS_PER_CYCLE` of them, so a flood of commands delays a cycle by a bounded
amount and never stops the loop (only the latest command counts). It ignores SIGINT/SIGTERM
(the node's process group gets them; the node decides) and ends on ``('stop',)`` or when the
node's end of the pipe closes (the node died): either way it torques every servo off and closes
the port. If the child dies, the node reports it and starts a new one. No rclpy here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
from dataclasses import dataclass
import logging
import math
import multiprocessing
import os
import signal
import threading
import time
from typing import TYPE_CHECKING

from fumsnake_description.robot_config import RobotConfig
from fumsnake_driver.bus import Rx64Bus
from fumsnake_driver.channel import JointSample
from fumsnake_driver.commands import REJECT_KINDS, validate_command
from fumsnake_driver.controller import Controller
from fumsnake_driver.errors import CommandRejectedError
from fumsnake_driver.health import BusHealth
from fumsnake_nodekit.os_scheduling import (
    ANY_CPU,
    TIMER_SLACK_NS,
    check_cpu,
    set_group_nice,
    set_thread_cpu,
    set_thread_nice,
    set_timer_slack,
)
from fumsnake_nodekit.pacing import RateGate
from fumsnake_nodekit.startup import STARTUP_TIMEOUT_S, Startup

if TYPE_CHECKING:  # the schemas' module imports this one
    from fumsnake_driver.parameters import DriverSettings

_LOG = logging.getLogger('fumsnake_driver.bus_process')
#: Niceness of the bus loop process: it runs ahead of the node's other work and of other
#: processes when a status packet wakes it (on the robot: the camera and sensor nodes).
BUS_LOOP_NICE = -10
#: A child that died is restarted after this long, s.
RESTART_DELAY_S = 1.0
#: How long stop() waits for the child to torque off and exit before it is terminated, s.
STOP_TIMEOUT_S = 3.0
#: Inputs the loop takes before a cycle at most (a command costs it ~20 µs: validated again,
#: stored); the rest wait for the next cycle. The node sends at most what its executor takes
#: off the topic (a few thousand a second), so the pipe never fills.
MAX_INPUTS_PER_CYCLE = 64


@dataclass(frozen=True)
class BusLoopSettings:
    """What the bus loop needs besides the robot config and the driver settings."""

    port: str
    baud: int
    reply_timeout_s: float = 0.01
    publish_period_s: float = 0.01
    health_period_s: float = 0.5
    nice: int = BUS_LOOP_NICE
    #: CPU the loop is pinned to (:data:`~fumsnake_nodekit.os_scheduling.ANY_CPU`: not pinned).
    cpu: int = ANY_CPU
    #: Leave the node's session for one of its own, whose scheduling group (Linux autogroup)
    #: gets ``nice`` (:func:`~fumsnake_nodekit.os_scheduling.set_group_nice`). Off: the loop stays
    #: in the session it was launched in, and ``nice`` ranks it among that session's threads.
    own_session: bool = False
    #: never connected for this long since the node started: ERROR (before: WARN connecting)
    startup_timeout_s: float = STARTUP_TIMEOUT_S

    def __post_init__(self):
        if not -20 <= self.nice <= 19:
            raise ValueError(f'nice must be -20..19, got {self.nice}')
        check_cpu(self.cpu)
        for name in ('reply_timeout_s', 'publish_period_s', 'health_period_s',
                     'startup_timeout_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be > 0, got {value}')


def make_controller(config: RobotConfig, settings: DriverSettings,
                    loop: BusLoopSettings) -> Controller:
    return Controller(config, settings,
                      Rx64Bus(loop.port, loop.baud, reply_timeout_s=loop.reply_timeout_s))


class _Loop:
    """The child's side: inputs, one cycle, outputs."""

    def __init__(self, ctrl: Controller, loop: BusLoopSettings, rx, tx):
        self.ctrl = ctrl
        self.loop = loop
        self.rx, self.tx = rx, tx
        self.period_s = (1.0 / ctrl.settings.loop_rate_hz if ctrl.settings.loop_rate_hz > 0
                         else 0.0)
        self.torque_seq = self.applied_seq = 0
        self.publish_gate = RateGate(1.0 / loop.publish_period_s)
        self.next_health_s = 0.0
        self.last_stamp: float | None = None
        self.last_error = ''
        self.stopped = False
        self.reported = False

    def take_input(self) -> None:
        msg = self.rx.recv()
        kind = msg[0]
        if kind == 'command':
            try:
                self.ctrl.submit_command(*msg[1:])
            except CommandRejectedError:
                pass  # validated by the node already; counted by the controller
        elif kind == 'hold':
            self.ctrl.drop_command()
        elif kind == 'torque':
            self.ctrl.request_torque(msg[1])
            self.torque_seq = msg[2]
        elif kind == 'stop':
            self.stopped = True

    def wait(self, timeout_s: float) -> None:
        """Take inputs until ``timeout_s`` has passed (0: only what is there, at most
        :data:`MAX_INPUTS_PER_CYCLE`)."""
        end = time.monotonic() + timeout_s
        taken = 0
        while not self.stopped:
            remaining = end - time.monotonic()
            if remaining <= 0 and taken >= MAX_INPUTS_PER_CYCLE:
                return
            if not self.rx.poll(max(remaining, 0.0)):
                return
            self.take_input()
            taken += 1

    def run(self) -> None:
        while not self.stopped:
            self.wait(0.0)
            if self.stopped:
                return
            # the cycle's time is taken after its inputs: the goal guard's time between two
            # goals is the time between two SYNC_WRITEs
            start = time.monotonic()
            self.reported = False
            try:
                # the previous cycle's outputs go out while this cycle's first reply is on the
                # wire (or after the cycle, if it did not get that far)
                self.ctrl.cycle(start, while_waiting=self.report)
            except Exception as exc:  # top level of the bus loop: report, keep going
                self.tx.send(('failed', f'{type(exc).__name__}: {exc}'))
                self.wait(0.1)
                continue
            self.acknowledge_torque()
            if not self.reported or self.period_s:
                # flat out, this cycle's outputs go out in the next one's first wire wait (a
                # few ms later); rate-limited, now: the wait to the next cycle is idle anyway
                self.report()
            if not self.ctrl.connected:
                self.wait(0.02)
            elif self.period_s:
                self.wait(self.period_s - (time.monotonic() - start))

    def acknowledge_torque(self) -> None:
        """After a cycle: the torque request taken at its start went out before the cycle's
        READs, so on a working bus the servos have had it by now (the bus is in order; the
        broadcast itself has no reply)."""
        ctrl = self.ctrl
        if (self.applied_seq != self.torque_seq and ctrl.connected
                and not ctrl.torque_request_pending()):
            self.applied_seq = self.torque_seq
            self.tx.send(('applied', self.applied_seq))

    def report(self) -> None:
        """Outputs: the latest sample, errors, health."""
        self.reported = True
        now_s = time.monotonic()
        ctrl = self.ctrl
        sample = ctrl.latest_sample()
        if (sample is not None and sample.stamp_s != self.last_stamp
                and self.publish_gate.due(now_s)):
            self.last_stamp = sample.stamp_s
            self.tx.send(('sample', sample))
        if ctrl.last_error != self.last_error:
            self.last_error = ctrl.last_error
            self.tx.send(('error', self.last_error))
        if now_s >= self.next_health_s or ctrl.jam_changed:
            # a jam found or cleared goes out at once (the node reports it at once)
            ctrl.jam_changed = False
            self.next_health_s = now_s + self.loop.health_period_s
            self.tx.send(('health', ctrl.health(now_s)))


def run_bus_loop(config: RobotConfig, settings: DriverSettings, loop: BusLoopSettings,
                 rx, tx) -> None:
    """The child process's main: cycle until told to stop or the node's pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    set_timer_slack(TIMER_SLACK_NS)  # select() and sleep timeouts to the microsecond
    group_ok = set_group_nice(loop.nice) if loop.own_session else True
    if not (group_ok and set_thread_nice(loop.nice)):
        tx.send(('warning', f'cannot set the niceness of the bus loop to {loop.nice} (needs '
                            'CAP_SYS_NICE): it runs at normal priority'))
    if not set_thread_cpu(loop.cpu):
        tx.send(('warning', f'cannot pin the bus loop to CPU {loop.cpu} (refused by the system; '
                            f'the machine has {os.cpu_count()} CPUs): it is not pinned'))
    ctrl = make_controller(config, settings, loop)
    try:
        _Loop(ctrl, loop, rx, tx).run()
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the node is gone
    finally:
        ctrl.shutdown()  # torque off, port closed


class BusProcess:
    """The node's handle on the bus loop: inputs out, samples and health in.

    Args:
        on_sample: called (from a receiver thread) with each :class:`JointSample`.
        on_event: called (from a receiver thread) with ``(kind, text)`` for ``'error'`` (the
            bus's last error changed; '' when it cleared), ``'failed'`` (an exception in a
            cycle), ``'exited'`` (the child died; a new one is started), ``'warning'`` and
            ``'jam'`` (the jammed servos changed; the text names them, '' for none).
    """

    def __init__(self, config: RobotConfig, settings: DriverSettings, loop: BusLoopSettings, *,
                 on_sample: Callable[[JointSample], None],
                 on_event: Callable[[str, str], None]):
        self.config = config
        self.settings = settings
        self.loop = loop
        self.joint_names = config.joint_names
        self._on_sample = on_sample
        self._on_event = on_event
        self._ctx = multiprocessing.get_context('spawn')
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        # health until the child's first report (validates the config here, in the node)
        self._health = make_controller(config, settings, loop).health(time.monotonic())
        #: the node's start: connecting until the bus loop first reports a connected bus (a
        #: restarted loop does not start connecting again: its bus was up before)
        self.startup = Startup(time.monotonic(), loop.startup_timeout_s)
        self._health_s: float | None = None
        self.rejected = dict.fromkeys(REJECT_KINDS, 0)
        self.failures = 0
        self.last_failure = ''
        self._torque_seq = 0
        self._applied_seq = 0
        self._torque_wanted = settings.torque_on_start
        self._stopping = False
        self._proc = self._tx = self._rx = None
        self._start_child()
        self._receiver = threading.Thread(target=self._receive, name='rx64-bus-rx', daemon=True)
        self._receiver.start()

    # -- child lifecycle -----------------------------------------------------------------------
    def _start_child(self) -> None:
        to_child_rx, to_child_tx = self._ctx.Pipe(duplex=False)
        from_child_rx, from_child_tx = self._ctx.Pipe(duplex=False)
        with self._lock:
            # a restarted loop starts with the torque last asked for, not torque_on_start
            settings = dataclasses.replace(self.settings, torque_on_start=self._torque_wanted)
        proc = self._ctx.Process(target=run_bus_loop, name='rx64-bus', daemon=True,
                                 args=(self.config, settings, self.loop, to_child_rx,
                                       from_child_tx))
        proc.start()
        to_child_rx.close()  # the child's ends: EOF on ours when the child dies
        from_child_tx.close()
        with self._lock:
            self._proc, self._tx, self._rx = proc, to_child_tx, from_child_rx
            if self._torque_seq != self._applied_seq:  # lost with the old loop: ask again
                self._send(('torque', self._torque_wanted, self._torque_seq))

    def _send(self, msg: tuple) -> None:
        """Send to the child (caller holds the lock); a dead child is noticed by the receiver."""
        try:
            self._tx.send(msg)
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass

    def _receive(self) -> None:
        while True:
            rx = self._rx
            try:
                msg = rx.recv()
            except (EOFError, OSError):
                if self._stopping:
                    return
                self._proc.join(timeout=1.0)
                text = f'bus process exited (code {self._proc.exitcode}); restarting'
                with self._lock:
                    self.failures += 1
                    self.last_failure = text
                rx.close()
                self._on_event('exited', text)
                time.sleep(RESTART_DELAY_S)
                if self._stopping:
                    return
                self._start_child()
                continue
            try:
                self._dispatch(msg)
            except Exception:  # thread top level: log, keep receiving
                _LOG.exception('bus process message %r failed', msg[0])

    def _dispatch(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == 'sample':
            self._on_sample(msg[1])
        elif kind == 'health':
            with self._lock:
                before = self._health
                self._health, self._health_s = msg[1], time.monotonic()
                if msg[1].connected:
                    self.startup.up(self._health_s)
            if [s.stuck for s in before.servos] != [s.stuck for s in msg[1].servos]:
                self._on_event('jam', ', '.join(f'servo {s.id} ({s.joint})'
                                                for s in msg[1].servos if s.stuck))
        elif kind == 'applied':
            with self._changed:
                self._applied_seq = max(self._applied_seq, msg[1])
                self._changed.notify_all()
        elif kind == 'failed':
            with self._lock:
                self.failures += 1
                self.last_failure = msg[1]
            self._on_event(kind, msg[1])
        elif kind in ('error', 'warning'):
            self._on_event(kind, msg[1])

    def stop(self) -> None:
        """Stop the loop (it torques off and closes the port) and wait for it."""
        with self._lock:
            self._stopping = True
            self._send(('stop',))
        proc = self._proc
        proc.join(timeout=STOP_TIMEOUT_S)
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout=1.0)
        self._receiver.join(timeout=2.0)
        with self._lock:
            self._tx.close()

    # -- inputs --------------------------------------------------------------------------------
    def submit_command(self, names: Sequence[str], positions: Sequence[float],
                       velocities: Sequence[float], now_s: float) -> None:
        """Validate (raises CommandRejectedError, counted) and pass on a joint command."""
        try:
            command = validate_command(self.joint_names, names, positions, velocities)
        except CommandRejectedError as exc:
            self.reject(exc.kind)
            raise
        with self._lock:
            self._send(('command', self.joint_names, command.positions, command.velocities,
                        now_s))

    def reject(self, kind: str) -> None:
        """Count a command refused here (``kind``: one of REJECT_KINDS, e.g. 'points' for a
        trajectory without exactly one point, checked by the node)."""
        if kind not in self.rejected:
            raise ValueError(f'unknown rejection kind {kind!r}; one of {REJECT_KINDS}')
        with self._lock:
            self.rejected[kind] += 1

    def hold(self) -> None:
        """Hold: the loop forgets its command until the next one (the node refuses the
        topic's commands)."""
        with self._lock:
            self._send(('hold',))

    def request_torque(self, enabled: bool) -> None:
        with self._lock:
            self._torque_seq += 1
            self._torque_wanted = enabled
            self._send(('torque', enabled, self._torque_seq))

    def wait_applied(self, timeout_s: float) -> bool:
        """Whether the last torque request went out on the bus within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self._applied_seq < self._torque_seq:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(remaining)
            return True

    # -- outputs -------------------------------------------------------------------------------
    def health(self, now_s: float) -> BusHealth:
        """The bus loop's latest :meth:`Controller.health`, with the node's rejected commands
        (per kind and in total) and the torque it last asked for; marked stale (disconnected)
        when the loop has not reported for three health periods, else aged to ``now_s``."""
        with self._lock:
            health, health_s = self._health, self._health_s
            rejected = dict(self.rejected)
            torque_wanted = self._torque_wanted
        health = dataclasses.replace(health, counters=health.counters.with_rejected(rejected),
                                     torque_wanted=torque_wanted)
        if health_s is None:
            return health
        stale_after_s = max(3 * self.loop.health_period_s, 2.0)
        if now_s - health_s > stale_after_s:
            return health.stale(now_s - health_s)
        return health.aged(max(0.0, now_s - health_s))  # ages as of now, not of the report
