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
    assert warm_up(Install(install), 'runs/robot.yaml') is True
    assert [args[-1] for args, _ in started] == [str(tmp_path / 'runs' / 'robot.yaml')] * 2
    assert {cwd for _, cwd in started} == {install}
    # an installed config's name stays a name (the kernels resolve it in the install)
    (install / workspace.WARM_STAMP).unlink()
    started.clear()
    assert warm_up(Install(install), 'fumsnake5.yaml') is True
    assert [args[-1] for args, _ in started] == ['fumsnake5.yaml'] * 2
