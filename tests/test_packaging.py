"""The packages are real ament_python packages: colcon builds them, every executable lands in
``install/<pkg>/lib/<pkg>/`` (where ``ros2 run`` looks) and starts; pure cores import without
rclpy."""

import ast
import os
from pathlib import Path
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
import yaml

from support.interfaces_doc import IMPLICIT, documented_parameters
from support.workspace import PACKAGES, REPO, SRC, NodeProcess

#: Command-line tools (run and exit); every other executable is a long-running node.
CLI_TOOLS = {'check_config', 'simulate', 'analyze', 'reindex', 'run_plant', 'identify',
             'urdf'}
#: Modules allowed to import rclpy, besides the modules of the node executables: a module's
#: last name says it (``*_node``, ``ros_*``: fumsnake_nodekit's ros_node, ros_schema, ros_cdr,
#: ros_command_sources), and ``governing`` (the governor's ROS side; docs/house.md renames it
#: ros_governor). Everything else, command-line tools included, is a pure core and must import
#: without rclpy.
ROS_ADAPTER = re.compile(r'(_node|governing)$|^ros_')


def entry_points(package: str) -> dict[str, str]:
    """console_scripts of a package's setup.py: executable name -> 'module:function'."""
    tree = ast.parse((SRC / package / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    specs = [elt.value for elt in value.elts]
                    return dict(tuple(part.strip() for part in spec.split('=')) for spec in specs)
    return {}


ALL_EXECUTABLES = [(pkg, exe) for pkg in PACKAGES for exe in entry_points(pkg)]


def test_the_design_cards_packages_exist():
    assert {'fumsnake_gait', 'fumsnake_driver', 'fumsnake_dynamics',
            'fumsnake_sensors'} <= set(PACKAGES)
    for folder in ('config', 'tests'):
        assert (REPO / folder).is_dir()
    assert (REPO / 'README.md').is_file()


@pytest.mark.parametrize('package', PACKAGES)
def test_package_manifest_and_setup(package):
    root = SRC / package
    manifest = ET.parse(root / 'package.xml').getroot()
    assert manifest.get('format') == '3'
    assert manifest.findtext('name') == package
    assert manifest.find('export/build_type').text == 'ament_python'
    depends = {e.text for e in manifest.iter('exec_depend')}
    modules = {spec.split(':')[0].rsplit('.', 1)[-1] for spec in entry_points(package).values()}
    if any(ROS_ADAPTER.search(m) for m in modules):
        assert 'rclpy' in depends
    if list((root / 'launch').glob('*.launch.py')):
        assert {'launch', 'launch_ros'} <= depends
    assert (root / 'resource' / package).is_file()
    cfg = (root / 'setup.cfg').read_text()
    assert f'script_dir=$base/lib/{package}' in cfg
    assert f'install_scripts=$base/lib/{package}' in cfg


@pytest.mark.integration
def test_colcon_installs_every_executable_where_ros2_run_finds_it(colcon_install):
    for package in PACKAGES:
        prefix = colcon_install.package_prefix(package)
        assert (prefix / 'share/ament_index/resource_index/packages' / package).is_file()
        assert (prefix / 'share' / package / 'package.xml').is_file()
        for launch in (SRC / package / 'launch').glob('*.launch.py'):
            assert (prefix / 'share' / package / 'launch' / launch.name).is_file()
        for data in ('urdf/*.urdf', 'rviz/*.rviz', 'foxglove/*.json'):
            for path in (SRC / package).glob(data):
                installed = prefix / 'share' / package / path.relative_to(SRC / package)
                assert installed.read_bytes() == path.read_bytes(), installed
        for exe in entry_points(package):
            path = colcon_install.executable(package, exe)
            assert path.is_file(), f'{package}/{exe} not in lib/{package}'
            assert os.access(path, os.X_OK)
    shared = colcon_install.package_prefix('fumsnake_description') / 'share' / \
        'fumsnake_description' / 'config'
    assert {p.name for p in (REPO / 'config').iterdir()} <= {p.name for p in shared.iterdir()}


#: How long every node may take to come up and report (s; ~3-6 s for nine at once on 2 cores).
UP_TIMEOUT_S = 60.0


@pytest.mark.integration
def test_every_executable_starts(colcon_install, tmp_path):
    """The one exit-status test of every executable: the nodes come up without hardware (all at
    once, their defaults: every one reports on /diagnostics, which it does from its timers once
    constructed, and is still alive), declare exactly the parameters docs/interfaces.md lists,
    and exit 0 on SIGINT; the tools answer --help and exit 0 (asked while the nodes come up:
    each imports its packages for a second or two)."""
    nodes, helps = [], {}
    for package, exe in ALL_EXECUTABLES:
        if exe in CLI_TOOLS:
            helps[exe] = subprocess.Popen(
                [str(colcon_install.executable(package, exe)), '--help'],
                env=colcon_install.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                text=True)
        else:
            nodes.append(NodeProcess(colcon_install, package, exe, log_dir=tmp_path))
    names = [Path(n.argv[0]).name for n in nodes]
    try:
        declared = up_and_declared(nodes, names)
    finally:
        for node in nodes:      # all at once, then each waited for
            node.interrupt()
        codes = {Path(node.argv[0]).name: node.stop() for node in nodes}
        answers = {}
        for exe, process in helps.items():
            try:
                answers[exe] = (*process.communicate(timeout=120), process.returncode)
            finally:
                process.kill()
    for exe, (stdout, stderr, code) in answers.items():
        assert code == 0, f'{exe} --help: exit {code}: {stderr}'
        assert 'usage' in stdout.lower(), f'{exe} --help: {stdout}'
    for node in nodes:
        name = Path(node.argv[0]).name
        assert codes[name] == 0, f'{name} exit {codes[name]}:\n{node.output()}'
    # docs/interfaces.md documents exactly the parameters each node declares
    documented = documented_parameters()
    for name, params in declared.items():
        assert name in documented, f'docs/interfaces.md has no section for {name}'
        assert params - IMPLICIT == documented[name], f'{name}: declared vs documented'


def up_and_declared(nodes, node_names) -> dict[str, set[str]]:
    """Wait until every node reported on /diagnostics (its status names start with its own
    name), check each is alive, and ask each for its parameter names (ListParameters)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import ListParameters
    from rclpy.node import Node

    from support.rclpy_helpers import Collector, Spinner, ros_context
    from support.workspace import wait_for

    out = {}
    with ros_context() as context:
        probe = Node('packaging_probe', context=context)
        reports = Collector(probe, DiagnosticArray, '/diagnostics')

        def reported() -> set[str]:
            return {status.name.split(':')[0] for array in reports.snapshot()
                    for status in array.status}

        with Spinner(context, probe):
            for node in nodes:
                # the node's own failure at once, not after the timeout
                assert wait_for(lambda n=node: not n.alive() or Path(n.argv[0]).name
                                in reported(), UP_TIMEOUT_S), \
                    f'{node.argv[0]}: no report in {UP_TIMEOUT_S} s:\n{node.output()}'
                assert node.alive(), f'{node.argv[0]} died:\n{node.output()}'
            # every node asked at once (one at a time, discovery and the answers took 4 s)
            clients = {name: probe.create_client(ListParameters, f'/{name}/list_parameters')
                       for name in node_names}
            futures = {}
            for name, client in clients.items():
                if not client.wait_for_service(timeout_sec=10.0):
                    out[name] = {'<no list_parameters service: node name != executable name?>'}
                    continue
                futures[name] = client.call_async(ListParameters.Request())
            for name, future in futures.items():
                assert wait_for(future.done, 10.0), f'{name}: ListParameters unanswered'
                out[name] = set(future.result().result.names)
            for node in nodes:
                assert node.alive(), f'{node.argv[0]} died:\n{node.output()}'
        probe.destroy_node()
    return out


def core_modules():
    node_modules = {entry_points(pkg)[exe].split(':')[0] for pkg, exe in ALL_EXECUTABLES
                    if exe not in CLI_TOOLS}
    for package in PACKAGES:
        for path in sorted((SRC / package / package).rglob('*.py')):
            module = '.'.join(path.relative_to(SRC / package).with_suffix('').parts)
            if module not in node_modules and not ROS_ADAPTER.search(module.rsplit('.', 1)[-1]):
                yield module


BLOCK_RCLPY = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == 'rclpy' or name.startswith('rclpy.'):
            raise ImportError('rclpy is blocked: pure cores must not import it')
sys.meta_path.insert(0, Block())
import importlib
for name in sys.argv[1:]:
    importlib.import_module(name)
"""


def test_pure_cores_import_without_rclpy():
    modules = list(core_modules())
    assert 'fumsnake_gait.gait.generator' in modules
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(SRC / p) for p in PACKAGES))
    result = subprocess.run([sys.executable, '-c', BLOCK_RCLPY, *modules], env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


#: The most lines a module of src/ has: a longer one holds more than one job (docs/house.md §5).
MAX_MODULE_LINES = 500
#: Modules and folders allowed over it, with the reason.
LONG_MODULES = {
    # one compiled formulation: evaluate() computes M, H, G and F in one numba pass over the
    # links, every entry point reads pack_parameters' layout, and the module is checked and
    # warmed as a whole (docs/house.md §5)
    'fumsnake_dynamics/fumsnake_dynamics/model/fast.py',
}
LONG_FOLDERS = (
    # being rewritten on the model branch (fit.py reaches 515 lines there); split by job
    # (residuals apart from the fit) once it lands (docs/house.md §5, §11)
    'fumsnake_dynamics/fumsnake_dynamics/identification/',
)


def test_no_module_of_src_is_over_500_lines():
    long = {}
    for path in sorted(SRC.rglob('*.py')):
        name = path.relative_to(SRC).as_posix()
        if name in LONG_MODULES or name.startswith(LONG_FOLDERS):
            continue
        lines = len(path.read_text().splitlines())
        if lines > MAX_MODULE_LINES:
            long[name] = lines
    assert not long, f'split these by job: {long}'


LAUNCH_FILES = sorted(SRC.glob('*/launch/*.launch.py'))
_LAUNCH_IMPORTS = {'launch', 'launch_ros', 'os', 'pathlib', 'ament_index_python'}
#: Nodes the launch files start from Jazzy's apt packages (package: executable), each an
#: exec_depend of the launching package; development machines run a stand-in of dev/.
APT_NODES = {'robot_state_publisher': 'robot_state_publisher'}


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_files_are_declarative_and_name_what_exists(path):
    """launch/launch_ros are not installable here: check launch files by reading them."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [node.module] if isinstance(node, ast.ImportFrom) else \
                [alias.name for alias in node.names]
            for name in names:
                assert name.split('.')[0] in _LAUNCH_IMPORTS, f'{path.name} imports {name}'
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    constants = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
                 and isinstance(n.value, ast.Constant) for t in n.targets
                 if isinstance(t, ast.Name)}

    def const(expr):
        if isinstance(expr, ast.Constant):
            return expr.value
        return constants.get(getattr(expr, 'id', None))

    launched = 0
    for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call)):
        name = getattr(call.func, 'id', None)
        kwargs = {k.arg: k.value for k in call.keywords}
        if name == 'Node':
            package, executable = const(kwargs['package']), const(kwargs['executable'])
            if package is None or executable is None:
                continue  # inside a local helper: its calls are checked below
            if 'name' in kwargs:
                assert const(kwargs['name']) == executable  # node name = executable name
        elif name == 'node' and len(call.args) >= 2:
            package, executable = const(call.args[0]), const(call.args[1])  # a local helper
        elif name == 'IncludeLaunchDescription':
            launched += 1
            continue
        else:
            continue
        if package in APT_NODES:
            assert executable == APT_NODES[package]
            manifest = ET.parse(path.parents[1] / 'package.xml').getroot()
            assert package in {e.text for e in manifest.iter('exec_depend')}
        else:
            assert executable in entry_points(package), f'{package}/{executable} does not exist'
        launched += 1
    assert launched
    for node in (n for n in ast.walk(tree) if isinstance(n, ast.Constant)):
        if isinstance(node.value, str) and node.value.endswith('.launch.py'):
            assert any(SRC.glob(f'*/launch/{node.value}')), node.value
    for node in (n for n in ast.walk(tree) if isinstance(n, ast.Constant)):
        if isinstance(node.value, str) and re.fullmatch(r'[\w.-]+\.yaml', node.value):
            assert (REPO / 'config' / node.value).is_file(), node.value


def test_gait_node_takes_the_shipped_parameter_file():
    """config/gait_node.yaml as ``ros2 run fumsnake_gait gait_node --ros-args --params-file``
    passes it (the node built in-process from that command line), a ``-p`` after it winning."""
    from fumsnake_gait.gait_node import GaitNode
    from support.rclpy_helpers import ros_context

    params = REPO / 'config' / 'gait_node.yaml'
    with ros_context(['--ros-args', '--params-file', str(params), '-p', 'rate_hz:=50']) as ctx:
        node = GaitNode(context=ctx)
        try:
            assert node.get_parameter('rate_hz').value == 50.0
            shipped = yaml.safe_load(params.read_text())
            (section,) = shipped.values()
            for name, value in section['ros__parameters'].items():
                if name != 'rate_hz':
                    assert node.get_parameter(name).value == value, name
        finally:
            node.destroy_node()
