"""The mock bus's ground truth: every goal register value its emulated servos were sent.

A :class:`GoalWrite` is one goal position value written to a servo (WRITE, SYNC_WRITE slice or
ACTION), accepted or refused, at the servo clock's time. The mock bus node keeps a
:class:`GoalTally` of them (its ``~/ground_truth`` service and diagnostics) and appends them to
the goal-write file (``ground_truth_path``; a run folder's ``goals.jsonl``) through
:class:`GoalFile`, one JSON object a line::

    {"t_s": 12.345678, "id": 3, "value": 530, "accepted": true}

:func:`read_goal_writes` reads the file back for ``analyze --goals`` (the run summary's "Mock
bus ground truth" section, :func:`summary_text`) and the soak (goals beyond the joint limit).
Registers become joint angles only through the driver's own conversion,
:class:`fumsnake_driver.rx64.JointMapping`, with the robot config's sign and zero offset. Pure:
no SDK, no rclpy. See docs/driver.md "Ground truth".
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
import json
import math
from pathlib import Path

from fumsnake_driver.rx64 import JointMapping

#: A joint goal more than this beyond the limit (deg) counts as beyond it (float noise).
BEYOND_TOLERANCE_DEG = 1e-9


@dataclass
class GoalWrite:
    """Ground truth: one goal position value written to a servo (accepted or not)."""

    t_s: float
    servo_id: int
    value: int
    accepted: bool

    def line(self) -> str:
        """The goal-write file's line (with its newline)."""
        return json.dumps({'t_s': round(self.t_s, 6), 'id': self.servo_id, 'value': self.value,
                           'accepted': self.accepted}) + '\n'

    @classmethod
    def from_line(cls, line: str) -> GoalWrite:
        record = json.loads(line)
        return cls(float(record.get('t_s', 0.0)), int(record['id']), int(record['value']),
                   bool(record.get('accepted', True)))


def read_goal_writes(path: Path | str) -> list[GoalWrite]:
    """Every complete line of a goal-write file; none if there is no file (the mock bus never
    ran). The last line may be cut (the mock was killed while writing it) and is left out."""
    path = Path(path)
    if not path.exists():
        return []
    return [GoalWrite.from_line(line) for line in path.read_text().splitlines()
            if line.strip().endswith('}')]


class GoalFile:
    """The goal-write file, appended to and flushed a batch at a time."""

    def __init__(self, path: Path | str):
        self._file = open(path, 'a', encoding='utf-8')

    @property
    def closed(self) -> bool:
        return self._file.closed

    def write(self, writes: Iterable[GoalWrite]) -> None:
        self._file.writelines(w.line() for w in writes)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


@dataclass
class GoalTally:
    """Goal writes counted per servo: registers (min, max) and the largest |joint goal| (deg,
    through each servo's :class:`~fumsnake_driver.rx64.JointMapping`).

    ``mappings``: the robot config's servos; an ID it lacks is read with sign +1 and no zero
    offset. ``limit_rad``: the joint limit a goal may not exceed.
    """

    mappings: dict[int, JointMapping]
    limit_rad: float
    writes: int = 0
    refused: int = 0
    beyond_limit: int = 0
    goal_min: dict[int, int] = field(default_factory=dict)
    goal_max: dict[int, int] = field(default_factory=dict)
    max_abs_goal_deg: dict[int, float] = field(default_factory=dict)

    @classmethod
    def of_robot(cls, robot) -> GoalTally:
        """An empty tally for the servos of ``robot`` (a ``RobotConfig``)."""
        return cls({s.id: JointMapping.of(s, robot.joint_limit_rad) for s in robot.servos},
                   robot.joint_limit_rad)

    def add(self, writes: Iterable[GoalWrite]) -> None:
        limit_deg = math.degrees(self.limit_rad)
        for w in writes:
            sid = w.servo_id
            self.writes += 1
            self.refused += not w.accepted
            self.goal_min[sid] = min(self.goal_min.get(sid, w.value), w.value)
            self.goal_max[sid] = max(self.goal_max.get(sid, w.value), w.value)
            mapping = self.mappings.get(sid) or JointMapping(1, 0.0, self.limit_rad)
            deg = math.degrees(abs(mapping.to_joint(w.value)))
            self.max_abs_goal_deg[sid] = max(self.max_abs_goal_deg.get(sid, 0.0), deg)
            self.beyond_limit += deg > limit_deg + BEYOND_TOLERANCE_DEG

    @property
    def largest_abs_goal_deg(self) -> float:
        return max(self.max_abs_goal_deg.values(), default=0.0)

    def summary(self) -> dict:
        """The counts of the ``~/ground_truth`` service (JSON-ready)."""
        return {'goal_writes': self.writes, 'refused_goals': self.refused,
                'goal_min': self.goal_min, 'goal_max': self.goal_max,
                'max_abs_goal_deg': {k: round(v, 4) for k, v in self.max_abs_goal_deg.items()},
                'max_abs_goal_deg_all': round(self.largest_abs_goal_deg, 4)}


def tally_of(writes: Iterable[GoalWrite], robot) -> GoalTally:
    """The tally of ``writes`` (e.g. :func:`read_goal_writes`) for ``robot``."""
    tally = GoalTally.of_robot(robot)
    tally.add(writes)
    return tally


def summary_text(tally: GoalTally, robot) -> str:
    """What reached the servos: goal writes and the largest |joint goal| per servo (deg)."""
    if not tally.writes:
        return 'Mock bus ground truth: no goal writes recorded\n'
    joints = {s.id: s.joint for s in robot.servos}
    lines = [f'Mock bus ground truth: {tally.writes} goal writes; largest |joint goal| '
             f'{tally.largest_abs_goal_deg:.2f} deg (limit {math.degrees(tally.limit_rad):g})']
    lines += [f'  servo {sid} ({joints.get(sid, "not in the robot config")}): {deg:.2f} deg'
              for sid, deg in sorted(tally.max_abs_goal_deg.items())]
    return '\n'.join(lines) + '\n'
