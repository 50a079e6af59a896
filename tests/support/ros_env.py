"""The discovery environment of scripts/lib/ros_env.py (one implementation for scripts and
tests): localhost only, a domain of its own unless the caller (scripts/test, a benchmark) chose
one."""

from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'scripts' / 'lib'))

from ros_env import (
    FASTDDS_PROFILE,
    SAFE_DOMAIN_IDS,
    apply,
    apply_for_worker,
    default_domain_id,
    lane_domain_id,
    worker_domain_id,
)

__all__ = ['FASTDDS_PROFILE', 'SAFE_DOMAIN_IDS', 'apply', 'apply_for_worker',
           'default_domain_id', 'lane_domain_id', 'worker_domain_id']
