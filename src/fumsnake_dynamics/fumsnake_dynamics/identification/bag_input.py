"""A recorded run (:func:`fumsnake_runs.bag.read_run`) as a :class:`Recording`.

- Commands: ``/fumsnake/joint_commands`` (positions, velocities and, when recorded, the
  accelerations; else differentiated from the velocities), in the robot's joint order; repeated
  stamps are dropped (the first one is kept).
- Efforts: ``/joint_states`` (the servos' Present Load in N m).
- Link forces: the load cells' ``/fumsnake/<link>/contact_wrench``; when a run has none (the
  link boards were off), the plant's truth ``/fumsnake/plant/<link>/contact_wrench`` if
  ``truth_forces`` allows it (a note says so).
- Body motion: the plant's ``/fumsnake/plant/odometry`` (link1) when present.
- Fault windows: every non-OK ``/diagnostics`` status of the hardware
  (:func:`~.recording.fault_spans`).
"""

from __future__ import annotations

import numpy as np

from fumsnake_dynamics.identification.errors import NotEnoughData
from fumsnake_dynamics.identification.recording import (
    DEFAULT_FAULT_MARGIN_S,
    Recording,
    fault_spans,
)
from fumsnake_runs.bag import Run


def _reorder(series, names: tuple[str, ...], what: str) -> list[np.ndarray]:
    index = {n: i for i, n in enumerate(series.names)}
    missing = [n for n in names if n not in index]
    if missing:
        raise NotEnoughData(f'{what} lack the joints {missing} of the robot config '
                            f'(the bag has {list(series.names)}): is it the right --config?')
    cols = [index[n] for n in names]
    out = [series.position[:, cols], series.velocity[:, cols], series.effort[:, cols]]
    out.append(None if series.acceleration is None else series.acceleration[:, cols])
    return out


def recording_from_run(run: Run, joint_names: tuple[str, ...], link_names: tuple[str, ...], *,
                       truth_forces: bool = True,
                       fault_margin_s: float = DEFAULT_FAULT_MARGIN_S) -> Recording:
    """The identification's view of a bag (see the module docstring).

    Raises:
        NotEnoughData: no commands, no efforts, or joints that do not match the robot.
    """
    notes = []
    if run.commands is None or len(run.commands.t) < 2:
        raise NotEnoughData(f'{run.path}: no /fumsnake/joint_commands to replay')
    if run.joint_states is None:
        raise NotEnoughData(f'{run.path}: no /joint_states efforts to fit to')
    q, qd, _, qdd = _reorder(run.commands, joint_names, 'the commands')
    t_c = run.commands.t
    keep = np.concatenate(([True], np.diff(t_c) > 0.0))
    if not np.all(keep):
        notes.append(f'{int(np.sum(~keep))} commands with a repeated stamp dropped')
    t_c, q, qd = t_c[keep], q[keep], qd[keep]
    finite = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(qd), axis=1)
    t_c, q, qd = t_c[finite], q[finite], qd[finite]
    if qdd is None or not np.all(np.isfinite(qdd[keep][finite])):
        qdd = np.gradient(qd, t_c, axis=0)
        notes.append('command accelerations differentiated from the velocities')
    else:
        qdd = qdd[keep][finite]
    _, _, effort, _ = _reorder(run.joint_states, joint_names, '/joint_states')
    forces = []
    source = 'load cells'
    for link in link_names:
        series = run.wrenches.get(f'/fumsnake/{link}/contact_wrench')
        if series is None and truth_forces:
            series = run.wrenches.get(f'/fumsnake/plant/{link}/contact_wrench')
            if series is not None:
                source = "the plant's truth"
        forces.append((series.t, series.force) if series is not None
                      else (np.zeros(0), np.zeros((0, 3))))
    if any(len(t) for t, _ in forces):
        notes.append(f'link forces from {source}')
    else:
        notes.append('no contact wrenches: normal forces not fitted')
    pose = run.plant_odometry
    if pose is None:
        notes.append('no plant odometry: body motion not fitted')
    spans = fault_spans(run.diagnostics, margin_s=fault_margin_s)
    if spans:
        notes.append(f'{len(spans)} fault window(s) excluded, '
                     f'{sum(b - a for a, b in spans):.1f} s in all')
    return Recording(
        joint_names=tuple(joint_names), t_command_s=t_c, q_command_rad=q,
        qd_command_rad_s=qd, qdd_command_rad_s2=qdd, t_effort_s=run.joint_states.t,
        effort_nm=effort, link_forces=tuple(forces),
        t_pose_s=None if pose is None else pose.t, pose_xy_m=None if pose is None else pose.xy,
        pose_yaw_rad=None if pose is None else pose.yaw, excluded_s=spans,
        source=str(run.path), notes=tuple(notes))
