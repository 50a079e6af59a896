"""Compile the package's numba kernels into their cache before anything starts. No rclpy.

Every ``@njit(cache=True)`` kernel compiles on its first call and is cached in the
``__pycache__`` beside its module (in a colcon install: the install's, so each install compiles
once). A node that meets a kernel not yet cached compiles it while it starts: seconds per kernel
on the ARM board or a 2-core machine, inside a starting stack whose other nodes then stall.
:func:`compile_all` calls every kernel through the code paths that use it, with the argument
types they use there (the model's integrator, settling and look-ahead; the dynamics node's
lock-step stepper and poses; the identification's replay geometry).

``python -m fumsnake_dynamics.kernels [ROBOT_CONFIG]`` runs it: scripts/lib/workspace.py's
``warm_up`` does after every build, and so can the robot after ``colcon build``. The code does
not depend on the robot config (only the arrays' types do): one run serves every config.
tests/test_simulated_robot.py checks that no node compiles a kernel in a whole-stack run.
"""

from __future__ import annotations

import sys

import numpy as np

from fumsnake_description.robot_config import load_robot_config
from fumsnake_dynamics.body import CompiledPoses
from fumsnake_dynamics.identification import replay
from fumsnake_dynamics.model import Dynamics, SnakeModel
from fumsnake_dynamics.model import simulation as sim
from fumsnake_dynamics.model.kinematics import forward_kinematics
from fumsnake_dynamics.model.robot import N_VSOP
from fumsnake_dynamics.model.trajectory import Eq20Trajectory
from fumsnake_gait.gait import DEFAULT_PRESET, preset

#: Simulated time of each exercised path, s: a few of its steps (what is compiled does not
#: depend on how long it runs).
_SPAN_S = 0.02


def compile_all(robot_config: str | None = None) -> None:
    """Call every compiled kernel of the package once (see the module's docstring)."""
    robot = load_robot_config(robot_config)
    model = SnakeModel.from_config(robot)
    dyn = Dynamics(model)
    zeros = np.zeros(model.n_dof)
    dyn.terms(zeros, zeros)
    source = Eq20Trajectory(preset(DEFAULT_PRESET), model.n_links - 1)
    q0 = source.sample(np.array([0.0]))[0][0]
    state = sim.settle(dyn, q0, duration_s=_SPAN_S).state          # integrator, held pose
    sim.look_ahead(dyn, state, source, duration_s=_SPAN_S)           # the look-ahead's run
    q, qd, qdd = (a[0] for a in source.sample(np.array([sim.DEFAULT_DT_S])))
    sim.LockStepper(dyn).step(state, q, qd, qdd, 0.01)               # the node's 100 Hz step
    poses = CompiledPoses(model)                                     # odometry, markers
    poses.tail(state.q, state.qd)
    poses.links(state.q)
    _replay_geometry(model, state)


def _replay_geometry(model: SnakeModel, state: sim.ModelState) -> None:
    """The identification's link orientations (``replay._up_in_links``), with the argument
    types :func:`~fumsnake_dynamics.identification.replay.replay` passes."""
    rows = np.flatnonzero(np.ones(2, dtype=bool))
    r0 = forward_kinematics(model, np.zeros(model.n_dof))[model.link_frames, :3, :3]
    vsop = np.repeat(state.q[None, :N_VSOP], 2, axis=0)
    joints = np.repeat(state.q[None, N_VSOP:], 2, axis=0)
    chart = np.eye(3) if state.base is None else state.base    # an IntegratedRun's chart
    up = np.empty((2, model.n_links, 3))
    replay._up_in_links(np.ascontiguousarray(model.dh), np.ascontiguousarray(model.prismatic),
                        np.ascontiguousarray(model.link_frames),
                        np.ascontiguousarray(chart), np.ascontiguousarray(r0),
                        np.ascontiguousarray(vsop), np.ascontiguousarray(joints), up, rows)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1 or (args and args[0].startswith('-')):
        print('usage: python -m fumsnake_dynamics.kernels [ROBOT_CONFIG]', file=sys.stderr)
        return 2
    compile_all(args[0] if args else None)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
