"""mock_link_boards: the link boards of the configured robot on a pty, fed by the plant or a scene.

Part of the mock hardware: ``link_sensors_node`` talks to ``port_link`` (a symlink to the pty)
exactly as to the RS-485 adapter. With ``plant_port`` the load cells and IR rangers report the
simulated robot's plant (the contacts on each link's shell, rays into its world); without it, a
scripted scene. Stopping this node pulls the plug.
"""

from __future__ import annotations

from rclpy.node import Node

from fumsnake_description.node_support import OK, DiagnosticsPublisher, make_status, run_node
from fumsnake_description.plant_port import wait_and_attach
from fumsnake_description.robot_config import load_robot_config
from fumsnake_sensors.calibration import load_link_sensors_config
from fumsnake_sensors.mock.boards import PtyBoards
from fumsnake_sensors.mock.plant_source import PlantBoards
from fumsnake_sensors.mock.scene import load_scene
from fumsnake_sensors.ros_params import ParamSpec, declare, print_help, wants_help

NAME = 'mock_link_boards'
DEFAULT_PORT_LINK = '/tmp/fumsnake_link_boards'

PARAMS = (
    ParamSpec('robot_config', '', "robot file ('' = fumsnake5.yaml): one board per link"),
    ParamSpec('sensors_config', '', "link-board calibration ('' = link_sensors.yaml)"),
    ParamSpec('scene', '', "scene YAML (contacts, obstacles, silences; '' = nothing happens)"),
    ParamSpec('port_link', DEFAULT_PORT_LINK, 'symlink created to the pty slave: give it to '
              'link_sensors_node as `port`'),
    ParamSpec('plant_port', '', "port file of the simulated robot's plant (the plant node's "
              "`port`): cells and IR from its physics; '' = the scene's scripted contacts and "
              'obstacles'),
)


class MockLinkBoards(Node):
    def __init__(self):
        super().__init__(NAME)
        values = declare(self, PARAMS)
        if not values['port_link']:
            raise ValueError('port_link must not be empty')
        robot = load_robot_config(values['robot_config'])
        config = load_link_sensors_config(values['sensors_config'], robot)
        scene = load_scene(values['scene'], config)
        model = None
        if values['plant_port']:
            self.plant_port = wait_and_attach(values['plant_port'])
            model = PlantBoards(config, scene, self.plant_port, robot.link_names)
            if scene.contacts or scene.obstacles:
                self.get_logger().warning("the scene's scripted contacts and obstacles do not "
                                          'apply with a plant: its bodies are the obstacles')
        self.source = 'plant' if model is not None else 'scene'
        self.boards = PtyBoards(config, scene, values['port_link'], model=model)
        self._diag = DiagnosticsPublisher(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'{len(config.boards)} mock link boards on '
                               f'{self.boards.slave_name} (link {values["port_link"]})')

    def _publish_diagnostics(self):
        b = self.boards
        self._diag.publish([make_status(
            f'{NAME}: bus', hardware_id=b.slave_name, level=OK, message='serving',
            values={'port_link': str(b.link_path), 'polls': b.polls,
                    'frames_sent': b.frames_sent, 'frames_corrupted': b.frames_corrupted,
                    'write_errors': b.write_errors, 'source': self.source,
                    'scene_time_s': b.scene_time()})])

    def destroy_node(self):
        self.boards.close()
        super().destroy_node()


def main(args=None):
    if wants_help(args):
        print_help(NAME, __doc__.strip().splitlines()[0], PARAMS)
        return 0
    return run_node(MockLinkBoards, args)


if __name__ == '__main__':
    raise SystemExit(main())
