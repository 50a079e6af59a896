"""Plots of one run (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fumsnake_runs.bag import Run


def _figure(n_panels: int, title: str):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    cols = 2
    rows = max(1, (n_panels + 1) // 2)
    fig, axes = plt.subplots(rows, cols, figsize=(12, 2.2 * rows + 0.8), sharex=True,
                             squeeze=False)
    fig.suptitle(title)
    return plt, fig, axes.ravel()


def _save_panels(plt, fig, axes, path: Path) -> Path:
    """Legend on the first panel, time axis on the bottom row, then :func:`_save`."""
    axes[0].legend(fontsize=8)
    for ax in axes[-2:]:
        ax.set_xlabel('t (s)')
    return _save(plt, fig, path)


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_tracking(run: Run, path: Path) -> Path | None:
    """Commanded vs measured joint angle, one panel per joint."""
    if run.commands is None or run.joint_states is None:
        return None
    names = run.joint_states.names
    plt, fig, axes = _figure(len(names), 'Commanded vs measured joint angle')
    for ax, name in zip(axes, names, strict=False):
        j = names.index(name)
        if name in run.commands.names:
            c = run.commands.names.index(name)
            ax.plot(run.commands.t, np.degrees(run.commands.position[:, c]), label='commanded')
        ax.plot(run.joint_states.t, np.degrees(run.joint_states.position[:, j]),
                label='measured')
        ax.set_title(name, fontsize=9)
        ax.set_ylabel('deg')
    return _save_panels(plt, fig, axes, path)


def plot_effort(run: Run, path: Path) -> Path | None:
    """Predicted vs measured effort (and the plant's delivered torque), one panel per joint."""
    if run.predicted is None and run.joint_states is None:
        return None
    names = (run.predicted or run.joint_states).names
    plt, fig, axes = _figure(len(names), 'Predicted vs measured effort')
    for ax, name in zip(axes, names, strict=False):
        if run.predicted is not None and name in run.predicted.names:
            p = run.predicted.names.index(name)
            ax.plot(run.predicted.t, run.predicted.effort[:, p], label='predicted')
        if run.joint_states is not None and name in run.joint_states.names:
            m = run.joint_states.names.index(name)
            ax.plot(run.joint_states.t, run.joint_states.effort[:, m], label='measured',
                    alpha=0.8)
        if run.plant_joints is not None and name in run.plant_joints.names:
            k = run.plant_joints.names.index(name)
            ax.plot(run.plant_joints.t, run.plant_joints.effort[:, k], label='plant (truth)',
                    alpha=0.6, linewidth=0.8)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel('N·m')
    return _save_panels(plt, fig, axes, path)


def plot_risk(run: Run, path: Path) -> Path | None:
    """Level of every diagnostic status over time (0 OK, 1 WARN, 2 ERROR, 3 STALE)."""
    names = sorted({s.name for s in run.diagnostics})
    if not names:
        return None
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(12, 0.28 * len(names) + 1.5))
    for row, name in enumerate(names):
        samples = sorted((s for s in run.diagnostics if s.name == name), key=lambda s: s.t)
        t = [s.t for s in samples] + [run.duration_s]
        for sample, t_next in zip(samples, t[1:], strict=True):
            color = {0: '#4caf50', 1: '#ffb300', 2: '#e53935'}.get(sample.level, '#9e9e9e')
            ax.barh(row, t_next - sample.t, left=sample.t, color=color, height=0.8)
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels([n[:48] for n in names], fontsize=7)
    ax.set_xlabel('t (s)')
    ax.set_title('Diagnostics over time (green OK, amber WARN, red ERROR, grey STALE)')
    return _save(plt, fig, path)
