"""scripts/check_robot_deps: the audit of the robot's install (imports, pins, rosdep keys).

Pure Python (no ROS): a synthetic workspace with known gaps, then the real tree."""

import importlib.machinery
import importlib.metadata
import importlib.util
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / 'scripts' / 'check_robot_deps'
_loader = importlib.machinery.SourceFileLoader('check_robot_deps', str(SCRIPT))
_spec = importlib.util.spec_from_loader('check_robot_deps', _loader)
deps = importlib.util.module_from_spec(_spec)
sys.modules['check_robot_deps'] = deps  # dataclasses look their module up
_loader.exec_module(deps)

PACKAGE_XML = """<?xml version="1.0"?>
<package format="3">
  <name>{name}</name>
  <version>0.1.0</version>
  <description>test</description>
  <maintainer email="a@b.c">a</maintainer>
  <license>Apache-2.0</license>
{depends}
  <export><build_type>ament_python</build_type></export>
</package>
"""

README = """# A robot

## On the robot (Ubuntu)

```bash
rosdep install --from-paths src --ignore-src -y
echo "yaml file://$PWD/src/ws/src/pkg_a/rosdep.yaml" | sudo tee /etc/ros/x.list
pip install --break-system-packages fakebags==0.11.9 \\
    fakecap==1.6.0   # a comment
# pip install notapin==1.0 (a comment line is no command)
```

Prose mentioning pip install nothing==2.0 outside a code block.

## Next section

```bash
pip install elsewhere==1.0
```
"""


def write_package(src: Path, name: str, depends: dict[str, list[str]], files: dict[str, str]):
    folder = src / name
    (folder / name).mkdir(parents=True)
    lines = [f'  <{tag}>{key}</{tag}>' for tag, keys in depends.items() for key in keys]
    (folder / 'package.xml').write_text(PACKAGE_XML.format(name=name, depends='\n'.join(lines)))
    (folder / 'setup.py').write_text('from setuptools import setup\nimport notinstalled\n')
    for relative, text in files.items():
        path = folder / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))


@pytest.fixture
def workspace(tmp_path):
    """Two packages: pkg_a imports numpy (key), rclpy (key), yaml (no key), av (lazily, a key
    of the project's own rosdep rule), fakebags (a README pin), pkg_b (no exec_depend); pkg_b's
    launch file starts pkg_a (an exec_depend) and looks up pkg_c (none)."""
    src = tmp_path / 'src'
    write_package(src, 'pkg_a', {'exec_depend': ['python3-numpy', 'rclpy', 'python3-av'],
                                 'test_depend': ['python3-pytest']}, {
        'pkg_a/__init__.py': '',
        'pkg_a/node.py': """
            import importlib
            import os.path
            import numpy as np
            from rclpy.node import Node
            from . import sibling
            from pkg_a import other

            def camera():
                return importlib.import_module('av')

            def load():
                import yaml
                from fakebags.rosbag2 import Reader
                import pkg_b.tools
        """,
        'pkg_a/sub/__init__.py': 'import distutils\n',
        'test/test_node.py': 'import pytest\nimport notinstalled\n',
    })
    write_package(src, 'pkg_b', {'exec_depend': ['pkg_a', 'launch']}, {
        'pkg_b/__init__.py': '',
        'pkg_b/tools.py': 'import json\n',
        'launch/b.launch.py': """
            from launch import LaunchDescription
            from launch_ros.substitutions import FindPackageShare

            def node(package, executable):
                return (package, executable)

            def generate_launch_description():
                FindPackageShare('pkg_c')
                return LaunchDescription([node('pkg_a', 'exe'), node(package='pkg_a')])
        """,
    })
    (src / 'pkg_a' / 'rosdep.yaml').write_text('python3-av:\n  ubuntu: [python3-av]\n')
    (tmp_path / 'README.md').write_text(README)
    (tmp_path / 'constraints.txt').write_text('fakebags==0.11.9\nfakecap==1.5.0\n')
    return tmp_path


def failures_about(report, text):
    return [f for f in report.failures if text in f]


def test_an_import_without_a_key_or_a_pin_fails(workspace):
    report = deps.audit(workspace)
    assert failures_about(report, 'pkg_a: import yaml (pkg_a/pkg_a/node.py:13)')
    assert 'python3-yaml' in failures_about(report, 'import yaml')[0]
    # python 3.12 has no distutils, whatever Python runs the audit
    assert failures_about(report, 'pkg_a: import distutils')
    assert failures_about(report, 'pkg_a: import pkg_b (pkg_a/pkg_a/node.py:15): no exec_depend')
    assert failures_about(report, 'pkg_b: starts or looks up pkg_c')
    assert failures_about(report, 'pkg_b: import launch_ros')
    # a pin that is not constraints.txt's version
    assert failures_about(report, 'fakecap==1.6.0, but constraints.txt has 1.5.0')
    assert len(report.failures) == 6, report.failures


def test_what_covers_each_import(workspace):
    text = '\n'.join(deps.audit(workspace).lines)
    for line in ('numpy                    key python3-numpy',
                 'rclpy                    key rclpy',
                 'av                       key python3-av',
                 'fakebags                 pip fakebags==0.11.9 (README line 8)',
                 'pkg_a                    key pkg_a (exec_depend)'):
        assert line in text, line
    # setup.py and tests are not installed; relative and own-package imports are the package's
    assert 'notinstalled' not in text
    assert 'sibling' not in text
    assert 'launch                   key launch' in text
    assert '(standard library: __future__, importlib, os)' not in text  # no __future__ here
    assert '(standard library: importlib, os)' in text


def test_covering_the_gaps_passes(workspace):
    xml = workspace / 'src' / 'pkg_a' / 'package.xml'
    xml.write_text(xml.read_text().replace(
        '<exec_depend>rclpy</exec_depend>', '<exec_depend>rclpy</exec_depend>\n'
        '  <exec_depend>python3-yaml</exec_depend>\n  <exec_depend>pkg_b</exec_depend>'))
    (workspace / 'src' / 'pkg_a' / 'pkg_a' / 'sub' / '__init__.py').write_text('import json\n')
    xml = workspace / 'src' / 'pkg_b' / 'package.xml'
    xml.write_text(xml.read_text().replace(
        '<exec_depend>launch</exec_depend>', '<exec_depend>launch</exec_depend>\n'
        '  <exec_depend>launch_ros</exec_depend>\n  <exec_depend>pkg_c</exec_depend>'))
    (workspace / 'constraints.txt').write_text('fakebags==0.11.9\nfakecap==1.6.0\n')
    report = deps.audit(workspace)
    assert report.failures == []
    # without rosdistro the keys outside the workspace and the project's rules are unchecked
    assert set(report.unchecked) == {'python3-numpy', 'rclpy', 'python3-pytest', 'python3-yaml',
                                     'launch', 'launch_ros', 'pkg_c'}


def test_readme_pins_come_from_the_robot_sections_pip_commands_only():
    pins = deps.readme_pins(README)
    assert [(p.distribution, p.version, p.line) for p in pins] == [
        ('fakebags', '0.11.9', 8), ('fakecap', '1.6.0', 8)]
    with pytest.raises(ValueError, match='On the robot'):
        deps.readme_pins('# nothing\n')


def test_a_pins_requirements_must_be_pinned_or_given_by_a_key(workspace):
    """mcap (installed here) requires lz4 and zstandard: pip would pull them in unpinned."""
    version = {name: importlib.metadata.version(name) for name in ('mcap', 'lz4', 'zstandard')}
    readme = workspace / 'README.md'
    readme.write_text(README.replace('fakecap==1.6.0', f'mcap=={version["mcap"]}'))
    (workspace / 'constraints.txt').write_text(
        'fakebags==0.11.9\n' + ''.join(f'{n}=={v}\n' for n, v in version.items()))
    report = deps.audit(workspace)
    assert failures_about(report, f"mcap=={version['mcap']} requires 'lz4'")
    assert failures_about(report, f"mcap=={version['mcap']} requires 'zstandard'")
    assert 'requirements of the pins not checked (not installed here at the pinned version): ' \
           'fakebags' in '\n'.join(report.lines)
    readme.write_text(README.replace('fakecap==1.6.0', ' '.join(
        f'{n}=={v}' for n, v in version.items())))
    report = deps.audit(workspace)
    assert not failures_about(report, 'requires')


@pytest.mark.parametrize('rule, expected', [
    ({'ubuntu': ['python3-numpy']}, ('apt', ['python3-numpy'])),
    ({'ubuntu': {'noble': ['python3-x'], 'focal': ['python-x']}}, ('apt', ['python3-x'])),
    ({'ubuntu': {'focal': ['python3-x']}}, None),
    ({'ubuntu': {'*': ['python3-x'], 'noble': None}}, None),
    ({'ubuntu': {'*': ['python3-x'], 'jammy': None}}, ('apt', ['python3-x'])),
    ({'ubuntu': {'pip': {'packages': ['mujoco']}}}, ('pip', ['mujoco'])),
    ({'ubuntu': {'noble': {'apt': {'packages': ['a', 'b']}}}}, ('apt', ['a', 'b'])),
    ({'*': {'pip': {'packages': ['mss']}}}, ('pip', ['mss'])),
    ({'debian': ['python3-x']}, None),
    ({'ubuntu': []}, None),
])
def test_rosdep_rules_resolved_for_noble(rule, expected):
    assert deps.resolve_rule(rule) == expected


@pytest.fixture
def rosdistro(tmp_path):
    root = tmp_path / 'rosdistro'
    (root / 'rosdep').mkdir(parents=True)
    (root / 'jazzy').mkdir()
    (root / 'rosdep' / 'base.yaml').write_text('libfoo:\n  ubuntu: [libfoo1]\n')
    (root / 'rosdep' / 'python.yaml').write_text(textwrap.dedent("""
        python3-numpy:
          ubuntu: [python3-numpy]
        python3-pytest:
          ubuntu: [python3-pytest]
        python3-yaml:
          ubuntu:
            focal: [python3-yaml]
            noble: null
    """))
    (root / 'jazzy' / 'distribution.yaml').write_text(textwrap.dedent("""
        repositories:
          rclpy:
            release: {packages: [rclpy], version: 7.1.6-1}
          launch:
            release: {packages: [launch, launch_xml], version: 3.4.0-1}
          launch_ros:
            release: {version: 0.26.0-1}
          unreleased_thing:
            source: {type: git}
    """))
    return root


def test_keys_resolve_for_noble_with_rosdistro(workspace, rosdistro):
    report = deps.audit(workspace, deps.Rosdistro(rosdistro))
    text = '\n'.join(report.lines)
    assert 'python3-numpy              apt python3-numpy' in text
    assert 'rclpy                      apt ros-jazzy-rclpy' in text
    assert 'jazzy release 7.1.6-1' in text
    assert 'launch_ros                 apt ros-jazzy-launch-ros' not in text  # not a key here
    assert 'python3-av                 apt python3-av' in text  # the project's registered rule
    assert report.unchecked == []
    # launch_ros is released (repository name = package), pkg_c is nothing
    assert not failures_about(report, 'key launch_ros')
    xml = workspace / 'src' / 'pkg_a' / 'package.xml'
    xml.write_text(xml.read_text().replace('<exec_depend>rclpy</exec_depend>',
                                           '<exec_depend>rclpy</exec_depend>\n'
                                           '  <exec_depend>python3-yaml</exec_depend>\n'
                                           '  <exec_depend>unreleased_thing</exec_depend>'))
    report = deps.audit(workspace, deps.Rosdistro(rosdistro))
    assert failures_about(report, 'key python3-yaml (pkg_a): rosdistro has no rule for ubuntu '
                                  'noble')
    assert failures_about(report, 'key unreleased_thing (pkg_a): not a rosdep rule and not a '
                                  'package released in jazzy')


def test_a_rule_file_the_readme_does_not_register_is_not_used(workspace, rosdistro):
    readme = workspace / 'README.md'
    readme.write_text(readme.read_text().replace('src/pkg_a/rosdep.yaml', 'elsewhere.yaml'))
    report = deps.audit(workspace, deps.Rosdistro(rosdistro))
    assert failures_about(report, 'key python3-av (pkg_a): not a rosdep rule')


def test_a_git_directory_of_rosdistro_is_read_at_head(rosdistro, tmp_path):
    git = ['git', '-c', 'user.name=t', '-c', 'user.email=t@t', '-C', str(rosdistro)]
    subprocess.run([*git, 'init', '-q'], check=True)
    subprocess.run([*git, 'add', '.'], check=True)
    subprocess.run([*git, 'commit', '-qm', 'rules'], check=True)
    bare = tmp_path / 'bare.git'
    subprocess.run(['git', 'clone', '-q', '--bare', str(rosdistro), str(bare)], check=True)
    distro = deps.Rosdistro(bare)
    assert 'python3-numpy' in distro.rules and distro.released['launch_xml'] == '3.4.0-1'
    assert distro.revision.split()[0] != 'revision'


def test_the_real_tree_every_import_covered():
    """The repository as it is: every import of every installed module is covered by a key or
    a README pin, the pins are constraints.txt's and (where this venv has them at the pinned
    version) their requirements are pinned or given by a key. Keys need rosdistro: the script
    names them as unchecked here."""
    report = deps.audit(deps.REPO)
    assert report.failures == [], '\n'.join(report.failures)
    text = '\n'.join(report.lines)
    assert 'mujoco                   pip mujoco==4.0.1' in text
    assert 'av                       key python3-av' in text
    assert 'requirements of the pins not checked' not in text, text


def test_the_script_exits_1_on_a_gap_and_names_it(workspace, monkeypatch):
    monkeypatch.setattr(deps, 'REPO', workspace)
    assert deps.main([]) == 1
    result = subprocess.run([sys.executable, str(SCRIPT), '--rosdistro', '/nonexistent'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and 'check_robot_deps:' in result.stderr
