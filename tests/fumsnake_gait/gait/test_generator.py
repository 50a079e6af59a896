"""Gait generator: ramps, blends, stop, limits. No step in position or velocity, ever."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from fumsnake_gait.gait import (
    GaitGenerator,
    GaitParams,
    GaitState,
    GeneratorSettings,
    InvalidGaitParameters,
    Sample,
    eq20,
    preset,
)

LIMIT = math.radians(30.0)
SETTINGS = GeneratorSettings(n_universal_joints=4, joint_limit_rad=LIMIT, max_speed_rad_s=6.0,
                             ramp_s=2.0, blend_s=1.0)


def smooth(u):
    """Quintic smoothstep, written out independently of the module."""
    u = min(max(u, 0.0), 1.0)
    return 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5


def run(generator, times, events):
    """Sample ``generator`` at ``times``, firing ``events`` (time -> callable) on the way."""
    pending = sorted(events.items())
    q, qd, qdd = [], [], []
    for t in times:
        while pending and pending[0][0] <= t:
            pending.pop(0)[1](generator)
        s = generator.command(t).sample
        q.append(s.q)
        qd.append(s.qd)
        qdd.append(s.qdd)
    return np.array(q), np.array(qd), np.array(qdd)


def test_start_ramps_amplitude_in_from_straight_pose():
    gen = GaitGenerator(SETTINGS, preset('sidewinding'))
    assert gen.state(0.0) is GaitState.IDLE
    np.testing.assert_array_equal(gen.command(0.0).sample.q, np.zeros(8))
    t0 = 3.0
    assert gen.start(t0)
    np.testing.assert_array_equal(gen.command(t0).sample.qd, np.zeros(8))
    for t in (3.0, 3.4, 4.0, 4.9, 5.0, 6.3):
        wave = eq20(preset('sidewinding'), 4, t - t0)
        expected = smooth((t - t0) / 2.0) * wave.q
        np.testing.assert_allclose(gen.command(t).sample.q, expected, atol=1e-12)
    assert gen.state(4.0) is GaitState.STARTING
    assert gen.state(5.0) is GaitState.WALKING


def test_stop_ramps_down_to_straight_and_idles():
    gen = GaitGenerator(SETTINGS, preset('sidewinding'))
    gen.start(0.0)
    assert not gen.start(1.0)  # already starting
    assert gen.stop(5.0)
    assert gen.state(6.0) is GaitState.STOPPING
    final = gen.command(7.0).sample
    np.testing.assert_array_equal(final.q, np.zeros(8))
    np.testing.assert_array_equal(final.qd, np.zeros(8))
    assert gen.state(7.0) is GaitState.IDLE
    assert not gen.stop(8.0)


def test_parameter_change_blends_to_the_new_wave_with_continuous_phase():
    gen = GaitGenerator(SETTINGS, preset('sidewinding'))
    gen.start(0.0)
    new = preset('lateral_undulation')
    gen.set_params(new, 10.0)
    # during the blend: the weighted mix of old and new (computed here independently)
    t = 10.4
    w = smooth(0.4)
    expected = (1 - w) * eq20(preset('sidewinding'), 4, t).q + w * eq20(new, 4, t).q
    np.testing.assert_allclose(gen.command(t).sample.q, expected, atol=1e-12)
    # after the blend the command is the new wave, phase-continuous with the old one (same omega)
    t = 12.0
    np.testing.assert_allclose(gen.command(t).sample.q, eq20(new, 4, t).q, atol=1e-12)


def test_rejected_parameters_leave_the_gait_untouched():
    gen = GaitGenerator(SETTINGS, preset('sidewinding'))
    gen.start(0.0)
    before = [gen.command(t).sample.q.copy() for t in (5.0, 5.5)]
    bad = GaitParams(**{**preset('sidewinding').__dict__, 'amplitude_h_rad': math.radians(40)})
    with pytest.raises(InvalidGaitParameters, match='exceeds the joint limit'):
        gen.set_params(bad, 5.0)
    assert gen.params == preset('sidewinding')
    after = [gen.command(t).sample.q for t in (5.0, 5.5)]
    np.testing.assert_array_equal(before, after)


def _assert_smooth(times, q, qd, qdd):
    """q is C1 and qd is C1 at every sample: central differences agree with the rates."""
    dt = times[1] - times[0]
    fd_q = (q[2:] - q[:-2]) / (2 * dt)
    fd_qd = (qd[2:] - qd[:-2]) / (2 * dt)
    np.testing.assert_allclose(fd_q, qd[1:-1], atol=2e-4)
    np.testing.assert_allclose(fd_qd, qdd[1:-1], atol=5e-3)
    # and no jump between consecutive samples beyond what the rate allows
    assert np.max(np.abs(np.diff(q, axis=0))) <= np.max(np.abs(qd)) * dt * 1.01 + 1e-12
    assert np.max(np.abs(np.diff(qd, axis=0))) <= np.max(np.abs(qdd)) * dt * 1.01 + 1e-12


def test_overlapping_transitions_have_no_step_in_position_or_velocity():
    gen = GaitGenerator(SETTINGS, preset('sidewinding'))
    fast = GaitParams.from_degrees(**{**preset('sidewinding').to_degrees(),
                                      'omega_h_deg_s': 200.0, 'offset_v_deg': 4.0,
                                      'amplitude_v_deg': 20.0})
    events = {
        0.5: lambda g: g.start(0.5),
        1.3: lambda g: g.set_params(preset('turning'), 1.3),      # during the start ramp
        1.9: lambda g: g.set_params(fast, 1.9),                   # during that blend
        3.0: lambda g: g.set_params(preset('rolling'), 3.0),
        4.2: lambda g: g.stop(4.2),                               # during a blend
        5.1: lambda g: g.start(5.1),                              # during the stop ramp
        7.7: lambda g: g.stop(7.7),
    }
    times = np.arange(0.0, 10.5, 1e-4)
    q, qd, qdd = run(gen, times, events)
    _assert_smooth(times, q, qd, qdd)
    np.testing.assert_array_equal(q[-1], np.zeros(8))
    assert np.max(np.abs(q)) <= LIMIT
    assert gen.clamp_count == 0


def test_clamp_is_applied_and_counted():
    gen = GaitGenerator(SETTINGS, preset('sidewinding'))

    class Beyond:  # a trajectory that overshoots, standing in for a fault upstream
        def sample(self, t):
            q = np.full(8, 0.1)
            q[3] = 0.7
            q[5] = -0.9
            return Sample(q, np.ones(8), np.ones(8))

    gen._trajectory = Beyond()
    command = gen.command(0.0)
    assert command.clamped_joints == 2
    assert gen.clamp_count == 2
    assert command.sample.q[3] == LIMIT and command.sample.q[5] == -LIMIT
    assert command.sample.qd[3] == 0.0 and command.sample.qd[0] == 1.0


_angle = st.floats(min_value=-60.0, max_value=60.0, allow_nan=False)
_params = st.fixed_dictionaries({
    'amplitude_h_deg': st.floats(-5.0, 45.0), 'omega_h_deg_s': st.floats(-400.0, 400.0),
    'phase_h_deg': st.floats(-180.0, 180.0), 'offset_h_deg': _angle,
    'amplitude_v_deg': st.floats(-5.0, 45.0), 'omega_v_deg_s': st.floats(-400.0, 400.0),
    'phase_v_deg': st.floats(-180.0, 180.0), 'offset_v_deg': _angle,
    'phase_hv_deg': st.floats(-180.0, 180.0)})


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(first=_params, second=_params, change_at=st.floats(0.0, 4.0),
       stop_at=st.floats(0.0, 6.0))
def test_no_published_position_ever_exceeds_the_limit(first, second, change_at, stop_at):
    try:
        gen = GaitGenerator(SETTINGS, GaitParams.from_degrees(**first))
    except InvalidGaitParameters:
        return
    gen.start(0.0)
    events = {change_at: lambda g: _try_set(g, second, change_at),
              stop_at: lambda g: g.stop(stop_at)}
    q, _, _ = run(gen, np.arange(0.0, 9.0, 5e-3), events)
    assert np.max(np.abs(q)) <= LIMIT
    assert gen.clamp_count == 0  # accepted parameters never even reach the clamp


def _try_set(gen, values, t):
    try:
        gen.set_params(GaitParams.from_degrees(**values), t)
    except InvalidGaitParameters:
        pass


def test_settings_are_validated():
    with pytest.raises(ValueError, match='ramp_s'):
        GeneratorSettings(n_universal_joints=4, joint_limit_rad=LIMIT, max_speed_rad_s=6.0,
                          ramp_s=0.0)
    with pytest.raises(ValueError, match='n_universal_joints'):
        GeneratorSettings(n_universal_joints=0, joint_limit_rad=LIMIT, max_speed_rad_s=6.0)
