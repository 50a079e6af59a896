#!/usr/bin/env python3
"""Benchmark of the dynamics model (paper's 16-DOF case, config/paper_sim.yaml).

Prints, as a table (figure | measured | target | pass/fail):
- one model evaluation (M, H, G, F, ground contact and the partitioned 6x6 solve), compiled,
  timed inside compiled code (as the integrator calls it) and through the Python wrapper;
- MuJoCo's mass matrix + bias forces alone on the same model in the same run
  (mj_kinematics, mj_comPos, mj_crb, mj_fullM, mj_comVel, mj_rne), and mj_fwdPosition +
  mj_fwdVelocity + mj_fullM;
- the real-time factor of the 10 s Fig. 5 run at dt = 1 ms (RK4, 4 evaluations per step);
- the start-up of a new process with the numba cache on disk (import + first evaluation);
- the RK4 convergence study (torque peak, torque RMS, VSOP position errors against dt/8).

Usage: .venv/bin/python scripts/bench_dynamics.py [--repeat N]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))
from bench_table import Row, report
import ros_env
from workspace import SOURCE_PATHS, use_sources

ros_env.apply()
use_sources()

import mujoco  # noqa: E402
from numba import njit  # noqa: E402
import numpy as np  # noqa: E402

from fumsnake_description.robot_config import load_robot_config  # noqa: E402
from fumsnake_dynamics.model import Dynamics, SnakeModel, fast  # noqa: E402
from fumsnake_dynamics.model import simulation as sim  # noqa: E402
from fumsnake_dynamics.model.mjcf import mjcf_string  # noqa: E402
from fumsnake_dynamics.model.trajectory import (  # noqa: E402
    Eq20Trajectory,
    GeneratorTrajectory,
)
from fumsnake_gait.gait import GaitGenerator, GeneratorSettings, preset  # noqa: E402


@njit(cache=False)
def _eval_loop(n, dh, prism, lf, par, base, y, qa, qda, qdda, q, qd, mass, h, g, f, contact,
               rot, pos, axes, vel, acc, fvec, qdd_vsop, tau, chol):
    total = 0.0
    for i in range(n):
        y[0] = 1e-12 * i  # a different state each call
        total += fast._stage(dh, prism, lf, par, base, y, qa, qda, qdda, q, qd, mass, h, g, f,
                             contact, rot, pos, axes, vel, acc, fvec, qdd_vsop, tau, chol)
    return total


def best_of(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        best = min(best, fn())
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5)
    args = parser.parse_args()
    config = load_robot_config('paper_sim.yaml')
    model = SnakeModel.from_config(config)
    dyn = Dynamics(model)
    source = Eq20Trajectory(preset('sidewinding'), model.n_links - 1)
    qa, qda, qdda = (x[0] for x in source.sample(np.array([1.234])))
    rng = np.random.default_rng(7)
    y = np.concatenate(([-0.002], rng.normal(0, 0.05, 2), rng.normal(0, 0.3, 3),
                        rng.normal(0, 0.2, 6)))
    q = np.concatenate((y[:6], qa))
    qd = np.concatenate((y[6:], qda))
    rows = []

    # -- one evaluation, compiled loop ------------------------------------------------------
    work = dict(q=np.zeros(16), qd=np.zeros(16), qdd_vsop=np.zeros(6), tau=np.zeros(10))
    loop_args = (dyn._dh, dyn._prism, dyn._lf, dyn._par, np.eye(3), y.copy(), qa, qda, qdda,
                 work['q'],
                 work['qd'], dyn._mass, dyn._h, dyn._g, dyn._f, dyn._contact, dyn._rot,
                 dyn._pos, dyn._axes, dyn._vel, dyn._acc, dyn._fvec, work['qdd_vsop'],
                 work['tau'], dyn._chol)
    _eval_loop(10, *loop_args)
    n = 200_000

    def compiled():
        t0 = time.perf_counter()
        _eval_loop(n, *loop_args)
        return (time.perf_counter() - t0) / n

    t_eval = best_of(compiled, args.repeat)

    def wrapped():
        t0 = time.perf_counter()
        for _ in range(20_000):
            dyn.evaluate_into(q, qd)
            fast.solve_mixed(dyn._mass, dyn._h, dyn._g, dyn._f, qdda, work['qdd_vsop'],
                             work['tau'], dyn._chol)
        return (time.perf_counter() - t0) / 20_000

    t_wrapped = best_of(wrapped, args.repeat)

    # -- MuJoCo on the same model ------------------------------------------------------------
    mj = mujoco.MjModel.from_xml_string(mjcf_string(model))
    data = mujoco.MjData(mj)
    data.qpos[:] = q
    data.qvel[:] = qd
    full = np.zeros((mj.nv, mj.nv))

    def mj_minimal():
        t0 = time.perf_counter()
        for _ in range(20_000):
            mujoco.mj_kinematics(mj, data)
            mujoco.mj_comPos(mj, data)
            mujoco.mj_crb(mj, data)
            mujoco.mj_fullM(mj, data, full)
            mujoco.mj_comVel(mj, data)
            mujoco.mj_rne(mj, data, 0, data.qfrc_bias)
        return (time.perf_counter() - t0) / 20_000

    def mj_fwd():
        t0 = time.perf_counter()
        for _ in range(20_000):
            mujoco.mj_fwdPosition(mj, data)
            mujoco.mj_fwdVelocity(mj, data)
            mujoco.mj_fullM(mj, data, full)
        return (time.perf_counter() - t0) / 20_000

    t_mj = best_of(mj_minimal, args.repeat)
    t_mj_fwd = best_of(mj_fwd, args.repeat)
    # same numbers? (contact off in MuJoCo: compare M and bias without the ground)
    free = Dynamics(model.with_ground(enabled=False))
    terms = free.terms(q, qd)
    mujoco.mj_forward(mj, data)
    mujoco.mj_fullM(mj, data, full)
    agree = max(np.abs(terms.M - full).max() / np.abs(full).max(),
                np.abs(terms.H + terms.G - data.qfrc_bias).max()
                / np.abs(data.qfrc_bias).max())

    rows.append(('evaluation: M,H,G,F,contact,6x6 solve (compiled loop)',
                 f'{t_eval * 1e6:.2f} us', f'<= MuJoCo M+bias ({t_mj * 1e6:.2f} us)',
                 t_eval <= t_mj))
    rows.append(('  same through the Python wrapper (2 calls)', f'{t_wrapped * 1e6:.2f} us',
                 '(info)', None))
    rows.append(('MuJoCo kinematics+comPos+crb+fullM+comVel+rne', f'{t_mj * 1e6:.2f} us',
                 '(reference, ~4 us)', None))
    rows.append(('MuJoCo fwdPosition+fwdVelocity+fullM', f'{t_mj_fwd * 1e6:.2f} us',
                 '(reference)', None))
    rows.append(('max rel. difference M, H+G vs MuJoCo', f'{agree:.1e}', '<= 1e-8',
                 agree <= 1e-8))

    # -- real-time factor of the Fig. 5 run --------------------------------------------------
    q0 = source.sample(np.array([0.0]))[0][0]
    settle_t0 = time.perf_counter()
    settled = sim.settle(dyn, q0)
    settle_s = time.perf_counter() - settle_t0

    def fig5():
        t0 = time.perf_counter()
        sim.run(dyn, settled.state, source, duration_s=10.0, dt_s=1e-3)
        return time.perf_counter() - t0

    t_run = best_of(fig5, args.repeat)
    rtf = 10.0 / t_run
    rows.append(('Fig. 5 run: 10 s at dt = 1 ms (RK4), wall time', f'{t_run * 1e3:.1f} ms',
                 '<= 200 ms', t_run <= 0.2))
    rows.append(('  real-time factor', f'{rtf:.0f}x', '>= 50x', rtf >= 50.0))
    rows.append(('  settling (3 s simulated, once per start)', f'{settle_s * 1e3:.1f} ms',
                 '(info)', None))

    # -- look-ahead and lock-step stepping (what the dynamics node calls) --------------------
    mid = sim.state_at(sim.run(dyn, settled.state, source, duration_s=2.0), source)

    def ahead_eq20():
        t0 = time.perf_counter()
        sim.look_ahead(dyn, mid, source)
        return time.perf_counter() - t0

    settings = GeneratorSettings(n_universal_joints=5, joint_limit_rad=config.joint_limit_rad,
                                 max_speed_rad_s=config.servo_model.no_load_speed_rad_s)
    generator = GaitGenerator(settings, preset('sidewinding'))
    generator.start(0.0)  # the 2 s ramp is over at t = 2 s: from then on it is Eq. 20
    gen_source = GeneratorTrajectory(generator)

    def ahead_generator():
        t0 = time.perf_counter()
        sim.look_ahead(dyn, mid, gen_source)
        return time.perf_counter() - t0

    rows.append(('look-ahead, one period (3.27 s), Eq20Trajectory',
                 f'{best_of(ahead_eq20, args.repeat) * 1e3:.1f} ms', '(info)', None))
    rows.append(('look-ahead, one period, GeneratorTrajectory (copy)',
                 f'{best_of(ahead_generator, args.repeat) * 1e3:.1f} ms', '(info)', None))
    command = [x[0] for x in source.sample(np.array([mid.t_s + 0.01]))]

    def lock_step():
        t0 = time.perf_counter()
        for _ in range(200):
            sim.step(dyn, mid, *command, 0.01)
        return (time.perf_counter() - t0) / 200

    rows.append(('lock-step step(): one 10 ms command (10 RK4 substeps)',
                 f'{best_of(lock_step, args.repeat) * 1e6:.0f} us', '(info)', None))

    # -- process start-up with the cache on disk ---------------------------------------------
    probe = (
        'import sys, time; t0 = time.perf_counter(); '
        f'sys.path[:0] = {list(SOURCE_PATHS)!r}; '
        'import numpy as np; '
        'from fumsnake_description.robot_config import load_robot_config; '
        'from fumsnake_dynamics.model import Dynamics, SnakeModel; '
        "m = SnakeModel.from_config(load_robot_config('paper_sim.yaml')); d = Dynamics(m); "
        'd.mixed(np.zeros(16), np.zeros(16), np.zeros(10)); '
        'y = np.zeros(12); a = np.zeros((3, 10)); d.integrate(0.0, y, a, a, a, 1e-3); '
        'print(time.perf_counter() - t0)')
    start_times = []
    for _ in range(2):
        out = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                             check=True)
        start_times.append(float(out.stdout.strip().splitlines()[-1]))
    rows.append(('new process: import + first evaluation + RK4 (cached)',
                 f'{start_times[-1] * 1e3:.0f} ms', '< 1000 ms', start_times[-1] < 1.0))

    # -- convergence study -------------------------------------------------------------------
    ref_dt = 1.25e-4
    ref = sim.run(dyn, settled.state, source, duration_s=10.0, dt_s=ref_dt)
    ref_peak = np.abs(ref.tau).max(axis=0)
    study = []
    for dt in (8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4):
        run = sim.run(dyn, settled.state, source, duration_s=10.0, dt_s=dt)
        stride = int(round(dt / ref_dt))
        err = run.tau - ref.tau[::stride]
        e_pos = np.abs(run.vsop[-1, :3] - ref.vsop[-1, :3]).max()
        study.append((dt, np.abs(np.abs(run.tau).max(axis=0) - ref_peak).max(),
                      np.sqrt(np.mean(err ** 2)), e_pos))

    report((Row.check(*r) for r in rows),
           title=f'dynamics benchmark: {config.name}, {model.n_dof} DOF, {os.cpu_count()} CPUs')
    print()
    print('RK4 convergence, 10 s Fig. 5 run, errors against dt = 0.125 ms:')
    print(f'{"dt (ms)":>8} | {"peak |tau| err (N m)":>21} | {"RMS tau err (N m)":>18} | '
          f'{"tail position err (m)":>21}')
    for dt, e_peak, e_rms, e_pos in study:
        print(f'{dt * 1e3:8.3f} | {e_peak:21.2e} | {e_rms:18.2e} | {e_pos:21.2e}')
    failed = [r for r in rows if r[3] is False]
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
