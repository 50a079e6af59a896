"""Joint trajectory sources: vectorised Eq. 20, the generator copy, the quintic segment."""

import numpy as np
import pytest

from fumsnake_dynamics.model.trajectory import (
    Eq20Trajectory,
    GeneratorTrajectory,
    QuinticSegment,
    half_step_times,
)
from fumsnake_gait.gait import GaitGenerator, GeneratorSettings, eq20, preset


@pytest.mark.parametrize('name', ['sidewinding', 'rolling', 'turning'])
def test_vectorised_eq20_equals_the_gait_core(name):
    params = preset(name)
    source = Eq20Trajectory(params, 5)
    times = np.linspace(-1.0, 7.0, 57)
    q, qd, qdd = source.sample(times)
    for k, t in enumerate(times):
        s = eq20(params, 5, float(t))
        np.testing.assert_allclose(q[k], s.q, atol=1e-15)
        np.testing.assert_allclose(qd[k], s.qd, atol=1e-14)
        np.testing.assert_allclose(qdd[k], s.qdd, atol=1e-14)


def test_period_of_eq21():
    assert Eq20Trajectory(preset('sidewinding'), 5).period_s == pytest.approx(360.0 / 110.0)


def test_generator_copy_leaves_the_live_generator_alone():
    settings = GeneratorSettings(n_universal_joints=5, joint_limit_rad=0.6, max_speed_rad_s=7.0)
    live = GaitGenerator(settings, preset('sidewinding'))
    live.start(0.0)
    source = GeneratorTrajectory(live)
    live.set_params(preset('lateral_undulation'), 1.0)  # changes after the copy
    q, _, _ = source.sample(np.array([5.0]))
    np.testing.assert_allclose(q[0], eq20(preset('sidewinding'), 5, 5.0).q, atol=1e-12)


def test_quintic_segment_matches_end_conditions_and_reproduces_a_quintic():
    rng = np.random.default_rng(61)
    coeffs = rng.normal(size=(6, 3))

    def poly(t, d=0):
        c = np.polynomial.polynomial.polyder(coeffs, d) if d else coeffs
        return np.polynomial.polynomial.polyval(t, c).T

    t0, t1 = 0.3, 0.31
    seg = QuinticSegment(t0, t1, (poly(t0), poly(t0, 1), poly(t0, 2)),
                         (poly(t1), poly(t1, 1), poly(t1, 2)))
    times = np.linspace(t0, t1, 7)
    q, qd, qdd = seg.sample(times)
    for k, t in enumerate(times):
        np.testing.assert_allclose(q[k], poly(t), atol=1e-12)
        np.testing.assert_allclose(qd[k], poly(t, 1), atol=1e-9)
        np.testing.assert_allclose(qdd[k], poly(t, 2), atol=1e-6)


def test_half_step_grid():
    np.testing.assert_allclose(half_step_times(1.0, 0.1, 2), [1.0, 1.05, 1.1, 1.15, 1.2])


def test_joint_source_takes_any_source_of_the_robots_joints():
    from fumsnake_dynamics.model.trajectory import joint_source

    source = Eq20Trajectory(preset('sidewinding'), 5)
    assert joint_source(source, 10) is source
    settings = GeneratorSettings(n_universal_joints=5, joint_limit_rad=0.6, max_speed_rad_s=7.0)
    copied = GeneratorTrajectory(GaitGenerator(settings, preset('sidewinding')))
    assert joint_source(copied, 10) is copied
    with pytest.raises(ValueError, match='drives 10 joints'):
        joint_source(source, 8)
    for not_a_source in ('sidewinding', preset('turning'), 42):
        with pytest.raises(TypeError, match='not a joint source'):
            joint_source(not_a_source, 10)


def test_the_model_does_not_import_the_gait_package():
    from pathlib import Path

    import fumsnake_dynamics.model as model

    for path in Path(model.__file__).parent.glob('*.py'):
        assert 'fumsnake_gait' not in path.read_text(), path.name
