#!/usr/bin/env python3
"""The figures of docs/dynamics.md "Identification", from the plant (deterministic).

    .venv/bin/python scripts/identify_figures.py [--duration 60] [--out DIR]

For paper_sim and fumsnake5: records 60 s of Eq. 21 (the fit) and 60 s of another gait (held
out: amplitude 20 deg, 140 deg/s) on the plant offline, as bags; fits each friction law on the
first; compares the residual RMS per joint on the held-out bag of the fitted model and of the
paper's constants; prints why the model's form cannot close the rest (correlation of the
fitted torques with the plant's, the part no scaling removes, the servos' tracking error).
Over-current: fumsnake5 carrying a payload at 30 deg amplitude until servos pass the
Temperature Limit; the fitted and the paper's model replay the commands through the dynamics
node's over-current monitor: when each joint is first flagged (torque, heating) against when
the plant's servo overheats. Prints markdown; plots go to ``--out``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent / 'lib'))
from workspace import use_sources

use_sources()

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from fumsnake_description.robot_config import (  # noqa: E402
    load_robot_config,
    parse_robot_config,
    resolve_config_path,
)
from fumsnake_dynamics.identification.bag_input import recording_from_run  # noqa: E402
from fumsnake_dynamics.identification.fit import (  # noqa: E402
    SYMBOLS,
    FitSettings,
    evaluate_ground,
    fit,
)
from fumsnake_dynamics.identification.recording import SensorNoise  # noqa: E402
from fumsnake_dynamics.identification.replay import CommandSource, replay  # noqa: E402
from fumsnake_dynamics.identification.report import fitted_config, plot  # noqa: E402
from fumsnake_dynamics.model import SnakeModel  # noqa: E402
from fumsnake_dynamics.monitor.overcurrent import (  # noqa: E402
    OverCurrentMonitor,
    RiskThresholds,
)
from fumsnake_gait.gait import preset  # noqa: E402
from fumsnake_gait.gait.wave import eq20  # noqa: E402
from fumsnake_nodekit.levels import Level  # noqa: E402
from fumsnake_runs.bag import read_run  # noqa: E402
from fumsnake_sim import offline_bag  # noqa: E402
from fumsnake_sim.plant import Plant  # noqa: E402
import ros_env  # noqa: E402

ros_env.apply()   # discovery on this machine, a domain of its own

HELD_OUT = dict(amplitude_h_rad=math.radians(20.0), amplitude_v_rad=math.radians(20.0),
                omega_h_rad_s=math.radians(140.0), omega_v_rad_s=math.radians(140.0))
HOT_AMPLITUDE_RAD = math.radians(30.0)
LAWS = ('viscous', 'coulomb', 'both')


def record(robot, params, duration_s, bag: Path, seed: int):
    n = robot.n_universal_joints
    plant = Plant(robot, initial_joint_rad=np.asarray(eq20(params, n, 0.0).q))
    return offline_bag.record(plant, lambda t: eq20(params, n, t), duration_s, bag, seed=seed)


def rms(x):
    return np.sqrt(np.mean(x * x, axis=0))


def fits_and_held_out(config: str, duration_s: float, tmp: Path, out: Path) -> tuple[str, dict]:
    robot = load_robot_config(config)
    base = preset('sidewinding')
    fit_bag, held_bag = tmp / f'{robot.name}_fit', tmp / f'{robot.name}_held'
    record(robot, base, duration_s, fit_bag, seed=1)
    record(robot, dataclasses.replace(base, **HELD_OUT), duration_s, held_bag, seed=2)
    names = robot.joint_names
    rec = recording_from_run(read_run(fit_bag), names, robot.link_names)
    held = recording_from_run(read_run(held_bag), names, robot.link_names)
    noise = SensorNoise.for_robot(robot)
    model = SnakeModel.from_config(robot)
    settings = FitSettings()
    paper_res, paper_motion = evaluate_ground(model, held, noise, settings)
    paper_rms = rms(paper_res.raw_torque_nm)
    lines = [f'### {robot.name}', '', f'Fit: {duration_s:g} s of Eq. 21; held out: '
             f'{duration_s:g} s at 20 deg, 140 deg/s. Statistics after the first 3 s.', '',
             '| law | fitted constants (95 % interval) | fit time | iterations |',
             '|---|---|---:|---:|']
    results = {}
    for law in LAWS:
        began = time.perf_counter()
        result = fit(model, rec, noise, dataclasses.replace(settings, friction=law))
        elapsed = time.perf_counter() - began
        _, fitted_robot = fitted_config(resolve_config_path(config), result)
        fitted_model = SnakeModel.from_config(fitted_robot)
        held_res, held_motion = evaluate_ground(fitted_model, held, noise, settings)
        results[law] = (result, fitted_robot, rms(held_res.raw_torque_nm), held_motion,
                        fitted_model)
        consts = ', '.join(f'{SYMBOLS[n]} = {result.values[n]:.3g} '
                           f'[{result.ci95[n][0]:.3g}, {result.ci95[n][1]:.3g}]'
                           for n in result.names)
        lines.append(f'| {law} | {consts} | {elapsed:.1f} s | {result.iterations} |')
        if law == 'coulomb':
            plot(result, rec, out / f'identify_{robot.name}.png', joint_names=names)
    lines += ['', 'Torque residual RMS per joint (N m), model minus plant:', '',
              '| joint | fit bag: paper | ' + ' | '.join(f'fit bag: {law}' for law in LAWS)
              + ' | held out: paper | ' + ' | '.join(f'held out: {law}' for law in LAWS)
              + ' | best change |', '|---|' + '---:|' * (2 * len(LAWS) + 3)]
    best = min(LAWS, key=lambda law: float(np.mean(results[law][2])))
    for j, name in enumerate(names):
        fit_cells = ' | '.join(f'{results[law][0].rms_nm[j]:.3f}' for law in LAWS)
        held_cells = ' | '.join(f'{results[law][2][j]:.3f}' for law in LAWS)
        change = results[best][2][j] / paper_rms[j] - 1.0
        lines.append(f'| {name} | {results[LAWS[0]][0].rms_config_nm[j]:.3f} | {fit_cells} | '
                     f'{paper_rms[j]:.3f} | {held_cells} | {change:+.0%} ({best}) |')
    lines += ['', 'Body motion on the held-out run (tail, after 3 s):', '']
    for label, motion in [('paper', paper_motion)] + [(law, results[law][3]) for law in LAWS]:
        lines.append(f'- {label}: {motion.model_speed_m_s * 1e3:.1f} mm/s vs plant '
                     f'{motion.measured_speed_m_s * 1e3:.1f} mm/s ({motion.speed_error:+.0%}), '
                     f'direction {motion.angle_error_deg:+.1f} deg apart')
    lines += ['', _form(robot, held, results[best][4], best, paper_rms, held_bag)]
    return '\n'.join(lines), {law: results[law][1] for law in LAWS}


def _form(robot, held, fitted_model, law, paper_rms, held_bag) -> str:
    """Why the rest stays: what no re-scaling of the fitted torques can remove, and the
    servos' own share (tracking error, gear friction)."""
    rep = replay(fitted_model, held)
    t = held.t_effort_s
    ok = held.valid(t, transient_s=3.0)
    tau, meas = rep.at(t[ok], rep.tau), held.effort_nm[ok]
    corr = np.array([np.corrcoef(tau[:, j], meas[:, j])[0, 1] for j in range(tau.shape[1])])
    floor = rms(meas - meas.mean(axis=0)) * np.sqrt(np.maximum(0.0, 1.0 - corr ** 2))
    gain = np.sum(tau * meas, axis=0) / np.sum(tau * tau, axis=0)   # best scale per joint
    run = read_run(held_bag)
    source = CommandSource(held.t_command_s, held.q_command_rad, held.qd_command_rad_s,
                           held.qdd_command_rad_s2)
    q_cmd = source.sample(t[ok])[0]
    tracking = rms(run.joint_states.position[ok] - q_cmd)
    lines = [f'Why the held-out residual stays ({law} fit): per joint, the correlation of the '
             "fitted torque with the plant's, the residual no scaling of the fitted torque can "
             "remove (`RMS(plant) sqrt(1 - rho^2)`), the target (half the paper's residual), "
             'the scale of the fitted torque that would fit the joint best on its own (one '
             "set of ground constants scales every joint together), and the servo's tracking "
             'error (measured minus commanded angle):', '',
             '| joint | rho | residual floor (N m) | target (N m) | best scale | '
             'tracking error (deg) |', '|---|---:|---:|---:|---:|---:|']
    for j, name in enumerate(robot.joint_names):
        lines.append(f'| {name} | {corr[j]:.2f} | {floor[j]:.3f} | {0.5 * paper_rms[j]:.3f} | '
                     f'{gain[j]:.2f} | {math.degrees(tracking[j]):.2f} |')
    return '\n'.join(lines)


def over_current(fitted_by_law: dict, duration_s: float, tmp: Path) -> str:
    data = yaml.safe_load(resolve_config_path('fumsnake5.yaml').read_text())
    payload = copy.deepcopy(data)
    payload['robot']['links']['mass_kg'] = PAYLOAD_MASS_KG
    robot = parse_robot_config(payload)
    params = dataclasses.replace(preset('sidewinding'), amplitude_h_rad=HOT_AMPLITUDE_RAD,
                                 amplitude_v_rad=HOT_AMPLITUDE_RAD)
    bag = tmp / 'hot'
    summary = record(robot, params, duration_s, bag, seed=3)
    temperature, t_plant = summary['temperature_c'], summary['t']
    alarm = [float(t_plant[np.argmax(temperature[:, j] > offline_bag.TEMPERATURE_LIMIT_C)])
             if temperature[:, j].max() > offline_bag.TEMPERATURE_LIMIT_C else math.inf
             for j in range(temperature.shape[1])]
    rec = recording_from_run(read_run(bag), robot.joint_names, robot.link_names)
    thresholds = RiskThresholds.from_servo_model(
        robot.servo_model, thermal_time_constant_s=robot.servo_model.thermal_time_constant_s)
    models = {'paper': SnakeModel.from_config(robot)}
    for law, fitted in fitted_by_law.items():
        g = fitted.ground
        models[law] = SnakeModel.from_config(robot).with_ground(
            stiffness_n_m=g.stiffness_n_m, damping_n_s_m=g.damping_n_s_m,
            friction_tangential_s_m=g.friction_tangential_s_m,
            friction_normal_s_m=g.friction_normal_s_m, friction=g.friction,
            coulomb_tangential=g.coulomb_tangential, coulomb_normal=g.coulomb_normal,
            coulomb_regularisation_m_s=g.coulomb_regularisation_m_s)
    plant_rms = rms(summary['torque_nm'][t_plant >= 3.0])
    lines = [f'fumsnake5 with {PAYLOAD_MASS_KG} kg links (a payload), Eq. 21 at 30 deg, '
             f'{duration_s:g} s; continuous rating {thresholds.continuous_torque_nm:.2f} N m; '
             f"the plant's overheating alarm at {offline_bag.TEMPERATURE_LIMIT_C:g} degC. "
             'First WARN of the over-current monitor (torque after the first 3 s / heating) '
             'per joint, s:', '',
             '| joint | plant RMS (N m) | plant max temp (degC) | plant alarm (s) | '
             + ' | '.join(f'{name}: torque / heating' for name in models) + ' |',
             '|---|---:|---:|---:|' + '---|' * len(models)]
    flags = {}
    for name, model in models.items():
        rep = replay(model, rec, dt_s=1e-3)
        flags[name] = _first_flags(rep, rec, thresholds, robot.joint_names)
    for j, joint in enumerate(robot.joint_names):
        cells = ' | '.join(f'{_t(flags[n][0][j])} / {_t(flags[n][1][j])}' for n in models)
        lines.append(f'| {joint} | {plant_rms[j]:.2f} | {temperature[:, j].max():.1f} | '
                     f'{_t(alarm[j])} | {cells} |')
    return '\n'.join(lines)


PAYLOAD_MASS_KG = 1.6
TRANSIENT_S = 3.0


def _t(value: float) -> str:
    return 'never' if not math.isfinite(value) else f'{value:.1f}'


def _first_flags(rep, rec, thresholds, joints):
    """Offline replay through the monitor at the command rate: the first time each joint's
    torque check (after the start transient: the impulsive start's peaks) and heating check
    reach WARN."""
    monitor = OverCurrentMonitor(joints, thresholds)
    t = rec.t_command_s
    tau = rep.at(t, rep.tau)
    torque_at = np.full(len(joints), math.inf)
    heat_at = np.full(len(joints), math.inf)
    for k in range(1, len(t)):
        monitor.update(tau[k], t[k] - t[k - 1])
        for j, risk in enumerate(monitor.assess()):
            if risk.level >= Level.WARN:
                if risk.peak_torque_nm > thresholds.continuous_torque_nm and \
                        t[k] - t[0] >= TRANSIENT_S:
                    torque_at[j] = min(torque_at[j], t[k] - t[0])
                if risk.thermal_load > thresholds.thermal_warn:
                    heat_at[j] = min(heat_at[j], t[k] - t[0])
        monitor.reset_window()
    return torque_at, heat_at


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=60.0)
    parser.add_argument('--hot-duration', type=float, default=180.0)
    parser.add_argument('--out', type=Path, default=Path('.'))
    parser.add_argument('--config', action='append')
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        fitted = {}
        for config in args.config or ['paper_sim.yaml', 'fumsnake5.yaml']:
            text, fitted[config] = fits_and_held_out(config, args.duration, Path(tmp), args.out)
            print(text + '\n', flush=True)
        if 'fumsnake5.yaml' in fitted:
            print('### Over-current\n')
            print(over_current(fitted['fumsnake5.yaml'], args.hot_duration, Path(tmp)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
