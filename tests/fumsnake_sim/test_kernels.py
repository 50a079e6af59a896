"""fumsnake_sim.kernels' command line (that the warm-up leaves no kernel for the plant to
compile is checked on a whole-stack run: tests/test_simulated_robot.py)."""

from fumsnake_sim import kernels


def test_the_command_line_takes_one_config_at_most(capsys):
    assert kernels.main(['a.yaml', 'b.yaml']) == 2
    assert 'usage' in capsys.readouterr().err
