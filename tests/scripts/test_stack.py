"""scripts/stack.py's choice of nodes and their parameters, without starting them: what
``--without`` leaves out, and the run's own parameter file."""

import pytest

import stack

pytestmark = pytest.mark.integration   # node_parameters reads the installed config


def test_without_dynamics_node_leaves_the_model_out_and_starts_the_rest(colcon_install,
                                                                         tmp_path):
    everything = stack.sim_nodes(stack.parse_args([]))
    without = stack.sim_nodes(stack.parse_args(['--without', 'dynamics_node']))
    assert set(everything) - set(without) == {('fumsnake_dynamics', 'dynamics_node')}
    assert [exe for _, exe in without] == [exe for _, exe in everything
                                           if exe != 'dynamics_node']   # same start order
    params = stack.node_parameters(stack.parse_args(['--without', 'dynamics_node']), tmp_path,
                                 colcon_install)
    assert 'dynamics_node' not in params
    assert set(params) == {exe for _, exe in without}
    # the mocks still attach to the plant
    assert params['mock_bus']['plant_port'] == params['plant']['port'] != ''


def test_without_the_plant_the_mocks_run_on_their_own(colcon_install, tmp_path):
    params = stack.node_parameters(stack.parse_args(['--without', 'plant']), tmp_path,
                                 colcon_install)
    assert 'plant' not in params
    assert params['mock_bus']['plant_port'] == '' == params['mock_link_boards']['plant_port']


def test_set_reaches_one_node_and_a_bad_one_is_refused(colcon_install, tmp_path):
    params = stack.node_parameters(stack.parse_args(['--set', 'mock_bus:stuck_ids:=[4]']),
                                 tmp_path, colcon_install)
    assert params['mock_bus']['stuck_ids'] == '[4]'
    assert 'stuck_ids' not in params['driver_node']
    with pytest.raises(SystemExit, match='bad --set'):
        stack.node_parameters(stack.parse_args(['--set', 'no_such_node:x:=1']), tmp_path,
                            colcon_install)
