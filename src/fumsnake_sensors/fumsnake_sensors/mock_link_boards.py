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

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from fumsnake_description.node_support import (
    OK,
    WARN,
    DiagnosticsPublisher,
    make_status,
    run_node,
)
from fumsnake_description.plant_port import wait_and_attach
from fumsnake_description.robot_config import load_robot_config
from fumsnake_sensors.calibration import load_link_sensors_config
from fumsnake_sensors.mock.boards import BusFaults, PtyBoards, parse_status_events
from fumsnake_sensors.mock.plant_source import PlantBoards
from fumsnake_sensors.mock.scene import load_scene
from fumsnake_sensors.ros_params import (
    ParamSpec,
    declare,
    print_help,
    string_list,
    wants_help,
)

NAME = 'mock_link_boards'
DEFAULT_PORT_LINK = '/tmp/fumsnake_link_boards'

FAULT_PARAMS = (
    ParamSpec('port_present', True, 'false unplugs the emulated adapter (pty closed, symlink '
              'removed); true plugs it back in', read_only=False),
    ParamSpec('silent_links', [], 'boards (link names) that do not answer polls', read_only=False,
              item_type=str),
    ParamSpec('corrupt_every_n', 0, 'every n-th reply of every board gets a flipped bit (its '
              'CRC fails); 0 = off', '', 0, 1_000_000, read_only=False),
    ParamSpec('status_events', [], "one-frame status events '<link>.<bit>', <bit> one of "
              'cell_saturated, ir_fault, brown_out, power_up: each accepted set (and the start '
              "value) puts them into the link's next frame, once", read_only=False,
              item_type=str),
)
PARAMS = (
    ParamSpec('robot_config', '', "robot file ('' = fumsnake5.yaml): one board per link"),
    ParamSpec('sensors_config', '', "link-board calibration ('' = link_sensors.yaml)"),
    ParamSpec('scene', '', "scene YAML (contacts, obstacles, silences; '' = nothing happens)"),
    ParamSpec('port_link', DEFAULT_PORT_LINK, 'symlink created to the pty slave: give it to '
              'link_sensors_node as `port`'),
    ParamSpec('plant_port', '', "port file of the simulated robot's plant (the plant node's "
              "`port`): cells and IR from its physics; '' = the scene's scripted contacts and "
              'obstacles'),
) + FAULT_PARAMS
_FAULT_NAMES = {spec.name for spec in FAULT_PARAMS}


class MockLinkBoards(Node):
    def __init__(self):
        super().__init__(NAME)
        values = declare(self, PARAMS)
        if not values['port_link']:
            raise ValueError('port_link must not be empty')
        robot = load_robot_config(values['robot_config'])
        config = load_link_sensors_config(values['sensors_config'], robot)
        self._links = {b.link for b in config.boards}
        scene = load_scene(values['scene'], config)
        source = None
        if values['plant_port']:
            self.plant_port = wait_and_attach(values['plant_port'])
            source = PlantBoards(config, scene, self.plant_port, robot.link_names)
            if scene.contacts or scene.obstacles:
                self.get_logger().warning("the scene's scripted contacts and obstacles do not "
                                          'apply with a plant: its bodies are the obstacles')
        self.source = 'plant' if source is not None else 'scene'
        self.fault_values = {name: values[name] for name in _FAULT_NAMES}
        faults, events = self._check(self.fault_values)
        self.boards = PtyBoards(config, scene, values['port_link'], faults=faults,
                                present=bool(values['port_present']), source=source)
        for link, bits in events:
            self.boards.inject_status(link, bits)
        self.add_on_set_parameters_callback(self._on_set)
        self._diag = DiagnosticsPublisher(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'{len(config.boards)} mock link boards on '
                               f'{self.boards.slave_name or "(unplugged)"} '
                               f'(link {values["port_link"]})')

    # -- fault switches ----------------------------------------------------------------------
    def _check(self, v: dict) -> tuple[BusFaults, list[tuple[str, int]]]:
        """The switches as the mock takes them; ValueError naming the bad one."""
        if not isinstance(v['port_present'], bool):
            raise ValueError(f'port_present must be a bool, got {v["port_present"]!r}')
        faults = BusFaults(silent_links=frozenset(string_list('silent_links', v['silent_links'])),
                           corrupt_every_n=v['corrupt_every_n'])
        events = parse_status_events(string_list('status_events', v['status_events']),
                                     self._links)
        return faults, events

    def _on_set(self, params) -> SetParametersResult:
        new = dict(self.fault_values)
        for param in params:
            if param.name not in _FAULT_NAMES:
                return SetParametersResult(successful=False,
                                           reason=f'{param.name} is read-only: restart the node')
            new[param.name] = param.value
        try:
            faults, events = self._check(new)
            self.boards.check_faults(faults)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if new['port_present'] != self.fault_values['port_present']:
            try:
                self.boards.set_present(new['port_present'])
            except TimeoutError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        self.boards.set_faults(faults)
        injected = any(p.name == 'status_events' for p in params)
        if injected:
            for link, bits in events:
                self.boards.inject_status(link, bits)
        self.fault_values = new
        text = (f'faults now: port_present={new["port_present"]}, silent_links='
                f'{sorted(faults.silent_links)}, corrupt_every_n={faults.corrupt_every_n}')
        if injected and events:
            text += f'; injected status_events {list(new["status_events"])}'
        self.get_logger().info(text)
        return SetParametersResult(successful=True)

    def _publish_diagnostics(self):
        b = self.boards
        f = b.faults
        present = b.present
        self._diag.publish([make_status(
            f'{NAME}: bus', hardware_id=b.slave_name or str(b.link_path),
            level=OK if present else WARN,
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
    if wants_help(args):
        print_help(NAME, __doc__.strip().splitlines()[0], PARAMS)
        return 0
    return run_node(MockLinkBoards, args)


if __name__ == '__main__':
    raise SystemExit(main())
