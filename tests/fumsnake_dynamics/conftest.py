"""Shared fixtures of the dynamics tests: the paper's model, compiled once per session."""

import numpy as np
import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics.model import Dynamics, SnakeModel


@pytest.fixture(scope='session')
def paper_config():
    return load_robot_config('paper_sim.yaml')


@pytest.fixture(scope='session')
def paper_model(paper_config):
    return SnakeModel.from_config(paper_config)


@pytest.fixture(scope='session')
def paper_dyn(paper_model):
    dyn = Dynamics(paper_model)
    dyn.terms(np.zeros(paper_model.n_dof), np.zeros(paper_model.n_dof))  # compile / load
    return dyn


def _random_state(model, rng, *, below_ground=False):
    """A random (q, q') with angles in +-1 rad and the tail within 0.3 m of the origin."""
    q = rng.uniform(-1.0, 1.0, model.n_dof)
    q[:3] = rng.uniform(-0.3, 0.3, 3)
    q[4] = rng.uniform(-1.2, 1.2)  # keep away from the VSOP's gimbal lock (roll = 90 deg)
    if below_ground:
        q[0] = rng.uniform(-0.05, 0.0)
    qd = rng.normal(0.0, 1.0, model.n_dof)
    return q, qd


@pytest.fixture(scope='session')
def random_state():
    """``random_state(model, rng, below_ground=False) -> (q, qd)``."""
    return _random_state
