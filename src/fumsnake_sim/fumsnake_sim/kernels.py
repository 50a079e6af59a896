"""Compile the plant's numba kernels into their cache before anything starts. No rclpy.

As fumsnake_dynamics.kernels for the model: every ``@njit(cache=True)`` kernel of the plant
(the servos' law and drive, the contact packing, the IR rays) is called through the code paths
that use it, with their argument types: the plant process's loop on its shared-memory port (the
``plant`` node) and the offline runs (``run_plant``, the offline bags). A plant that compiles
while the stack starts falls behind the wall clock and slips.

``python -m fumsnake_sim.kernels [ROBOT_CONFIG]`` runs it (scripts/lib/workspace.py's
``warm_up`` after every build). The world and the sensors are the shipped simulation's
(config/sim_scene.yaml: bodies of both shapes the rays know; config/link_sensors.yaml).
"""

from __future__ import annotations

from pathlib import Path
import sys
import tempfile

from fumsnake_description.robot_config import load_robot_config
from fumsnake_gait.gait import DEFAULT_PRESET, eq20, preset
from fumsnake_sim import offline
from fumsnake_sim.plant import Plant
from fumsnake_sim.plant_process import PlantRunner, PlantSpec
from fumsnake_sim.scene_file import load_world_and_mounts

SCENE = 'sim_scene.yaml'
SENSORS = 'link_sensors.yaml'
#: Simulated time of each exercised path, s (what is compiled does not depend on it).
_SPAN_S = 0.02


def compile_all(robot_config: str | None = None) -> None:
    """Call every compiled kernel of the package once (see the module's docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        runner = PlantRunner(PlantSpec(robot_config=robot_config or '',
                                       port_path=str(Path(tmp) / 'port'), scene=SCENE,
                                       sensors_config=SENSORS, settle_s=_SPAN_S))
        try:
            runner.plant.set_command('torque_enabled', 1.0)
            runner.advance(round(_SPAN_S / runner.plant.dt_s))
        finally:
            runner.close()
    robot = load_robot_config(robot_config)
    world, mounts, reach = load_world_and_mounts(robot, SCENE, SENSORS)
    params = preset(DEFAULT_PRESET)
    plant = Plant(robot, world=world, mounts=mounts, ir_max_range_m=reach)
    offline.run(plant, lambda t: eq20(params, robot.n_universal_joints, t), _SPAN_S,
                settle_s=_SPAN_S)
    plant.ir_ranges()


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1 or (args and args[0].startswith('-')):
        print('usage: python -m fumsnake_sim.kernels [ROBOT_CONFIG]', file=sys.stderr)
        return 2
    compile_all(args[0] if args else None)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
