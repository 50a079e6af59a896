"""The model run in lock-step with a joint command stream (pure: no rclpy).

:class:`CommandTracker` takes the commands (time, q, q', q'') one by one and keeps the model state
consistent with them:

- the first command, and the first after a gap, need a settled start: :meth:`on_command` returns
  ``SETTLE`` and the caller runs :func:`start_state` (3 s of settling, ~40 ms of CPU: the node does
  it in a worker thread) and hands the result to :meth:`started`; commands that arrive meanwhile
  are kept (:attr:`pending`) and stepped through afterwards;
- a command with NaN/inf or the wrong length is rejected (:class:`BadCommand`) and leaves the
  state untouched;
- a command not later than the state (a repeated or out-of-order stamp) is rejected the same way;
- a command more than ``max_gap_s`` after the state is a gap: the quintic between two samples that
  far apart is no longer the commanded motion, so the model is re-settled at the new pose
  (the model restarts from its settled start: the body's pose starts again at the origin, and
  the odometry says so by a reset of its position);
- a model failure (e.g. a singular VSOP block) is reported the same way and re-settles.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import enum
import math

import numpy as np

from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.dynamics import Dynamics
from fumsnake_dynamics.model.errors import DynamicsError
from fumsnake_nodekit.checks import require_positive

#: Default largest accepted interval between two commands before the model re-settles, s.
DEFAULT_MAX_GAP_S = 0.25
#: Commands kept while a settle runs (at 100 Hz: 2 s).
MAX_PENDING = 200


class BadCommand(ValueError):
    """A joint command that cannot be used (NaN, wrong length, time not increasing)."""


@dataclass(frozen=True)
class Command:
    """One joint command: time (s on the tracker's clock) and the joints in DH order."""

    t_s: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    stamp: object = None    # the message's own stamp, carried for the caller (not used here)


class Outcome(enum.Enum):
    STEPPED = 'stepped'     # the model advanced to the command
    SETTLE = 'settle'       # a settled start is needed at this command (caller runs it)
    PENDING = 'pending'     # kept until the running settle is done


def check_command(n_joints: int, t_s: float, q, qd, qdd, *, stamp=None) -> Command:
    """A validated :class:`Command`.

    Raises:
        BadCommand: naming what is wrong.
    """
    if not math.isfinite(t_s):
        raise BadCommand(f'command time is not finite: {t_s}')
    names = ('positions', 'velocities', 'accelerations')
    lengths = [len(x) for x in (q, qd, qdd)]
    for name, length in zip(names, lengths, strict=True):
        if length != n_joints:
            raise BadCommand(f'{name}: expected {n_joints} values, got {length}')
    block = np.array((q, qd, qdd), dtype=float)
    if not np.isfinite(block).all():
        bad = next(n for n, row in zip(names, block, strict=True) if not np.isfinite(row).all())
        raise BadCommand(f'{bad} hold NaN or infinity: {block[names.index(bad)].tolist()}')
    return Command(float(t_s), *block, stamp=stamp)


def named_command(joint_names, names, points, t_s: float, *, stamp=None) -> Command:
    """A validated :class:`Command` in the order of ``joint_names`` (the robot's) from a
    trajectory message's ``names`` (any order of the same joints) and ``points`` (one, with
    ``positions``, ``velocities`` and ``accelerations`` in the order of ``names``).

    Raises:
        BadCommand: naming what is wrong (:func:`check_command`; other joints, not one point).
    """
    if len(points) != 1:
        raise BadCommand(f'expected one trajectory point, got {len(points)}')
    names, joint_names = list(names), list(joint_names)
    if names != joint_names and sorted(names) != sorted(joint_names):
        raise BadCommand(f"joint names {names} are not the robot's {joint_names}")
    point = points[0]
    command = check_command(len(joint_names), t_s, point.positions, point.velocities,
                            point.accelerations, stamp=stamp)
    if names == joint_names:        # the gait node's order: no reordering
        return command
    order = [names.index(n) for n in joint_names]
    return Command(command.t_s, command.q[order], command.qd[order], command.qdd[order],
                   stamp=stamp)


def start_state(dyn: Dynamics, command: Command, *, settle_s: float) -> sim.ModelState:
    """The settled model state at ``command``: the body rests with the joints at ``command.q``
    (``settle_s`` of settling), then the joints take the command's velocity (momentum-conserving
    jump, as ``simulation.run`` does for a moving start) and acceleration."""
    settled = sim.settle(dyn, command.q, duration_s=settle_s, t_end_s=command.t_s).state
    moving = sim.impulsive_joint_velocity(dyn, settled, command.qd)
    return sim.ModelState(moving.t_s, moving.q, moving.qd, command.qdd.copy(), moving.base)


def settled_start(dyn: Dynamics, command: Command, settle_s: float):
    """``(command, state, tau)``: :func:`start_state` and its joint torques (N·m), as the
    dynamics node's worker job."""
    state = start_state(dyn, command, settle_s=settle_s)
    return command, state, dyn.mixed(state.q, state.qd, command.qdd, state.base).tau


class CommandTracker:
    """Lock-step state keeping. Not thread-safe: one owner (the node's executor)."""

    def __init__(self, dyn: Dynamics, *, max_gap_s: float = DEFAULT_MAX_GAP_S,
                 history_s: float = 2.0):
        require_positive('max_gap_s', max_gap_s)
        self.dyn = dyn
        self._stepper = sim.LockStepper(dyn)   # sim.step, compiled into kept arrays
        self.max_gap_s = max_gap_s
        self.history_s = history_s
        self.state: sim.ModelState | None = None
        self.settling: Command | None = None
        self.pending: deque[Command] = deque(maxlen=MAX_PENDING)
        self.history: deque[tuple[sim.ModelState, Command]] = deque()
        self.gaps = 0
        self.rejected = 0
        self.model_failures = 0
        self.dropped_pending = 0
        self.last_problem = ''

    @property
    def n_joints(self) -> int:
        return self.dyn.model.n_joints

    def on_command(self, command: Command) -> tuple[Outcome, sim.Step | None]:
        """Feed one validated command.

        Raises:
            BadCommand: its time is not after the last one (the state is unchanged).
        """
        if self.settling is not None:
            last = self.pending[-1].t_s if self.pending else self.settling.t_s
            if command.t_s <= last:
                self._reject(f'command time {command.t_s:.6f} s not after {last:.6f} s')
            if len(self.pending) == self.pending.maxlen:
                self.dropped_pending += 1
            self.pending.append(command)
            return Outcome.PENDING, None
        if self.state is None:
            return self._need_settle(command)
        dt = command.t_s - self.state.t_s
        if dt <= 0.0:
            self._reject(f'command time {command.t_s:.6f} s not after the model state '
                         f'{self.state.t_s:.6f} s')
        if dt > self.max_gap_s:
            self.gaps += 1
            self.last_problem = (f'gap of {dt:.3f} s in the command stream (> max_gap_s = '
                                 f'{self.max_gap_s:g} s): re-settling at the new pose')
            return self._need_settle(command)
        try:
            result = self._stepper.step(self.state, command.q, command.qd, command.qdd, dt)
        except DynamicsError as exc:
            self.model_failures += 1
            self.last_problem = f'model failed at t = {command.t_s:.3f} s: {exc}; re-settling'
            return self._need_settle(command)
        self._advance(result.state, command)
        return Outcome.STEPPED, result

    def started(self, state: sim.ModelState) -> list[Command]:
        """Take the settled state of the command :meth:`on_command` asked to settle at.

        Returns the commands kept meanwhile, oldest first: feed them to :meth:`on_command`.
        """
        command, self.settling = self.settling, None
        self._advance(state, command)
        backlog = list(self.pending)
        self.pending.clear()
        return backlog

    def settle_failed(self, reason: str) -> None:
        """The settle could not run: forget it; the next command tries again."""
        self.model_failures += 1
        self.last_problem = f'settling failed: {reason}'
        self.settling = None
        self.pending.clear()
        self.state = None

    def interval_s(self, t_s: float) -> float:
        """From the state before the latest to ``t_s`` (s; 0 with fewer than two kept)."""
        return t_s - self.history[-2][0].t_s if len(self.history) > 1 else 0.0

    def state_before(self, t_s: float) -> tuple[sim.ModelState, Command] | None:
        """The latest (state, command) at or before ``t_s`` (else the oldest kept)."""
        best = None
        for state, command in self.history:
            if state.t_s <= t_s + 1e-9:
                best = (state, command)
        if best is None and self.history:
            best = self.history[0]
        return best

    def _need_settle(self, command: Command) -> tuple[Outcome, None]:
        self.state = None
        self.history.clear()
        self.settling = command
        return Outcome.SETTLE, None

    def _advance(self, state: sim.ModelState, command: Command) -> None:
        self.state = state
        self.history.append((state, command))
        while self.history and self.history[0][0].t_s < state.t_s - self.history_s:
            self.history.popleft()

    def _reject(self, reason: str):
        self.rejected += 1
        self.last_problem = reason
        raise BadCommand(reason)

    def reject(self, reason: str) -> None:
        """Count a command rejected before it reached the tracker (bad values)."""
        self.rejected += 1
        self.last_problem = reason
