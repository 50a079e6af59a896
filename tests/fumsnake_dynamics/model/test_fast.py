"""The compiled path against the numpy reference and against MuJoCo (an independent engine)."""

import mujoco
import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics.model import Dynamics, SnakeModel, reference
from fumsnake_dynamics.model.mjcf import mjcf_string


def _mujoco(model):
    mj = mujoco.MjModel.from_xml_string(mjcf_string(model))
    return mj, mujoco.MjData(mj)


def _rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize('config_name', ['paper_sim.yaml', 'fumsnake5.yaml'])
def test_M_and_bias_match_mujoco(config_name, random_state):
    model = SnakeModel.from_config(load_robot_config(config_name), contact=False)
    dyn = Dynamics(model)
    mj, data = _mujoco(model)
    assert mj.nv == model.n_dof
    rng = np.random.default_rng(41)
    full = np.zeros((mj.nv, mj.nv))
    for _ in range(20):
        q, qd = random_state(model, rng)
        data.qpos[:] = q
        data.qvel[:] = qd
        mujoco.mj_forward(mj, data)
        mujoco.mj_fullM(mj, data, full)
        t = dyn.terms(q, qd)
        assert _rel(t.M, full) < 1e-8
        assert _rel(t.H + t.G, data.qfrc_bias) < 1e-8
        assert not np.any(t.F)


def test_H_and_G_separately_match_mujoco(paper_model, random_state):
    model = paper_model.with_ground(enabled=False, gravity_m_s2=0.0)
    dyn = Dynamics(model)
    mj, data = _mujoco(model)
    gravity_model = paper_model.with_ground(enabled=False)
    gdyn = Dynamics(gravity_model)
    gmj, gdata = _mujoco(gravity_model)
    rng = np.random.default_rng(42)
    for _ in range(10):
        q, qd = random_state(model, rng)
        data.qpos[:] = q
        data.qvel[:] = qd
        mujoco.mj_forward(mj, data)
        assert _rel(dyn.terms(q, qd).H, data.qfrc_bias) < 1e-8
        gdata.qpos[:] = q
        gdata.qvel[:] = 0.0
        mujoco.mj_forward(gmj, gdata)
        assert _rel(gdyn.terms(q, qd).G, gdata.qfrc_bias) < 1e-8


def test_compiled_matches_reference_with_contact(paper_dyn, paper_model, random_state):
    rng = np.random.default_rng(43)
    for _ in range(10):
        q, qd = random_state(paper_model, rng, below_ground=True)
        fast = paper_dyn.terms(q, qd)
        ref = reference.terms(paper_model, q, qd)
        for name in ('M', 'H', 'G', 'F'):
            np.testing.assert_allclose(getattr(fast, name), getattr(ref, name),
                                       rtol=1e-11, atol=1e-11, err_msg=name)


def test_numpy_backend_gives_the_same_terms(paper_model, random_state):
    rng = np.random.default_rng(44)
    q, qd = random_state(paper_model, rng, below_ground=True)
    a = Dynamics(paper_model).terms(q, qd)
    b = Dynamics(paper_model, backend='numpy').terms(q, qd)
    np.testing.assert_allclose(a.M, b.M, atol=1e-12)
    np.testing.assert_allclose(a.F, b.F, atol=1e-11)
