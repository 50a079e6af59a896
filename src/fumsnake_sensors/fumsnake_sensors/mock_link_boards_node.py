"""mock_link_boards: the link boards of the configured robot on a pty, fed by the plant or a scene.

Part of the mock hardware: ``link_sensors_node`` talks to ``port_link`` (a symlink to the pty)
exactly as to the RS-485 adapter. With ``plant_port`` the load cells and IR rangers report the
simulated robot's plant (the contacts on each link's shell, rays into its world); without it, a
scripted scene. Stopping this node pulls the plug. The fault switches
(``port_present``, ``silent_links``, ``corrupt_every_n``, ``status_events``) may be set at run
time (``ros2 param set /mock_link_boards silent_links "[link2]"``); an invalid value is refused
with the reason and changes nothing.
"""

from __future__ import annotations

from rclpy.node import Node

from fumsnake_description.robot_config import load_robot_config
from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.param_schema import print_help_if_asked
from fumsnake_nodekit.plant_port import wait_and_attach
from fumsnake_nodekit.ros_node import (
    DiagnosticsPublisher,
    destroyed_if_init_fails,
    make_status,
    run_node,
)
from fumsnake_nodekit.ros_schema import NodeParameters
from fumsnake_sensors.calibration import load_link_sensors_config
from fumsnake_sensors.mock.boards import BusFaults, PtyBoards, parse_status_events
from fumsnake_sensors.mock.plant_source import PlantBoards
from fumsnake_sensors.mock.scripted_scene import load_scene
from fumsnake_sensors.parameters import MOCK_LINK_BOARDS, MockLinkBoardsSettings

NAME = MOCK_LINK_BOARDS.node


class MockLinkBoardsNode(Node):
    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NAME, **node_kwargs)
        self._schema_params = NodeParameters(self, MOCK_LINK_BOARDS)
        self.settings = v = MockLinkBoardsSettings.from_values(self._schema_params.declare())
        robot = load_robot_config(v.robot_config)
        config = load_link_sensors_config(v.sensors_config, robot)
        self._links = {b.link for b in config.boards}
        scene = load_scene(v.scene, config)
        source = None
        if v.plant_port:
            self.plant_port = wait_and_attach(v.plant_port)
            source = PlantBoards(config, scene, self.plant_port, robot.link_names)
            if scene.contacts or scene.obstacles:
                self.get_logger().warning("the scene's scripted contacts and obstacles do not "
                                          'apply with a plant: its bodies are the obstacles')
        self.source = 'plant' if source is not None else 'scene'
        faults, events = self._check(v)
        self.boards = PtyBoards(config, scene, v.port_link, faults=faults,
                                present=v.port_present, source=source)
        for link, bits in events:
            self.boards.inject_status(link, bits)
        self._schema_params.guard(check=self._on_set)
        self._diag = DiagnosticsPublisher(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'{len(config.boards)} mock link boards on '
                               f'{self.boards.slave_name or "(unplugged)"} '
                               f'(link {v.port_link})')

    # -- fault switches ----------------------------------------------------------------------
    def _check(self, v: MockLinkBoardsSettings) -> tuple[BusFaults, list[tuple[str, int]]]:
        """The switches as the mock takes them; ValueError naming the bad one."""
        faults = BusFaults(silent_links=frozenset(v.silent_links),
                           corrupt_every_n=v.corrupt_every_n)
        return faults, parse_status_events(v.status_events, self._links)

    def _on_set(self, changes: dict, new: dict) -> None:
        """Applied here, before the set is accepted: a switch the boards refuse (or an unplug
        that times out) refuses the set."""
        v = MockLinkBoardsSettings.from_values(new)
        faults, events = self._check(v)
        self.boards.check_faults(faults)
        if v.port_present != self.settings.port_present:
            try:
                self.boards.set_present(v.port_present)
            except TimeoutError as exc:
                raise ValueError(str(exc)) from exc
        self.boards.set_faults(faults)
        injected = 'status_events' in changes
        if injected:
            for link, bits in events:
                self.boards.inject_status(link, bits)
        self.settings = v
        text = (f'faults now: port_present={v.port_present}, silent_links='
                f'{sorted(faults.silent_links)}, corrupt_every_n={faults.corrupt_every_n}')
        if injected and events:
            text += f'; injected status_events {list(v.status_events)}'
        self.get_logger().info(text)

    def _publish_diagnostics(self):
        b = self.boards
        f = b.faults
        present = b.present
        self._diag.publish([make_status(
            f'{NAME}: bus', hardware_id=b.slave_name or str(b.link_path),
            level=Level.OK if present else Level.WARN,
            message='serving' if present else 'adapter unplugged (port_present=false)',
            values={'port_link': str(b.link_path), 'port_present': present,
                    'silent_links': ','.join(sorted(f.silent_links)) or 'none',
                    'corrupt_every_n': f.corrupt_every_n, 'polls': b.polls,
                    'frames_sent': b.frames_sent, 'frames_corrupted': b.frames_corrupted,
                    'status_events_sent': b.status_events_sent, 'unplugs': b.unplugs,
                    'write_errors': b.write_errors, 'source': self.source,
                    'scene_time_s': b.scene_time()})])

    def destroy_node(self):
        self.boards.close()
        super().destroy_node()


def main(args=None):
    if print_help_if_asked(MOCK_LINK_BOARDS, args):
        return 0
    return run_node(MockLinkBoardsNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
