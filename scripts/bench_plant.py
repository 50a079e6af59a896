"""Benchmark: the simulated robot's plant (fumsnake_sim), alone and behind the whole stack.

1. The plant alone, deterministic (no wall clock): the plant process's loop body
   (``PlantRunner.advance``: MuJoCo, the servos' law, contacts and IR rays every 5 ms, ground
   truth every 10 ms) on Eq. 21 sidewinding commanded as driver_node commands it; time per
   physics step and the real-time factor (target >= 20x).
2. The whole simulated robot (as scripts/run_sim starts it, no recording) for ``--seconds``:
   the CPU of every node process (children included, from /proc), with the plant and with the
   mocks on their own (``--without plant``: first-order servos, the boards' scene, what the
   simulated robot was before the plant), alternated twice each. Target: at most +25 % of one
   core.

Usage: .venv/bin/python scripts/bench_plant.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))

from bench_table import Row, exit_code, report
import ros_env
import stack
from workspace import REPO, Install, colcon_build, warm_up

TARGET_REAL_TIME_FACTOR = 20.0
TARGET_EXTRA_CORE = 0.25
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


def plant_alone(install: Install, sim_seconds: float = 20.0) -> tuple[float, float, float]:
    """(µs per physics step, real-time factor, µs per step of MuJoCo + servos only)."""
    install.use()
    import numpy as np

    from fumsnake_gait.gait import preset
    from fumsnake_gait.gait.generator import GaitGenerator, GeneratorSettings
    from fumsnake_sim.offline import DriverLaw
    from fumsnake_sim.plant_process import PlantRunner, PlantSpec

    with tempfile.TemporaryDirectory() as tmp:
        runner = PlantRunner(PlantSpec(robot_config=str(REPO / 'config' / 'fumsnake5.yaml'),
                                       port_path=str(Path(tmp) / 'port'),
                                       scene=str(REPO / 'config' / 'sim_scene.yaml'),
                                       sensors_config=str(REPO / 'config' /
                                                          'link_sensors.yaml')))
        plant, robot = runner.plant, runner.plant.robot
        generator = GaitGenerator(GeneratorSettings(robot.n_universal_joints,
                                                    robot.joint_limit_rad,
                                                    robot.servo_model.no_load_speed_rad_s),
                                  preset('sidewinding'))
        generator.start(0.0)
        law = DriverLaw()
        plant.set_command('torque_enabled', 1.0)
        steps_per_command = round(0.01 / plant.dt_s)
        runner.advance(10)                      # compiled, warm
        loop_s = physics_s = 0.0
        n = round(sim_seconds / 0.01)
        for k in range(n):
            sample = generator.command(k * 0.01).sample
            goal = plant.sign * np.asarray(sample.q) + plant.zero_rad
            plant.set_command('goal_rad', goal)
            plant.set_command('speed_rad_s', law.speed(np.asarray(sample.qd),
                                                       goal - plant.servo_angle(),
                                                       plant.em.no_load_speed_rad_s))
            start = time.perf_counter()
            runner.advance(steps_per_command)
            loop_s += time.perf_counter() - start
        start = time.perf_counter()
        plant.step(2000)
        physics_s = (time.perf_counter() - start) / 2000
        steps = n * steps_per_command
        runner.close()
    per_step = loop_s / steps
    return per_step * 1e6, plant.dt_s / per_step, physics_s * 1e6


def stack_cpu_cores(install: Install, seconds: float, without: list[str]) -> float:
    """Cores the simulated robot's node processes use (children included) while walking."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp)
        (run_dir / 'logs').mkdir()
        argv = ['--no-record'] + [a for w in without for a in ('--without', w)]
        sim_args = stack.parse_args(argv)
        nodes = stack.start_stack(install, sim_args, run_dir)
        try:
            time.sleep(8.0)                     # every node up, the gait walking
            before, start = cpu_ticks(nodes), time.monotonic()
            time.sleep(seconds)
            used = (cpu_ticks(nodes) - before) / CLOCK_TICKS
            elapsed = time.monotonic() - start
            dead = [n.argv[0] for n in nodes if not n.alive()]
            if dead:
                raise SystemExit(f'bench_plant: nodes died: {dead}')
        finally:
            for node in reversed(nodes):
                node.stop()
    return used / elapsed


def cpu_ticks(nodes) -> int:
    """utime + stime of every node process and its descendants, clock ticks."""
    total = 0
    stack = [n.proc.pid for n in nodes]
    while stack:
        pid = stack.pop()
        try:
            fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
            total += int(fields[11]) + int(fields[12])
            for task in Path(f'/proc/{pid}/task').iterdir():
                children = (task / 'children').read_text().split()
                stack.extend(int(c) for c in children)
        except (FileNotFoundError, ProcessLookupError):
            continue
    return total


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=20.0)
    args = parser.parse_args(argv)
    ros_env.apply()
    install = Install(colcon_build(REPO / '.ws'))
    warm_up(install, 'fumsnake5.yaml')
    per_step_us, rtf, physics_us = plant_alone(install)
    print(f'plant alone: {per_step_us:.1f} us per step, {rtf:.1f}x', flush=True)
    # alternated, twice each: the machine's own drift falls on both alike
    runs = {True: [], False: []}
    for _ in range(2):
        for plant in (True, False):
            runs[plant].append(stack_cpu_cores(install, args.seconds, [] if plant else ['plant']))
    with_plant, without = (sum(runs[p]) / len(runs[p]) for p in (True, False))
    extra = with_plant - without
    rows = [
        Row.check('plant step (MuJoCo + servos)', f'{physics_us:.1f} us', '-', None),
        Row.check('plant loop per step (+ sensing, truth)', f'{per_step_us:.1f} us', '-', None),
        Row.check('plant real-time factor, alone', f'{rtf:.1f}x',
                  f'>= {TARGET_REAL_TIME_FACTOR:g}x', rtf >= TARGET_REAL_TIME_FACTOR),
        Row.check('simulated robot CPU, with the plant', f'{with_plant:.2f} cores', '-', None),
        Row.check('simulated robot CPU, mocks on their own', f'{without:.2f} cores', '-', None),
        Row.check('simulated robot CPU, plant minus mocks', f'{extra:+.2f} cores',
                  f'<= +{TARGET_EXTRA_CORE:g} core', extra <= TARGET_EXTRA_CORE),
    ]
    report(rows, title='simulated robot plant (fumsnake5, Eq. 21; machine: '
                       f'{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f})')
    return exit_code(rows)


if __name__ == '__main__':
    sys.exit(main())
