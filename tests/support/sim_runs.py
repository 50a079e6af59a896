"""The simulated robot's runs of a test session: scripts/stack.py (the README's run command) on
the session's install (built and warmed once: ``--install``), each scenario run once and shared
by every test that reads it (tests/conftest.py's session fixtures, a module's own)."""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys

from support import ros_env
from support.workspace import REPO, Install

#: The default scenario of the README's run command, with the plant's ground truth at its
#: internal rate (every 20 ms; the default publishes it at 25 Hz) for the tests that compare
#: with it. Shared by tests/test_simulated_robot.py and tests/test_plant_robot.py.
TRUTH_RATE_HZ = 50.0
DEFAULT_RUN_S = 20
DEFAULT_ARGS = ('--set', f'plant:publish_rate_hz:={TRUTH_RATE_HZ}')


#: Beside the run folder: the install's compiled-kernel index files before and after the run.
KERNELS_FILE = 'kernels.json'


def kernel_index(install: Install) -> dict[str, int]:
    """Every numba cache index file of the install and its modification time (ns): a kernel
    compiled and cached adds or rewrites one."""
    return {str(p.relative_to(install.prefix)): p.stat().st_mtime_ns
            for p in install.prefix.rglob('*.nbi')}


def run_sim(install: Install, out: Path, *args: str, duration_s: float) -> tuple[Path, str]:
    """scripts/stack.py for ``duration_s`` on ``install`` into ``out``; returns the run folder
    and what it printed (the analysis' summary). Fails the test on a non-zero exit. The
    install's kernel index before and after the run goes to ``out/kernels.json``."""
    out.mkdir(parents=True, exist_ok=True)
    before = kernel_index(install)
    env = ros_env.apply(dict(os.environ))
    result = subprocess.run([sys.executable, str(REPO / 'scripts' / 'stack.py'),
                             '--install', str(install.prefix), '--duration', str(duration_s),
                             '--quiet', '--out', str(out), *args],
                            env=env, capture_output=True, text=True, timeout=400)
    (out / KERNELS_FILE).write_text(json.dumps({'before': before,
                                                'after': kernel_index(install)}))
    run_dirs = sorted(p for p in out.iterdir() if p.is_dir())
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert len(run_dirs) == 1, run_dirs
    return run_dirs[0], result.stdout
