"""A joint command as the driver takes it: validated and in the robot config's joint order
(pure; :func:`validate_command` refuses what the bus loop must never see)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

from fumsnake_driver.errors import CommandRejectedError

#: Kinds of a rejected command (CommandRejectedError.kind), each counted as rejected_<kind>:
#: NaN/inf values, unknown/duplicate/missing joint names, wrong array lengths, not one point.
REJECT_KINDS = ('nonfinite', 'names', 'lengths', 'points')


@dataclass(frozen=True)
class JointCommand:
    """A validated command in robot-config joint order (rad, rad/s)."""

    positions: tuple[float, ...]
    velocities: tuple[float, ...]


def validate_command(joint_names: Sequence[str], names: Sequence[str],
                     positions: Sequence[float], velocities: Sequence[float]) -> JointCommand:
    """Check a JointTrajectory point against the configured joints; reorder to config order.

    The command must name every configured joint exactly once. Velocities may be empty (then 0).

    Raises:
        CommandRejectedError: unknown or duplicate joint names, missing joints, wrong lengths,
            NaN or infinite values.
    """
    names = list(names)
    unknown = [n for n in names if n not in joint_names]
    if unknown:
        raise CommandRejectedError(f'unknown joint names {unknown}', kind='names')
    if len(set(names)) != len(names):
        raise CommandRejectedError('duplicate joint names', kind='names')
    if len(names) != len(joint_names):
        missing = [n for n in joint_names if n not in names]
        raise CommandRejectedError(f'{len(names)} joints named, expected {len(joint_names)} '
                                   f'(missing {missing})', kind='names')
    if len(positions) != len(names):
        raise CommandRejectedError(f'{len(positions)} positions for {len(names)} joints',
                                   kind='lengths')
    if len(velocities) not in (0, len(names)):
        raise CommandRejectedError(f'{len(velocities)} velocities for {len(names)} joints',
                                   kind='lengths')
    values = list(positions) + list(velocities)
    if not all(math.isfinite(v) for v in values):
        raise CommandRejectedError('NaN or infinite value in the command', kind='nonfinite')
    index = {n: i for i, n in enumerate(names)}
    q = tuple(float(positions[index[n]]) for n in joint_names)
    qd = tuple(float(velocities[index[n]]) if velocities else 0.0 for n in joint_names)
    return JointCommand(q, qd)
