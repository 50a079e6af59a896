"""figures on a simulated run with the plant's ground truth: effort from two sources,
and the model's odometry against the plant's (runs built in memory, figures worked out here)."""

import math

import numpy as np
import pytest

from fumsnake_runs.bag import JointSeries, PoseSeries, Run
from fumsnake_runs.figures import (
    WARMUP_S,
    effort_figures,
    odometry_figures,
    summarize,
    summary_text,
)

NAMES = ('joint1_h', 'joint1_v')


def joints(t, effort):
    nan = np.full((len(t), 2), np.nan)
    return JointSeries(t, NAMES, nan, nan, effort)


def run_of(**kw) -> Run:
    return Run(path='mem', t0_ns=0, duration_s=10.0, topics={}, commands=None,
               joint_states=kw.pop('joint_states', None), predicted=kw.pop('predicted', None),
               diagnostics=[], **kw)


def test_effort_from_model_servos_and_plant():
    t = np.arange(0.0, 10.0, 0.01)
    plant = np.column_stack([np.sin(t), 2 * np.cos(t)])
    measured = plant + [0.05, -0.05]                       # the servos' reading, offset
    predicted = 0.5 * plant                                 # the model, half the torque
    figures = effort_figures(run_of(joint_states=joints(t, measured),
                                    predicted=joints(t, predicted),
                                    plant_joints=joints(t, plant)))
    steady = t > WARMUP_S
    f = figures['joint1_v']
    assert f['rms_plant_nm'] == pytest.approx(np.sqrt(np.mean(plant[steady, 1] ** 2)))
    assert f['measured_minus_plant_rms_nm'] == pytest.approx(0.05)
    assert f['rms_predicted_nm'] == pytest.approx(0.5 * f['rms_plant_nm'])
    residual = measured[:, 1] - predicted[:, 1]
    assert f['residual_rms_nm'] == pytest.approx(np.sqrt(np.mean(residual ** 2)))
    assert f['peak_abs_measured_nm'] == pytest.approx(2.05, abs=1e-3)


def test_without_the_model_the_servos_and_the_plant_are_still_reported():
    t = np.arange(0.0, 10.0, 0.01)
    plant = np.column_stack([np.sin(t), np.cos(t)])
    figures = effort_figures(run_of(joint_states=joints(t, plant), plant_joints=joints(t, plant)))
    assert set(figures) == set(NAMES)
    assert 'residual_rms_nm' not in figures['joint1_h']
    assert figures['joint1_h']['measured_minus_plant_rms_nm'] == pytest.approx(0.0, abs=1e-12)


def poses(t, x, y, yaw):
    return PoseSeries(t, np.column_stack([x, y]), yaw)


def test_odometry_direction_and_speed_against_the_plant():
    t = np.arange(0.0, 20.0, 0.02)
    # the plant's tail goes at 3 cm/s towards 120 deg and turns by 0.5 deg/s; the model's at
    # 2.4 cm/s towards 100 deg without turning
    plant = poses(t, 0.03 * t * math.cos(math.radians(120)),
                  0.03 * t * math.sin(math.radians(120)), np.radians(0.5) * t)
    model = poses(t, 0.024 * t * math.cos(math.radians(100)),
                  0.024 * t * math.sin(math.radians(100)), np.zeros_like(t))
    figures = odometry_figures(run_of(plant_odometry=plant, model_odometry=model))
    start, end = figures['window_s']
    assert start == pytest.approx(WARMUP_S) and end == pytest.approx(t[-1])
    assert figures['plant']['speed_m_s'] == pytest.approx(0.03)
    assert figures['model']['speed_m_s'] == pytest.approx(0.024)
    assert figures['direction_error_deg'] == pytest.approx(20.0)
    assert figures['speed_error'] == pytest.approx(-0.2)
    assert figures['plant']['heading_change_deg'] == pytest.approx(0.5 * (end - start))
    text = summary_text({**summarize(run_of(plant_odometry=plant, model_odometry=model)),
                         'bag': 'mem'})
    assert 'direction error +20 deg, speed error -20 %' in text


def test_no_odometry_figures_without_both_sources():
    t = np.arange(0.0, 5.0, 0.02)
    assert odometry_figures(run_of(plant_odometry=poses(t, t, t, t))) is None
