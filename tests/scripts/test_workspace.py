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
