"""Build the repository with colcon into a folder and run its installed executables.

Shared by the scripts (run_sim, benchmarks) and the tests (tests/support/workspace.py).
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time

REPO = Path(__file__).resolve().parents[2]  # scripts/lib/workspace.py -> repo
SRC = REPO / 'src'
PACKAGES = tuple(sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file()))
#: Every package's source folder: what a script run from the tree imports, without an install.
SOURCE_PATHS = tuple(str(SRC / name) for name in PACKAGES)


def use_sources() -> tuple[str, ...]:
    """Put every package's source folder first on ``sys.path`` (before a ``tests/<pkg>`` folder
    that would be taken for the package); returns them, e.g. for a child's PYTHONPATH."""
    sys.path[:0] = [p for p in SOURCE_PATHS if p not in sys.path]
    return SOURCE_PATHS


#: Written into an install once its compiled kernels are cached (:func:`warm_up`).
WARM_STAMP = '.fumsnake-warm'


def colcon_build(base: Path) -> Path:
    """``colcon build`` every package under src/ into ``base``; returns the install folder."""
    base.mkdir(parents=True, exist_ok=True)
    colcon = Path(sys.executable).with_name('colcon')
    cmd = [str(colcon), '--log-base', str(base / 'log'), 'build', '--base-paths', str(SRC),
           '--build-base', str(base / 'build'), '--install-base', str(base / 'install')]
    result = subprocess.run(cmd, cwd=base, capture_output=True, text=True, timeout=600,
                            env=os.environ.copy())
    # whatever was compiled into the install before may be stale now
    (base / 'install' / WARM_STAMP).unlink(missing_ok=True)
    if result.returncode != 0:
        raise RuntimeError(f'colcon build failed:\n{result.stdout}\n{result.stderr}')
    return base / 'install'


@dataclass(frozen=True)
class Install:
    """A colcon install folder (isolated layout: install/<pkg>/...)."""

    prefix: Path

    def package_prefix(self, package: str) -> Path:
        return self.prefix / package

    def executable(self, package: str, name: str) -> Path:
        return self.prefix / package / 'lib' / package / name

    def env(self, extra: dict | None = None) -> dict:
        """The environment ``source install/setup.bash`` would give, for subprocesses."""
        env = os.environ.copy()
        prefixes = [str(self.prefix / p) for p in PACKAGES]
        sites = [str(self.prefix / p / 'lib' / f'python{sys.version_info.major}.'
                     f'{sys.version_info.minor}' / 'site-packages') for p in PACKAGES]
        env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes)
        env['PYTHONPATH'] = os.pathsep.join(sites)
        env['PYTHONUNBUFFERED'] = '1'
        env.update(extra or {})
        return env

    def use(self) -> None:
        """Put the installed packages first on this process's ``sys.path`` (what sourcing
        ``install/setup.bash`` does for a Python program started after it)."""
        sites = self.env()['PYTHONPATH'].split(os.pathsep)
        sys.path[:0] = [p for p in sites if p not in sys.path]


#: Imports the module of every executable of the install: with PYTHONPYCACHEPREFIX set (the
#: scripts set it: the venv has no byte code) one process compiles what the nodes import, where
#: a fresh clone's first stack start had ten processes compile the same modules at once
#: (2.6 s of CPU each uncompiled, 1.1 s compiled) while the bus loop started beside them.
#: A cache only: a module that cannot be imported yet (scripts/test builds dev/'s tf2_msgs
#: stand-in beside the workspace) is named and left to compile at its node's start.
IMPORT_EVERY_EXECUTABLE = """
import importlib, importlib.metadata as md
for ep in md.entry_points(group='console_scripts'):
    if ep.dist is not None and ep.dist.name.replace('_', '-').startswith('fumsnake-'):
        try:
            importlib.import_module(ep.module)
        except ImportError as exc:
            print(f'byte code of {ep.module} not warmed: {exc}')
"""


def warm_up(install: Install, config: str = 'fumsnake5.yaml') -> bool:
    """Compile every numba kernel of the install once (numba caches them in it) before a
    stack starts, and with PYTHONPYCACHEPREFIX the byte code of every executable's imports
    (:data:`IMPORT_EVERY_EXECUTABLE`); returns False when it was warm already.

    A first start after a fresh build otherwise compiles inside dynamics_node and the plant
    while the other nodes start on the same two cores, and every stream stalls for a moment.
    Each package lists its kernels in its ``kernels`` module (fumsnake_dynamics.kernels,
    fumsnake_sim.kernels), run here from the install, side by side (one a core). The compiled
    code does not depend on the robot config (its arrays' types do not), so one warm-up
    serves every config; the stamp records that it was done, and every script or test handed
    the same install skips it.
    """
    stamp = install.prefix / WARM_STAMP
    if stamp.is_file():
        return False
    if Path(config).is_file():   # a file named from here: the runs start in the install
        config = str(Path(config).resolve())
    commands = [[sys.executable, '-m', f'{package}.kernels', config]
                for package in ('fumsnake_dynamics', 'fumsnake_sim')]
    if 'PYTHONPYCACHEPREFIX' in os.environ and 'PYTHONDONTWRITEBYTECODE' not in os.environ:
        commands.append([sys.executable, '-c', IMPORT_EVERY_EXECUTABLE])
    runs = [subprocess.Popen(command, cwd=install.prefix, env=install.env(),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for command in commands]
    failed = []
    for run in runs:
        output, _ = run.communicate(timeout=600)
        if run.returncode != 0:
            failed.append(f'{" ".join(run.args)} exited {run.returncode}:\n{output[-3000:]}')
    if failed:
        raise RuntimeError('warm-up failed: ' + '\n'.join(failed))
    stamp.write_text(f'warmed with {config}\n')
    return True


#: How long a node that did not stop on SIGINT gets to write its stacks (SIGUSR1) before the
#: SIGKILL, s.
STACK_DUMP_S = 1.0


class NodeProcess:
    """An installed executable in a process group of its own, stopped with SIGINT to the group.

    The group stays in this process's session, as ``ros2 launch`` keeps its nodes in its own:
    with Linux autogroup scheduling a session is one scheduling group, and two nodes that hand
    packets back and forth (driver_node and mock_bus) pay for every wake-up across groups.
    """

    def __init__(self, install: Install, package: str, name: str, *, args=(), params=None,
                 log_dir: Path, env: dict | None = None, command: list | None = None):
        """``command``: the program to run instead of the installed ``package``/``name`` (a
        development stand-in of dev/, e.g. ``[python, script]``); ``name`` still names it."""
        self.name = name
        start = [str(part) for part in command] if command else [
            str(install.executable(package, name))]
        argv = [*start, *map(str, args)]
        if params:
            argv.append('--ros-args')
            for key, value in params.items():
                argv += ['-p', f'{key}:={_param_text(value)}']
        self.argv = argv
        self.log_path = Path(log_dir) / f'{name}.log'
        self._interrupted = False
        self._log = open(self.log_path, 'w')
        # stdin closed: a background process group reading the terminal would be stopped
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, env=install.env(env),
                                     process_group=0)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def interrupt(self) -> None:
        """SIGINT the process group once (as Ctrl-C does), without waiting: :meth:`stop`
        waits. A second Ctrl-C would interrupt the node's own clean shutdown."""
        if self.proc.poll() is None and not self._interrupted:
            self._interrupted = True
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGINT the process group (unless :meth:`interrupt` did), wait; after ``timeout_s``
        SIGUSR1 (a node run by ``ros_node.run_node`` writes its threads' stacks to its log:
        where it hung) and SIGKILL :data:`STACK_DUMP_S` later. Returns the exit code."""
        if self.proc.poll() is None:
            self.interrupt()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                try:
                    os.kill(self.proc.pid, signal.SIGUSR1)
                    self.proc.wait(timeout=STACK_DUMP_S)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    pass
                if self.proc.poll() is None:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')


def _param_text(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_param_text(v) for v in value) + ']'
    return str(value)


def wait_for(predicate, timeout_s: float, period_s: float = 0.05) -> bool:
    """Poll ``predicate`` until it is true or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return bool(predicate())


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def main(argv: list[str] | None = None) -> int:
    """``workspace.py build BASE [--warm-up]``: colcon-build src/ into BASE (and warm the
    install's compiled kernels); prints the install folder."""
    import argparse

    parser = argparse.ArgumentParser(description=main.__doc__)
    sub = parser.add_subparsers(dest='command', required=True)
    build = sub.add_parser('build', help='colcon build into BASE; prints BASE/install')
    build.add_argument('base', type=Path)
    build.add_argument('--warm-up', action='store_true',
                       help="compile the model's and the plant's kernels into the install")
    args = parser.parse_args(argv)
    install = Install(colcon_build(args.base.resolve()))
    if args.warm_up:
        warm_up(install)
    print(install.prefix)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
