"""Figures of one run: topic rates and gaps, joint tracking, predicted vs measured effort, risk.

Every function takes a :class:`~fumsnake_runs.bag.Run` and returns plain numbers,
so the summary text, the JSON and the tests all read the same figures.
"""

from __future__ import annotations

import numpy as np

from fumsnake_nodekit.levels import Level, level_name
from fumsnake_nodekit.startup import CONNECTING_KEY
from fumsnake_runs.bag import JointSeries, Run

#: A gap: more than this many median periods between two messages of one topic.
GAP_FACTOR = 3.0
#: Lags searched when estimating the servo's tracking delay (s).
MAX_LAG_S = 0.3
#: Tracking is also judged after this warm-up (s after the first measurement that has a command
#: to compare with: the driver usually reports before the gait starts): the driver's start-up
#: ramp and the gait's ramp-in are over by then.
WARMUP_S = 3.0


def topic_figures(run: Run) -> dict:
    """Per topic: type, count, mean rate (Hz), largest interval (s), gaps (count)."""
    out = {}
    for topic, stats in sorted(run.topics.items()):
        t = np.asarray(stats.receive_s)
        intervals = np.diff(t)
        entry = {'type': stats.msgtype, 'count': int(t.size), 'rate_hz': 0.0,
                 'max_interval_s': 0.0, 'gaps': 0}
        if intervals.size:
            span = t[-1] - t[0]
            entry['rate_hz'] = float((t.size - 1) / span) if span > 0 else 0.0
            entry['max_interval_s'] = float(intervals.max())
            median = float(np.median(intervals))
            if median > 0:
                entry['gaps'] = int(np.count_nonzero(intervals > GAP_FACTOR * median))
        out[topic] = entry
    return out


def _interp(series: JointSeries, field: str, t: np.ndarray, joint: int) -> np.ndarray:
    values = getattr(series, field)[:, joint]
    ok = np.isfinite(values)
    if np.count_nonzero(ok) < 2:
        return np.full(t.shape, np.nan)
    out = np.interp(t, series.t[ok], values[ok], left=np.nan, right=np.nan)
    return out


def tracking_figures(run: Run) -> dict:
    """Measured minus commanded joint angle, per joint: RMS, max (rad), estimated lag (s).

    The command is interpolated at each measurement's stamp. The lag is the delay of the
    command that minimises the RMS error (searched 0 .. MAX_LAG_S in 5 ms steps): the servo's
    response time, which is part of the raw error.
    """
    if run.commands is None or run.joint_states is None:
        return {}
    out = {}
    for j, name in enumerate(run.joint_states.names):
        if name not in run.commands.names:
            continue
        c = run.commands.names.index(name)
        t = run.joint_states.t
        measured = run.joint_states.position[:, j]
        commanded = _interp(run.commands, 'position', t, c)
        error = measured - commanded
        ok = np.isfinite(error)
        if not np.any(ok):
            continue
        best_lag, best_rms = 0.0, float(np.sqrt(np.mean(error[ok] ** 2)))
        for lag in np.arange(0.005, MAX_LAG_S + 1e-9, 0.005):
            shifted = measured - _interp(run.commands, 'position', t - lag, c)
            good = np.isfinite(shifted)
            if np.count_nonzero(good) > 0.5 * np.count_nonzero(ok):
                rms = float(np.sqrt(np.mean(shifted[good] ** 2)))
                if rms < best_rms:
                    best_lag, best_rms = float(lag), rms
        steady = ok & (t >= t[ok][0] + WARMUP_S)
        out[name] = {'rms_rad': float(np.sqrt(np.mean(error[ok] ** 2))),
                     'max_abs_rad': float(np.max(np.abs(error[ok]))),
                     'steady_rms_rad': float(np.sqrt(np.mean(error[steady] ** 2)))
                     if np.any(steady) else float('nan'),
                     'steady_max_abs_rad': float(np.max(np.abs(error[steady])))
                     if np.any(steady) else float('nan'),
                     'lag_s': best_lag, 'rms_after_lag_rad': best_rms,
                     'max_abs_commanded_rad': float(np.nanmax(np.abs(
                         run.commands.position[:, c]))),
                     'max_abs_measured_rad': float(np.nanmax(np.abs(measured)))}
    return out


def effort_figures(run: Run) -> dict:
    """Per joint, from two independent sources, the model (``predicted``) and the servos
    (``measured``: Present Load, on the simulated robot the plant's physics): peaks, RMS and
    measured minus predicted (RMS, max); with the plant's ground truth also the torque it
    delivered and how far the servos' reading is from it (N·m). RMS over the steady stretch
    (after the first ``WARMUP_S``)."""
    out = {}
    states = run.joint_states
    names = (run.predicted.names if run.predicted is not None
             else states.names if states is not None else ())
    for name in names:
        entry = {}
        steady = None
        if states is not None and name in states.names:
            m = states.names.index(name)
            measured = states.effort[:, m]
            steady = states.t > states.t[0] + WARMUP_S
            entry['peak_abs_measured_nm'] = _peak(measured)
            entry['rms_measured_nm'] = _rms(measured[steady])
        if run.predicted is not None:
            j = run.predicted.names.index(name)
            predicted = run.predicted.effort[:, j]
            entry['peak_abs_predicted_nm'] = _peak(predicted)
            entry['rms_predicted_nm'] = _rms(predicted[run.predicted.t
                                                       > run.predicted.t[0] + WARMUP_S])
            if steady is not None:
                residual = measured - _interp(run.predicted, 'effort', states.t, j)
                ok = np.isfinite(residual)
                if np.any(ok):
                    entry['residual_rms_nm'] = float(np.sqrt(np.mean(residual[ok] ** 2)))
                    entry['residual_max_abs_nm'] = float(np.max(np.abs(residual[ok])))
        truth = run.plant_joints
        if truth is not None and name in truth.names:
            k = truth.names.index(name)
            entry['rms_plant_nm'] = _rms(truth.effort[truth.t > truth.t[0] + WARMUP_S, k])
            if steady is not None:
                off = measured[steady] - _interp(truth, 'effort', states.t[steady], k)
                entry['measured_minus_plant_rms_nm'] = _rms(off)
        out[name] = entry
    return out


def _peak(values) -> float:
    values = np.asarray(values, dtype=float)
    return float(np.nanmax(np.abs(values))) if np.any(np.isfinite(values)) else float('nan')


def _rms(values) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values ** 2))) if values.size else float('nan')


def odometry_figures(run: Run) -> dict | None:
    """The model's odometry against the plant's ground truth, over the stretch both cover
    after the first ``WARMUP_S``: how far and which way the tail link went in each (the model's
    ``odom`` and the plant's ``world`` both start with the body along +x when the scene's start
    yaw is 0), and their speed and heading change. None without both."""
    model, plant = run.model_odometry, run.plant_odometry
    if model is None or plant is None:
        return None
    start = max(model.t[0], plant.t[0]) + WARMUP_S
    end = min(model.t[-1], plant.t[-1])
    if end - start < 1.0:
        return None
    out = {'window_s': [float(start), float(end)]}
    moved = {}
    for name, series in (('model', model), ('plant', plant)):
        xy = np.array([np.interp([start, end], series.t, series.xy[:, i]) for i in (0, 1)]).T
        yaw = np.unwrap(series.yaw)
        delta = xy[1] - xy[0]
        moved[name] = delta
        out[name] = {'dx_m': float(delta[0]), 'dy_m': float(delta[1]),
                     'speed_m_s': float(np.linalg.norm(delta) / (end - start)),
                     'heading_change_deg': float(np.degrees(np.interp(end, series.t, yaw)
                                                            - np.interp(start, series.t, yaw)))}
    m, p = moved['model'], moved['plant']
    if np.linalg.norm(m) > 1e-6 and np.linalg.norm(p) > 1e-6:
        out['direction_error_deg'] = float(np.degrees(np.arctan2(m[0] * p[1] - m[1] * p[0],
                                                                 m @ p)))
        out['speed_error'] = out['model']['speed_m_s'] / out['plant']['speed_m_s'] - 1.0
    return out


def risk_figures(run: Run) -> dict:
    """Per diagnostic status name: worst level, seconds at WARN and at ERROR, first WARN time,
    and how long its node was connecting at start.

    A status holds its level until the next report of the same name. The reports a node sends
    while it is still connecting to its hardware at start (key ``connecting`` true:
    fumsnake_nodekit.startup; WARN, or STALE for values not read yet) are its start-up,
    not its health: they count in ``connecting_s`` (from the first report to the first one
    that is not connecting), not in the worst level or the WARN/ERROR seconds; ``worst`` is
    ``-`` for a status that never finished connecting.
    """
    by_name: dict[str, list] = {}
    for sample in run.diagnostics:
        by_name.setdefault(sample.name, []).append(sample)
    out = {}
    for name, samples in sorted(by_name.items()):
        samples.sort(key=lambda s: s.t)
        times = [s.t for s in samples] + [run.duration_s]
        held = {Level.WARN: 0.0, Level.ERROR: 0.0}
        connecting = [s.values.get(CONNECTING_KEY) in ('True', True) for s in samples]
        up = next((k for k, c in enumerate(connecting) if not c), None)
        health = [] if up is None else [s for s, c in zip(samples, connecting, strict=True)
                                        if not c]
        for sample, t_next, c in zip(samples, times[1:], connecting, strict=True):
            if sample.level in held and not c:
                held[sample.level] += max(0.0, t_next - sample.t)
        worst = level_name(max(s.level for s in health)) if health else '-'
        first_warn = next((s.t for s in health if s.level in held), None)
        connecting_s = ((samples[up].t if up is not None else run.duration_s) - samples[0].t
                        if connecting[0] else 0.0)
        out[name] = {'reports': len(samples), 'worst': worst,
                     'warn_s': held[Level.WARN], 'error_s': held[Level.ERROR],
                     'first_warn_s': first_warn, 'connecting_s': connecting_s,
                     'last_message': samples[-1].message}
    return out


def summarize(run: Run) -> dict:
    recording = None
    if run.recovery is not None:
        recording = run.recovery.as_dict()
        recording['text'] = run.recovery.lines(run.t0_ns)
    return {'bag': str(run.path), 'duration_s': run.duration_s, 'recording': recording,
            'topics': topic_figures(run), 'tracking': tracking_figures(run),
            'effort': effort_figures(run), 'odometry': odometry_figures(run),
            'diagnostics': risk_figures(run)}


def summary_text(summary: dict) -> str:
    """The human-readable summary of :func:`summarize`."""
    deg = 180.0 / np.pi
    lines = [f'Run {summary["bag"]}: {summary["duration_s"]:.2f} s']
    if summary.get('recording'):
        lines += summary['recording']['text']
    lines += ['', 'Topics', f'  {"topic":44} {"type":36} {"count":>7} {"rate Hz":>8} '
              f'{"max gap s":>9} {"gaps":>4}']
    for topic, f in summary['topics'].items():
        lines.append(f'  {topic:44} {f["type"]:36} {f["count"]:7d} {f["rate_hz"]:8.1f} '
                     f'{f["max_interval_s"]:9.3f} {f["gaps"]:4d}')
    if summary['tracking']:
        lines += ['', f'Joint tracking (measured - commanded; "steady": after the first '
                      f'{WARMUP_S:g} s)',
                  f'  {"joint":10} {"rms deg":>8} {"max deg":>8} {"steady rms":>10} '
                  f'{"steady max":>10} {"lag ms":>7} {"rms after lag":>13}']
        for joint, f in summary['tracking'].items():
            lines.append(f'  {joint:10} {f["rms_rad"] * deg:8.2f} {f["max_abs_rad"] * deg:8.2f} '
                         f'{f["steady_rms_rad"] * deg:10.2f} '
                         f'{f["steady_max_abs_rad"] * deg:10.2f} '
                         f'{f["lag_s"] * 1e3:7.0f} {f["rms_after_lag_rad"] * deg:13.2f}')
    if summary['effort']:
        nan = float('nan')
        lines += ['', 'Effort (N·m; RMS after the first '
                      f'{WARMUP_S:g} s): the model (predicted) against the servos (measured, on '
                      'the simulated robot the plant); plant = its delivered torque',
                  f'  {"joint":10} {"peak pred":>9} {"peak meas":>9} {"rms pred":>8} '
                  f'{"rms meas":>8} {"residual rms":>12} {"residual max":>12} '
                  f'{"rms plant":>9} {"meas-plant":>10}']
        for joint, f in summary['effort'].items():
            lines.append(f'  {joint:10} {f.get("peak_abs_predicted_nm", nan):9.3f} '
                         f'{f.get("peak_abs_measured_nm", nan):9.3f} '
                         f'{f.get("rms_predicted_nm", nan):8.3f} '
                         f'{f.get("rms_measured_nm", nan):8.3f} '
                         f'{f.get("residual_rms_nm", nan):12.3f} '
                         f'{f.get("residual_max_abs_nm", nan):12.3f} '
                         f'{f.get("rms_plant_nm", nan):9.3f} '
                         f'{f.get("measured_minus_plant_rms_nm", nan):10.3f}')
    odometry = summary.get('odometry')
    if odometry:
        t0, t1 = odometry['window_s']
        lines += ['', f"Body motion, {t0:.1f}-{t1:.1f} s (tail link): the model's odometry "
                      "against the plant's ground truth"]
        for name in ('model', 'plant'):
            f = odometry[name]
            lines.append(f'  {name:6} moved ({f["dx_m"]:+.3f}, {f["dy_m"]:+.3f}) m, '
                         f'{f["speed_m_s"]:.3f} m/s, heading {f["heading_change_deg"]:+.0f} deg')
        if 'direction_error_deg' in odometry:
            lines.append(f'  direction error {odometry["direction_error_deg"]:+.0f} deg, speed '
                         f'error {odometry["speed_error"] * 100:+.0f} %')
    if summary['diagnostics']:
        lines += ['', 'Diagnostics (risk flags and health; "connecting": its node connecting to '
                      'its hardware at start, left out of the rest)',
                  f'  {"status":52} {"worst":>5} {"warn s":>7} {"error s":>7} '
                  f'{"connecting s":>12}  last message']
        for name, f in summary['diagnostics'].items():
            lines.append(f'  {name[:52]:52} {f["worst"]:>5} {f["warn_s"]:7.1f} '
                         f'{f["error_s"]:7.1f} {f.get("connecting_s", 0.0):12.1f}  '
                         f'{f["last_message"][:60]}')
    return '\n'.join(lines) + '\n'
