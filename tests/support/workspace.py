"""The workspace helpers of scripts/lib/workspace.py (one implementation for scripts and tests)."""

from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'scripts' / 'lib'))

from workspace import (
    PACKAGES,
    REPO,
    SRC,
    Install,
    NodeProcess,
    colcon_build,
    free_port,
    wait_for,
    warm_up,
)

__all__ = ['PACKAGES', 'REPO', 'SRC', 'Install', 'NodeProcess', 'colcon_build', 'free_port',
           'wait_for', 'warm_up']
