"""Figures of one run: topic rates and gaps, joint tracking, predicted vs measured effort, risk.

Every function takes a :class:`~fumsnake_dynamics.analysis.bag.Run` and returns plain numbers,
so the summary text, the JSON and the tests all read the same figures.
"""

from __future__ import annotations

import numpy as np

from fumsnake_dynamics.analysis.bag import JointSeries, Run

LEVEL_NAMES = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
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
    """Per joint: peak |predicted| (N·m), and measured minus predicted effort (RMS, max)."""
    out = {}
    if run.predicted is None:
        return out
    for j, name in enumerate(run.predicted.names):
        predicted = run.predicted.effort[:, j]
        entry = {'peak_abs_predicted_nm': float(np.nanmax(np.abs(predicted)))
                 if np.any(np.isfinite(predicted)) else float('nan')}
        if run.joint_states is not None and name in run.joint_states.names:
            m = run.joint_states.names.index(name)
            measured = run.joint_states.effort[:, m]
            at_measured = _interp(run.predicted, 'effort', run.joint_states.t, j)
            residual = measured - at_measured
            ok = np.isfinite(residual)
            if np.any(ok):
                entry['residual_rms_nm'] = float(np.sqrt(np.mean(residual[ok] ** 2)))
                entry['residual_max_abs_nm'] = float(np.max(np.abs(residual[ok])))
                entry['peak_abs_measured_nm'] = float(np.nanmax(np.abs(measured)))
        out[name] = entry
    return out


def risk_figures(run: Run) -> dict:
    """Per diagnostic status name: worst level, seconds at WARN and at ERROR, first WARN time.

    A status holds its level until the next report of the same name.
    """
    by_name: dict[str, list] = {}
    for sample in run.diagnostics:
        by_name.setdefault(sample.name, []).append(sample)
    out = {}
    for name, samples in sorted(by_name.items()):
        samples.sort(key=lambda s: s.t)
        times = [s.t for s in samples] + [run.duration_s]
        held = {1: 0.0, 2: 0.0}
        for sample, t_next in zip(samples, times[1:], strict=True):
            if sample.level in held:
                held[sample.level] += max(0.0, t_next - sample.t)
        worst = max(s.level for s in samples)
        first_warn = next((s.t for s in samples if s.level in (1, 2)), None)
        out[name] = {'reports': len(samples), 'worst': LEVEL_NAMES.get(worst, str(worst)),
                     'warn_s': held[1], 'error_s': held[2], 'first_warn_s': first_warn,
                     'last_message': samples[-1].message}
    return out


def summarize(run: Run) -> dict:
    recording = None
    if run.recovery is not None:
        recording = run.recovery.as_dict()
        recording['text'] = run.recovery.lines(run.t0_ns)
    return {'bag': str(run.path), 'duration_s': run.duration_s, 'recording': recording,
            'topics': topic_figures(run), 'tracking': tracking_figures(run),
            'effort': effort_figures(run), 'diagnostics': risk_figures(run)}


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
        lines += ['', 'Effort (N·m)',
                  f'  {"joint":10} {"peak predicted":>14} {"peak measured":>13} '
                  f'{"residual rms":>12} {"residual max":>12}']
        for joint, f in summary['effort'].items():
            lines.append(f'  {joint:10} {f["peak_abs_predicted_nm"]:14.3f} '
                         f'{f.get("peak_abs_measured_nm", float("nan")):13.3f} '
                         f'{f.get("residual_rms_nm", float("nan")):12.3f} '
                         f'{f.get("residual_max_abs_nm", float("nan")):12.3f}')
    if summary['diagnostics']:
        lines += ['', 'Diagnostics (risk flags and health)',
                  f'  {"status":52} {"worst":>5} {"warn s":>7} {"error s":>7}  last message']
        for name, f in summary['diagnostics'].items():
            lines.append(f'  {name[:52]:52} {f["worst"]:>5} {f["warn_s"]:7.1f} '
                         f'{f["error_s"]:7.1f}  {f["last_message"][:60]}')
    return '\n'.join(lines) + '\n'
