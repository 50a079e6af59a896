"""The ``simulate`` command: CSV and PNG outputs, argument errors, the installed executable."""

import csv
import subprocess

import numpy as np
import pytest

from fumsnake_dynamics import simulate

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def _rows(path):
    with path.open(encoding='utf-8') as handle:
        return list(csv.reader(handle))


def test_csv_and_plot(tmp_path, capsys, paper_config):
    out, fig = tmp_path / 'out.csv', tmp_path / 'fig5.png'
    code = simulate.main(['--config', 'paper_sim.yaml', '--duration', '0.5', '--dt', '0.001',
                          '--settle', '0.5', '--csv', str(out), '--plot', str(fig),
                          '--no-progress'])
    assert code == 0
    rows = _rows(out)
    header = rows[0]
    assert header[:7] == ['t', 'vsop_x', 'vsop_y', 'vsop_z', 'vsop_yaw', 'vsop_roll',
                          'vsop_pitch']
    assert header[7:] == [f'tau_{name}' for name in paper_config.joint_names]
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (501, 17)
    np.testing.assert_allclose(data[:, 0], np.arange(501) * 1e-3, atol=1e-9)
    assert np.all(np.isfinite(data))
    assert fig.read_bytes()[:8] == PNG_MAGIC
    assert 'peak |tau_joint3_v|' in capsys.readouterr().out


def test_gait_overrides_change_the_torques(tmp_path):
    a, b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    base = ['--config', 'paper_sim.yaml', '--duration', '0.2', '--settle', '0.2',
            '--no-progress']
    assert simulate.main([*base, '--csv', str(a)]) == 0
    assert simulate.main([*base, '--csv', str(b), '--amplitude-v-deg', '10']) == 0
    ta = np.array(_rows(a)[1:], dtype=float)[:, 7:]
    tb = np.array(_rows(b)[1:], dtype=float)[:, 7:]
    assert np.abs(ta - tb).max() > 1e-3


def test_literal_normal_force_reading_changes_the_result(tmp_path):
    a, b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    base = ['--config', 'paper_sim.yaml', '--duration', '1.5', '--settle', '1.0',
            '--no-progress']
    assert simulate.main([*base, '--csv', str(a)]) == 0
    assert simulate.main([*base, '--csv', str(b), '--normal-force', 'literal']) == 0
    ta = np.array(_rows(a)[1:], dtype=float)[:, 7:]
    tb = np.array(_rows(b)[1:], dtype=float)[:, 7:]
    assert np.abs(ta - tb).max() > 1e-4
    peaks_a, peaks_b = np.abs(ta).max(axis=0), np.abs(tb).max(axis=0)
    # a small change: <= 15 % in this start transient, <= 3.8 % on the 10 s run (docs)
    np.testing.assert_allclose(peaks_b, peaks_a, rtol=0.2)


@pytest.mark.parametrize('args, match', [
    (['--amplitude-h-deg', '40'], 'joint limit'),
    (['--duration', '-1'], 'duration'),
    (['--config', 'no_such_robot.yaml'], 'no_such_robot'),
])
def test_bad_arguments_exit_2_with_a_reason(args, match, capsys):
    assert simulate.main(['--config', 'paper_sim.yaml', *args]) == 2
    assert match in capsys.readouterr().err


def test_help_exits_0(capsys):
    with pytest.raises(SystemExit) as info:
        simulate.main(['--help'])
    assert info.value.code == 0
    assert '--amplitude-h-deg' in capsys.readouterr().out


@pytest.mark.integration
def test_installed_simulate_runs_and_caches_compiled_code(colcon_install, tmp_path):
    exe = colcon_install.executable('fumsnake_dynamics', 'simulate')
    env = colcon_install.env()
    help_run = subprocess.run([str(exe), '--help'], env=env, capture_output=True, text=True,
                              timeout=60)
    assert help_run.returncode == 0, help_run.stderr
    out = tmp_path / 'out.csv'
    result = subprocess.run([str(exe), '--config', 'paper_sim.yaml', '--duration', '0.3',
                             '--settle', '0.2', '--csv', str(out)], env=env,
                            capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr
    assert len(_rows(out)) == 302
    assert 'simulate' in result.stderr  # the progress bar goes to stderr
    site = next(colcon_install.package_prefix('fumsnake_dynamics').glob(
        'lib/python*/site-packages/fumsnake_dynamics/model'))
    assert list((site / '__pycache__').glob('fast.*.nbi')), 'numba cache not written'
