"""The ROS environment of every script and test: discovery on this machine only, a domain of
its own, and (for a stack that is started) the stack's Fast DDS profile.

Python: ``ros_env.apply()`` (``os.environ``) or ``ros_env.apply(env)`` (a copy for a child).
Shell (scripts/test, scripts/run_sim, scripts/bench): ``eval "$("$py" scripts/lib/ros_env.py)"``
prints the same settings as ``export`` lines.
"""

from __future__ import annotations

from collections.abc import MutableMapping
import os
from pathlib import Path
import shlex
import sys

#: The ROS_DOMAIN_IDs that are safe on every Linux machine (their DDS ports clear of the
#: ephemeral port range); one is taken from here when none is set.
SAFE_DOMAIN_IDS = range(0, 102)
#: The stack's Fast DDS profile in the source tree (an install has it under
#: share/fumsnake_description/config/).
FASTDDS_PROFILE = Path(__file__).resolve().parents[2] / 'config' / 'fastdds.xml'
PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def default_domain_id(pid: int | None = None) -> int:
    """A domain id for a run that has none: 1..100 from the process id (0 is left to whoever
    runs ROS by hand), so two runs at once seldom share one."""
    return 1 + (os.getpid() if pid is None else pid) % 100


#: Domains a lane of a session is shifted by (pytest runs beside the first, scripts/test): the
#: lanes 0-2 and two workers of each (:func:`worker_domain_id`: 37 apart) all differ.
LANE_SHIFT = 25


def lane_domain_id(session_domain_id: int, lane: int) -> int:
    """The domain of lane ``lane`` (0: the session's own) of a session whose domain is
    ``session_domain_id``: shifted by :data:`LANE_SHIFT` within 1..100, clear of the lane-0
    workers' (:func:`worker_domain_id`: 37 apart)."""
    if lane == 0:
        return session_domain_id
    return 1 + (session_domain_id - 1 + LANE_SHIFT * lane) % 100


def worker_domain_id(session_domain_id: int, worker: str) -> int:
    """The domain of pytest-xdist worker ``worker`` (``gw0``, ``gw1``, ...) in a session whose
    domain is ``session_domain_id``: the session's for gw0, then every 37th of 1..100 (37 is
    prime to 100: the first 100 workers all differ), so workers never see each other's
    nodes."""
    index = int(worker.removeprefix('gw'))
    if index == 0:
        return session_domain_id
    return 1 + (session_domain_id - 1 + 37 * index) % 100


def apply_for_worker(worker: str | None,
                     environ: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """:func:`apply`, then, in pytest-xdist worker ``worker`` (None: not a worker), the
    worker's own domain (:func:`worker_domain_id` of the session's)."""
    env = apply(environ)
    if worker:
        env['ROS_DOMAIN_ID'] = str(worker_domain_id(int(env['ROS_DOMAIN_ID']), worker))
    return env


def apply(environ: MutableMapping[str, str] | None = None, *,
          fastdds_profile: Path | None = None) -> MutableMapping[str, str]:
    """Set up ``environ`` (default ``os.environ``) for ROS; returns it.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and no ROS_STATIC_PEERS (nothing is discovered
    beyond this machine), a ROS_DOMAIN_ID of :data:`SAFE_DOMAIN_IDS` unless one is set already
    (a caller's choice is kept), and ``fastdds_profile`` as the Fast DDS profile unless one is
    set already (None: left as it is).
    """
    env = os.environ if environ is None else environ
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env.setdefault('ROS_DOMAIN_ID', str(default_domain_id()))
    if fastdds_profile is not None:
        env.setdefault(PROFILE_VARIABLE, str(fastdds_profile))
    return env


def main(argv: list[str] | None = None) -> int:
    """Print the settings of :func:`apply` on the current environment as shell lines;
    ``--lane N``: with the domain of lane N of the current one (:func:`lane_domain_id`)."""
    args = sys.argv[1:] if argv is None else argv
    lane = 0
    if len(args) == 2 and args[0] == '--lane' and args[1].isdigit():
        lane = int(args[1])
    elif args:
        print('usage: ros_env.py [--lane N]   (prints export lines: eval "$(python ros_env.py)")',
              file=sys.stderr)
        return 2
    env = apply(dict(os.environ))
    env['ROS_DOMAIN_ID'] = str(lane_domain_id(int(env['ROS_DOMAIN_ID']), lane))
    print('unset ROS_STATIC_PEERS')
    for name in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        print(f'export {name}={shlex.quote(env[name])}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
