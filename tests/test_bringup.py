"""Bring-up: the launch files, the parameter files and scripts/stack.py describe the same robot."""

import ast
from pathlib import Path

import pytest
import yaml

import stack
from support.interfaces_doc import documented_parameters
from support.workspace import REPO, SRC

PARAM_FILES = ['robot.params.yaml', 'sim.params.yaml', 'gait_node.yaml']


def launched_by(path: Path) -> set[str]:
    """Executables started by the local ``node(package, executable, ...)`` helper calls."""
    tree = ast.parse(path.read_text())
    return {call.args[1].value for call in ast.walk(tree) if isinstance(call, ast.Call)
            and getattr(call.func, 'id', None) == 'node' and len(call.args) >= 2}


def test_sim_script_starts_what_the_launch_file_launches():
    robot_launch = SRC / 'fumsnake_bringup' / 'launch' / 'robot.launch.py'
    assert launched_by(robot_launch) == {exe for _, exe in stack.SIM_NODES}
    assert set(stack.ROBOT_SIDE) <= {exe for _, exe in stack.SIM_NODES}


@pytest.mark.parametrize('name', PARAM_FILES)
def test_parameter_files_set_only_parameters_the_nodes_declare(name):
    """A misspelt key in a ROS parameter file is silently ignored: catch it here."""
    documented = documented_parameters()
    data = yaml.safe_load((REPO / 'config' / name).read_text())
    every_node = set().union(*documented.values())
    for node, section in data.items():
        keys = set(section['ros__parameters'])
        if node == '/**':
            assert keys <= every_node, keys - every_node
        else:
            assert node in documented, f'{name}: no node {node!r}'
            assert keys <= documented[node], f'{name}: {node}: {keys - documented[node]}'


def test_sim_params_point_the_nodes_at_the_mocks():
    params = {node: section['ros__parameters'] for node, section in
              yaml.safe_load((REPO / 'config' / 'sim.params.yaml').read_text()).items()}
    assert params['driver_node']['port'] == params['mock_bus']['port']
    assert params['link_sensors_node']['port'] == params['mock_link_boards']['port_link']
    assert params['camera_node']['url'] == \
        f'http://127.0.0.1:{params["mock_camera"]["port"]}/stream'
    assert params['mock_bus']['wire_timing'] is True


def test_the_dds_profile_shortens_the_heartbeat_and_every_way_of_starting_the_robot_loads_it():
    """config/fastdds.xml: reliable writers heartbeat every 0.1 s (Fast DDS default 3 s, the
    longest a lost sample holds up its stream); robot.launch.py and scripts/stack.py export it."""
    import xml.etree.ElementTree as ET

    ns = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(REPO / 'config' / 'fastdds.xml').getroot()
    writers = root.findall('dds:profiles/dds:data_writer', ns)
    assert [w.get('is_default_profile') for w in writers] == ['true']
    period = writers[0].find('dds:times/dds:heartbeatPeriod', ns)
    seconds = int(period.find('dds:sec', ns).text) + \
        int(period.find('dds:nanosec', ns).text) * 1e-9
    assert seconds == pytest.approx(0.1)
    assert root.find('.//dds:transport_descriptors', ns) is None  # transports stay the defaults

    launch_text = (SRC / 'fumsnake_bringup' / 'launch' / 'robot.launch.py').read_text()
    tree = ast.parse(launch_text)
    set_env = [c for c in ast.walk(tree) if isinstance(c, ast.Call)
               and getattr(c.func, 'id', None) == 'SetEnvironmentVariable']
    assert [c.args[0].value for c in set_env] == ['FASTRTPS_DEFAULT_PROFILES_FILE']
    assert "'fastdds.xml'" in launch_text
    sim_text = (REPO / 'scripts' / 'stack.py').read_text()
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' in sim_text and "'fastdds.xml'" in sim_text


def test_the_robot_nodes_restart_after_a_crash_and_the_mocks_do_not():
    """robot.launch.py: every node of the robot itself is started with respawn=True (after
    RESPAWN_DELAY_S, > 0: a dead driver's bus loop first torques off and closes the port);
    the mocks and the simulated robot's plant are not (a simulation or test sees them fail)."""
    path = SRC / 'fumsnake_bringup' / 'launch' / 'robot.launch.py'
    tree = ast.parse(path.read_text())
    respawned, kept = set(), set()
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, 'id', None) == 'node':
            flags = {k.arg: k.value for k in call.keywords}
            restarts = 'respawn' in flags and flags['respawn'].value is True
            (respawned if restarts else kept).add(call.args[1].value)
    assert respawned == set(stack.ROBOT_SIDE) | {'dynamics_node', 'robot_state_publisher'}
    assert kept == {exe for _, exe in stack.SIM_NODES} - respawned
    assert kept == {'plant', 'mock_bus', 'mock_link_boards', 'mock_camera'}
    delay = next(n.value.value for n in tree.body if isinstance(n, ast.Assign)
                 and n.targets[0].id == 'RESPAWN_DELAY_S')
    assert delay > 0
    # the helper hands both on to launch_ros's Node
    helper = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)
                  and n.name == 'node')
    launched = next(c for c in ast.walk(helper) if isinstance(c, ast.Call)
                    and getattr(c.func, 'id', None) == 'Node')
    assert {'respawn', 'respawn_delay'} <= {k.arg for k in launched.keywords}
    delay_expr = next(k.value for k in launched.keywords if k.arg == 'respawn_delay')
    assert 'RESPAWN_DELAY_S' in ast.unparse(delay_expr)


def _documented_topics() -> set[str]:
    """Every topic named in docs/interfaces.md, with <link> and <k> expanded for the robot."""
    import re

    from fumsnake_description.robot_config import load_robot_config

    text = (REPO / 'docs' / 'interfaces.md').read_text()
    names = set(re.findall(r'`(/[\w/<>]+)`', text))
    out = set()
    for name in names:
        for link in load_robot_config().link_names:
            for k in range(1, 9):
                out.add(name.replace('<link>', link).replace('<k>', str(k)))
    return out


def test_rviz_config_shows_the_robot_its_tf_sensors_camera_and_predicted_effort():
    config = yaml.safe_load((SRC / 'fumsnake_bringup' / 'rviz' / 'fumsnake.rviz').read_text())
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'odom'
    displays = []
    pending = list(manager['Displays'])
    while pending:
        display = pending.pop()
        pending += display.get('Displays', [])
        displays.append(display)
    by_class = {}
    for display in displays:
        by_class.setdefault(display['Class'].split('/')[-1], []).append(display)
    assert {'RobotModel', 'TF', 'Range', 'Wrench', 'Image', 'Effort'} <= set(by_class)
    assert by_class['RobotModel'][0]['Description Topic']['Value'] == '/robot_description'
    assert by_class['RobotModel'][0]['Description Topic']['Durability Policy'] == \
        'Transient Local'
    assert len(by_class['Range']) == 5 * 8 and len(by_class['Wrench']) == 5
    assert by_class['Effort'][0]['Topic']['Value'] == '/fumsnake/predicted_effort'
    documented = _documented_topics() | {'/robot_description'}
    for display in displays:
        topic = display.get('Topic', {}).get('Value')
        if topic:
            assert topic in documented, f'{display["Name"]}: {topic} is not in interfaces.md'


def test_foxglove_layout_names_documented_topics():
    import json
    import re

    layout = json.loads((SRC / 'fumsnake_bringup' / 'foxglove' / 'fumsnake.json').read_text())
    panels = layout['configById']
    assert {kind.split('!')[0] for kind in panels} >= {'3D', 'Image', 'Plot'}
    text = json.dumps(panels)
    topics = {t.split('.')[0] for t in re.findall(r'"(/fumsnake/[\w/]+|/joint_states\S*?)"',
                                                  text)}
    topics |= {p['value'].split('.')[0] for panel in panels.values()
               for p in panel.get('paths', [])}
    topics |= set(panels['3D!fumsnake']['topics'])
    documented = _documented_topics() | {'/robot_description'}
    assert topics and topics <= documented, topics - documented
    assert panels['Image!camera']['imageMode']['imageTopic'] == \
        '/fumsnake/head_camera/image_raw/compressed'
