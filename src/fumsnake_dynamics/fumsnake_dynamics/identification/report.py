"""What ``identify`` writes: the fitted robot config, a markdown report and a plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from fumsnake_description.robot_config import parse_robot_config, read_yaml
from fumsnake_dynamics.identification.fit import SYMBOLS, UNITS, FitResult
from fumsnake_dynamics.identification.recording import Recording, SensorNoise

#: Ground keys of the robot file written for each law (beyond the spring-damper's).
_LAW_KEYS = ('friction_tangential_s_m', 'friction_normal_s_m', 'coulomb_tangential',
             'coulomb_normal', 'coulomb_regularisation_m_s')


def fitted_config(config_path: Path, result: FitResult) -> tuple[str, object]:
    """The input robot file with its ``ground:`` section replaced by the fitted one.

    Returns ``(yaml_text, RobotConfig)``; the text is validated by the loader before it is
    returned (comments of the input file are not kept: a header says where it came from).
    """
    data = read_yaml(Path(config_path))
    ground = data['robot']['ground']
    fitted = result.ground
    ground['stiffness_n_m'] = _round(fitted['stiffness_n_m'])
    ground['damping_n_s_m'] = _round(fitted['damping_n_s_m'])
    ground['friction'] = result.friction
    for key in _LAW_KEYS:
        if key.startswith('coulomb') and result.friction == 'viscous':
            ground.pop(key, None)
            continue
        ground[key] = _round(fitted[key])
    header = (f'# Fitted by `identify` from {config_path} ({result.friction} friction; values '
              f'with 95 % intervals in the report).\n')
    text = header + yaml.safe_dump(data, sort_keys=False)
    config = parse_robot_config(yaml.safe_load(text), source='<fitted>')
    return text, config


def _round(value: float) -> float:
    return float(f'{value:.6g}')


def format_report(result: FitResult, recording: Recording, noise: SensorNoise, *,
                  joint_names, title: str = '') -> str:
    """Markdown: the fitted values with 95 % intervals, the weights, the residual RMS per joint
    before and after, the body's direction and speed against the measured one."""
    lines = [f'# Identification{": " + title if title else ""}', '',
             f'- recording: {recording.source or "(in memory)"}; '
             f'{recording.end_s - recording.start_s:.1f} s of commands',
             *[f'- {note}' for note in recording.notes],
             f'- friction law fitted: **{result.friction}**; {result.iterations} iterations, '
             f'{result.evaluations} replays, {result.elapsed_s:.1f} s',
             f'- weights: effort sigma {noise.effort_sigma_nm * 1e3:.1f} mN m (Present Load '
             f'count {noise.effort_count_nm * 1e3:.2f} mN m, accuracy '
             f'{noise.effort_accuracy_fraction:.0%} of full scale); load cells '
             f'{noise.normal_sigma_n(np.array([0.0]))[0]:.3f} N + '
             f'{noise.cell_gain_scatter:.1%} of the force; body velocity '
             f'{noise.motion_sigma_m_s * 1e3:.0f} mm/s',
             '- block balancing (misfit at the start, in sigmas): ' + ', '.join(
                 f'{k} {v:.1f}' for k, v in result.block_scales.items()),
             f'- robust cost {result.cost_start:.4g} -> {result.cost:.4g}; misfit scale '
             f's^2 = {result.s2:.3g} over {result.n_residuals} residuals', '',
             '| constant | start | fitted | 95 % interval | unit |', '|---|---:|---:|---|---|']
    for name in result.names:
        low, high = result.ci95[name]
        lines.append(f'| {SYMBOLS[name]} | {result.start[name]:.4g} | '
                     f'{result.values[name]:.4g} | [{low:.4g}, {high:.4g}] | {UNITS[name]} |')
    lines += ['', '| joint | residual RMS, input config (N m) | fit start (N m) | fitted (N m) '
              '| change from the input |', '|---|---:|---:|---:|---:|']
    for j, name in enumerate(joint_names):
        a, s, b = result.rms_config_nm[j], result.rms_start_nm[j], result.rms_nm[j]
        lines.append(f'| {name} | {a:.3f} | {s:.3f} | {b:.3f} | {b / a - 1.0:+.0%} |')
    for label, motion in (('input config', result.motion_config),
                          ('fitted', result.motion)):
        if motion is not None:
            lines.append(f'- body motion ({label}): model {motion.model_speed_m_s * 1e3:.1f} '
                         f'mm/s vs measured {motion.measured_speed_m_s * 1e3:.1f} mm/s '
                         f'({motion.speed_error:+.0%}), direction '
                         f'{motion.angle_error_deg:+.1f} deg apart')
    return '\n'.join(lines) + '\n'


def plot(result: FitResult, recording: Recording, path: Path, *, joint_names,
         window_s: float = 6.0) -> Path:
    """Measured vs the input config's vs the fitted torques over a window, RMS bars."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    n = len(joint_names)
    fig, axes = plt.subplots(n + 1, 1, figsize=(10, 1.6 * n + 3.0), squeeze=False)
    t = recording.t_effort_s
    end = recording.end_s
    sel = (t >= max(recording.start_s, end - window_s)) & (t <= end)
    start_tau = result.replay_config.at(t[sel], result.replay_config.tau)
    fit_tau = result.replay.at(t[sel], result.replay.tau)
    for j, name in enumerate(joint_names):
        ax = axes[j, 0]
        ax.plot(t[sel], recording.effort_nm[sel, j], 'k', lw=1.0, label='measured')
        ax.plot(t[sel], start_tau[:, j], 'tab:blue', lw=0.8, label='input config')
        ax.plot(t[sel], fit_tau[:, j], 'tab:red', lw=0.8, label='fitted')
        ax.set_ylabel(f'{name}\nN m', fontsize=8)
        if j == 0:
            ax.legend(loc='upper right', fontsize=7, ncol=3)
    ax = axes[n, 0]
    x = np.arange(n)
    ax.bar(x - 0.2, result.rms_config_nm, 0.4, label='input config')
    ax.bar(x + 0.2, result.rms_nm, 0.4, label='fitted')
    ax.set_xticks(x, joint_names, fontsize=7)
    ax.set_ylabel('residual RMS, N m', fontsize=8)
    ax.legend(fontsize=7)
    fig.suptitle(f'identify ({result.friction}): torques, last {window_s:g} s')
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
