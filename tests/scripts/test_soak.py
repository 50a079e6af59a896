"""The 60-second soak (scripts/soak.py, seed 7: every fault kind once or twice, camera_node
SIGKILLed and respawned): every fault detected on /diagnostics and recovered, no goal beyond the
joint limit on the bus, no unplanned node exit. The 10-minute soak is a benchmark
(scripts/bench_soak.py); the stream coverage and RSS bounds are judged there (they depend on
how busy the host is)."""

import json
import os
import subprocess
import sys

import pytest

from support import ros_env
from support.workspace import REPO

pytestmark = [pytest.mark.integration, pytest.mark.stack]

SEED = 7


@pytest.fixture(scope='module')
def soak(colcon_install, tmp_path_factory):
    out = tmp_path_factory.mktemp('soak')
    env = ros_env.apply(dict(os.environ))
    result = subprocess.run([sys.executable, str(REPO / 'scripts' / 'soak.py'), '--minutes',
                             '1', '--seed', str(SEED), '--quiet', '--out', str(out),
                             '--install', str(colcon_install.prefix)],
                            env=env, capture_output=True, text=True, timeout=400)
    runs = sorted(out.iterdir())
    assert len(runs) == 1, result.stdout[-3000:] + result.stderr[-3000:]
    report = runs[0] / 'soak.json'
    assert report.is_file(), result.stdout[-3000:] + result.stderr[-3000:]
    return json.loads(report.read_text()), result.stdout


def test_every_fault_kind_was_thrown(soak):
    report, table = soak
    kinds = {f['kind'] for f in report['faults']}
    assert len(kinds) == 19, table      # 18 mock switches and rogues + the SIGKILL
    assert all(f['took'] for f in report['faults']), table


def test_every_fault_was_detected_and_recovered(soak):
    report, table = soak
    missed = [(f['kind'], f['injected_s'], f['detected_after_s'], f['recovered_after_s'])
              for f in report['faults'] if not f['ok']]
    assert not missed, table
    for f in report['faults']:
        if f['kind'] != 'parameter burst':
            assert f['detected_by'], f


def test_no_goal_beyond_the_joint_limit_and_no_unplanned_exit(soak):
    report, table = soak
    assert report['goal_writes'] > 1000, table
    assert report['goals_beyond_limit'] == 0, table
    assert report['unplanned_exits'] == [], table


def test_the_killed_node_came_back(soak):
    report, table = soak
    kills = [f for f in report['faults'] if f['kind'].startswith('SIGKILL')]
    assert kills, table
    assert all(f['detail'].get('restarted_s') is not None for f in kills), table
    assert report['rss']['camera_node']['restarts'] == len(kills), table


def test_no_jam_is_reported_but_the_injected_ones(soak):
    """The governor on (the stack's default), the wall scene: a servo loaded by the wall, by
    the other faults or by the governor's small gaits is never called jammed; the injected
    stuck servo is (test_every_fault_was_detected_and_recovered)."""
    report, table = soak
    assert report['false_jams'] == [], table
    assert report['jam_reports'] > 0, table
