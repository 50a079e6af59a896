"""The model's Coulomb ground option: the reference and the compiled model agree, the force is
the regularised Coulomb law computed by hand, and the robot config validates its keys."""

import copy
import math

import numpy as np
import pytest
import yaml

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import (
    DEFAULT_COULOMB_REGULARISATION_M_S,
    DEFAULT_FRICTION_LAW,
    load_robot_config,
    parse_robot_config,
    resolve_config_path,
)
from fumsnake_dynamics.model import Dynamics, GroundParams, SnakeModel
from fumsnake_dynamics.model.contact import friction_force

COULOMB = dict(friction='coulomb', coulomb_tangential=0.3, coulomb_normal=0.5)
BOTH = dict(friction='both', coulomb_tangential=0.3, coulomb_normal=0.5)


def _ground(**changes):
    return GroundParams(800.0, 25.0, 0.3, 0.6, 9.81, **changes)


def test_coulomb_force_is_mu_n_against_the_sliding_by_hand():
    ground = _ground(**COULOMB, coulomb_regularisation_m_s=1e-3)
    axis = np.array([1.0, 0.0, 0.0])
    n = 2.0
    # fast sliding along the link: |F| -> mu_t N, opposite to v
    v = np.array([0.5, 0.0, 0.3])
    f = friction_force(ground, n, axis, v)
    assert f == pytest.approx([-0.3 * n * 0.5 / math.sqrt(0.25 + 1e-6), 0.0, 0.0])
    # diagonal sliding: each component from its own coefficient, one common |v|
    v = np.array([0.2, -0.2, 0.0])
    speed = math.sqrt(0.08 + 1e-6)
    f = friction_force(ground, n, axis, v)
    assert f == pytest.approx([-0.3 * n * 0.2 / speed, 0.5 * n * 0.2 / speed, 0.0])
    # below eps the force fades linearly (no switch at v = 0)
    slow = friction_force(ground, n, axis, np.array([1e-6, 0.0, 0.0]))
    assert slow[0] == pytest.approx(-0.3 * n * 1e-6 / math.sqrt(1e-12 + 1e-6))


def test_both_is_the_sum_and_viscous_ignores_mu():
    axis = np.array([0.6, 0.8, 0.0])
    v = np.array([0.05, -0.02, 0.01])
    viscous = friction_force(_ground(coulomb_tangential=0.3, coulomb_normal=0.5), 1.5, axis, v)
    paper = friction_force(_ground(), 1.5, axis, v)
    coulomb = friction_force(_ground(**COULOMB), 1.5, axis, v)
    both = friction_force(_ground(**BOTH), 1.5, axis, v)
    assert np.array_equal(viscous, paper)
    assert both == pytest.approx(viscous + coulomb, rel=1e-12)
    for f in (coulomb, both):
        assert f @ v < 0.0   # dissipative


@pytest.mark.parametrize('law', [COULOMB, BOTH])
def test_compiled_terms_match_the_reference(paper_model, random_state, law):
    model = paper_model.with_ground(**law)
    compiled, numpy_ = Dynamics(model), Dynamics(model, backend='numpy')
    rng = np.random.default_rng(151)
    touched = 0
    for _ in range(25):
        q, qd = random_state(model, rng, below_ground=True)
        a, b = compiled.terms(q, qd), numpy_.terms(q, qd)
        touched += int(np.any(b.contact[:, 2] > 0.0))
        scale = max(np.abs(b.F).max(), 1e-12)
        assert np.abs(a.F - b.F).max() / scale < 1e-9
        assert np.abs(a.contact - b.contact).max() < 1e-9 * max(np.abs(b.contact).max(), 1.0)
    assert touched >= 10


def test_coulomb_run_mixed_matches_the_reference(paper_model, random_state):
    model = paper_model.with_ground(**BOTH)
    compiled, numpy_ = Dynamics(model), Dynamics(model, backend='numpy')
    rng = np.random.default_rng(152)
    q, qd = random_state(model, rng, below_ground=True)
    qdd = rng.normal(0.0, 1.0, model.n_joints)
    a, b = compiled.mixed(q, qd, qdd), numpy_.mixed(q, qd, qdd)
    assert a.tau == pytest.approx(b.tau, rel=1e-8, abs=1e-10)


# -- robot config --------------------------------------------------------------------------

def _paper_data():
    return yaml.safe_load(resolve_config_path('paper_sim.yaml').read_text())


def test_shipped_configs_keep_the_paper_law():
    for name in ('paper_sim.yaml', 'fumsnake5.yaml'):
        ground = load_robot_config(name).ground
        assert ground.friction == DEFAULT_FRICTION_LAW == 'viscous'
        assert ground.coulomb_regularisation_m_s == DEFAULT_COULOMB_REGULARISATION_M_S
        model = SnakeModel.from_config(load_robot_config(name))
        assert model.ground.coulomb == (0.0, 0.0)


def test_config_coulomb_keys_reach_the_model():
    data = _paper_data()
    data['robot']['ground'].update(friction='both', coulomb_tangential=0.25,
                                   coulomb_normal=0.45, coulomb_regularisation_m_s=0.02)
    robot = parse_robot_config(data)
    model = SnakeModel.from_config(robot)
    assert model.ground.friction == 'both'
    assert model.ground.coulomb == (0.25, 0.45)
    assert model.ground.viscous == (0.3, 0.6)
    assert model.ground.coulomb_regularisation_m_s == 0.02
    data['robot']['ground']['friction'] = 'coulomb'
    assert SnakeModel.from_config(parse_robot_config(data)).ground.viscous == (0.0, 0.0)


@pytest.mark.parametrize('changes, key, reason', [
    ({'friction': 'dry'}, 'robot.ground.friction', 'must be one of'),
    ({'friction': 'coulomb'}, 'robot.ground.coulomb_tangential', 'required with friction'),
    ({'friction': 'both', 'coulomb_tangential': 0.3}, 'robot.ground.coulomb_normal',
     'required with friction'),
    ({'coulomb_normal': -0.1}, 'robot.ground.coulomb_normal', 'must be >= 0'),
    ({'coulomb_regularisation_m_s': 0.0}, 'robot.ground.coulomb_regularisation_m_s',
     'must be > 0'),
    ({'coulomb_mu': 0.3}, 'robot.ground', 'unknown key'),
])
def test_config_rejects_bad_friction_keys(changes, key, reason):
    data = copy.deepcopy(_paper_data())
    data['robot']['ground'].update(changes)
    with pytest.raises(ConfigError, match=reason) as info:
        parse_robot_config(data)
    assert info.value.key == key


def test_ground_params_reject_a_bad_law():
    with pytest.raises(ValueError, match='friction must be one of'):
        _ground(friction='dry')
    with pytest.raises(ValueError, match='coulomb_regularisation_m_s'):
        _ground(coulomb_regularisation_m_s=0.0)
