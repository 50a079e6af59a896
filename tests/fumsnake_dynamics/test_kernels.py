"""fumsnake_dynamics.kernels' command line (that the warm-up leaves no kernel for a node to
compile is checked on a whole-stack run: tests/test_simulated_robot.py)."""

import pytest

from fumsnake_dynamics import kernels


@pytest.mark.parametrize('argv', [['-h'], ['a.yaml', 'b.yaml']])
def test_the_command_line_takes_one_config_at_most(argv, capsys):
    assert kernels.main(argv) == 2
    assert 'usage' in capsys.readouterr().err
