"""scripts/lib/workspace.py: an install is warmed once, and a build makes it cold again."""

from support.workspace import Install, warm_up
import workspace


def test_a_warm_install_is_not_warmed_again(tmp_path):
    (tmp_path / workspace.WARM_STAMP).write_text('warmed with fumsnake5.yaml\n')
    # nothing of the install is there to run: a second warm-up must not try
    assert warm_up(Install(tmp_path)) is False


def test_the_session_install_is_warm(colcon_install):
    assert (colcon_install.prefix / workspace.WARM_STAMP).is_file()
    assert warm_up(colcon_install) is False


def test_a_config_file_named_from_here_reaches_the_kernels_as_a_full_path(tmp_path,
                                                                          monkeypatch):
    """The kernels run in the install: a config given relative to the caller's folder (as
    scripts/governor_defaults.py gives its payload configs) must reach them whole."""
    (tmp_path / 'runs').mkdir()
    (tmp_path / 'runs' / 'robot.yaml').write_text('{}\n')
    install = tmp_path / 'install'
    install.mkdir()
    monkeypatch.chdir(tmp_path)
    started = []

    class Finished:
        returncode = 0

        def __init__(self, args, **kwargs):
            started.append((args, kwargs['cwd']))
            self.args = args

        def communicate(self, timeout):
            return '', None

    monkeypatch.setattr(workspace.subprocess, 'Popen', Finished)
    monkeypatch.delenv('PYTHONPYCACHEPREFIX', raising=False)   # the kernels' runs only
    assert warm_up(Install(install), 'runs/robot.yaml') is True
    assert [args[-1] for args, _ in started] == [str(tmp_path / 'runs' / 'robot.yaml')] * 2
    assert {cwd for _, cwd in started} == {install}
    # an installed config's name stays a name (the kernels resolve it in the install)
    (install / workspace.WARM_STAMP).unlink()
    started.clear()
    assert warm_up(Install(install), 'fumsnake5.yaml') is True
    assert [args[-1] for args, _ in started] == ['fumsnake5.yaml'] * 2
    # with a byte-code folder, a third process imports every executable's module
    (install / workspace.WARM_STAMP).unlink()
    started.clear()
    monkeypatch.setenv('PYTHONPYCACHEPREFIX', str(tmp_path / 'pycache'))
    monkeypatch.delenv('PYTHONDONTWRITEBYTECODE', raising=False)
    assert warm_up(Install(install), 'fumsnake5.yaml') is True
    assert [args[1:] for args, _ in started][2:] == [['-c', workspace.IMPORT_EVERY_EXECUTABLE]]
    # not where no byte code would be written
    (install / workspace.WARM_STAMP).unlink()
    started.clear()
    monkeypatch.setenv('PYTHONDONTWRITEBYTECODE', '1')
    assert warm_up(Install(install), 'fumsnake5.yaml') is True
    assert len(started) == 2


def test_the_import_warm_up_compiles_what_every_executable_imports(colcon_install, tmp_path):
    """Run for real on the session's install into a new byte-code folder: the modules of the
    nodes (and what they import: rclpy) have their byte code there afterwards."""
    import subprocess
    import sys

    env = colcon_install.env({'PYTHONPYCACHEPREFIX': str(tmp_path)})
    env.pop('PYTHONDONTWRITEBYTECODE', None)
    result = subprocess.run([sys.executable, '-c', workspace.IMPORT_EVERY_EXECUTABLE],
                            cwd=colcon_install.prefix, env=env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    compiled = {p.name.split('.')[0] for p in tmp_path.rglob('*.pyc')}
    for module in ('driver_node', 'mock_bus_node', 'gait_node', 'link_sensors_node',
                   'camera_node', 'mock_camera_node', 'mock_link_boards_node', 'ros_node', 'node'):
        assert module in compiled, (module, result.stdout)
