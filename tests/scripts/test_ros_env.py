"""scripts/lib/ros_env.py: the one ROS environment of the scripts and tests."""

import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

from support import ros_env

SCRIPT = Path(__file__).resolve().parents[2] / 'scripts' / 'lib' / 'ros_env.py'


@pytest.mark.parametrize('pid', [0, 1, 99, 100, 101, 4_194_303, 123_456])
def test_the_default_domain_is_in_the_safe_range(pid):
    assert ros_env.default_domain_id(pid) in ros_env.SAFE_DOMAIN_IDS
    assert ros_env.SAFE_DOMAIN_IDS == range(0, 102)


def test_localhost_discovery_and_a_domain_when_none_is_set():
    env = ros_env.apply({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                         'ROS_STATIC_PEERS': '192.168.1.2'})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in env
    assert int(env['ROS_DOMAIN_ID']) in ros_env.SAFE_DOMAIN_IDS
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env


def test_a_domain_and_a_profile_the_caller_set_are_kept():
    env = ros_env.apply({'ROS_DOMAIN_ID': '215', 'FASTRTPS_DEFAULT_PROFILES_FILE': '/my.xml'},
                        fastdds_profile=ros_env.FASTDDS_PROFILE)
    assert (env['ROS_DOMAIN_ID'], env['FASTRTPS_DEFAULT_PROFILES_FILE']) == ('215', '/my.xml')
    env = ros_env.apply({}, fastdds_profile=ros_env.FASTDDS_PROFILE)
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(ros_env.FASTDDS_PROFILE)
    assert ros_env.FASTDDS_PROFILE.is_file()


@pytest.mark.parametrize('preset, expected', [('', None), ('42', '42')])
def test_the_shell_form_exports_the_same(preset, expected):
    env = {k: v for k, v in os.environ.items() if not k.startswith('ROS_')}
    if preset:
        env['ROS_DOMAIN_ID'] = preset
    env['ROS_STATIC_PEERS'] = '10.0.0.1'
    shell = (f'eval "$({sys.executable} {SCRIPT})"; '
             'echo "$ROS_AUTOMATIC_DISCOVERY_RANGE $ROS_DOMAIN_ID ${ROS_STATIC_PEERS-unset}"')
    out = subprocess.run(['bash', '-c', shell], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[0] == 'LOCALHOST' and out[2] == 'unset'
    assert out[1] == expected if expected else int(out[1]) in ros_env.SAFE_DOMAIN_IDS


def test_no_script_or_test_sets_the_discovery_environment_itself():
    """One set-up: every script and test that picks a domain or the discovery range does it
    through ros_env (a formula of its own was how ids outside 0-101 crept in)."""
    from support.workspace import REPO

    own = re.compile(r"export ROS_(DOMAIN_ID|AUTOMATIC_DISCOVERY_RANGE)="
                     r"|setdefault\(\s*['\"]ROS_(DOMAIN_ID|AUTOMATIC_DISCOVERY_RANGE)"
                     r"|\[['\"]ROS_(DOMAIN_ID|AUTOMATIC_DISCOVERY_RANGE)['\"]\]\s*="
                     r"|ROS_AUTOMATIC_DISCOVERY_RANGE=['\"]LOCALHOST"
                     r"|ROS_DOMAIN_ID[^\n]*%\s*\d")
    files = [p for p in (REPO / 'scripts').rglob('*') if p.is_file() and p.suffix in ('', '.py')]
    files += list((REPO / 'tests').rglob('*.py'))
    offenders = sorted(str(p.relative_to(REPO)) for p in files
                       if p.name not in ('ros_env.py', 'test_ros_env.py')
                       and '__pycache__' not in p.parts and own.search(p.read_text()))
    assert offenders == []


@pytest.mark.parametrize('session', [0, 1, 37, 64, 100, 101])
def test_every_xdist_worker_has_a_safe_domain_of_its_own(session):
    """pytest-xdist workers (gw0, gw1, ...) of one session never share a domain: gw0 keeps the
    session's, the others are spread over 1..100 (37 is prime to 100)."""
    domains = [ros_env.worker_domain_id(session, f'gw{k}') for k in range(8)]
    assert domains[0] == session
    assert len(set(domains)) == len(domains)
    assert all(d in ros_env.SAFE_DOMAIN_IDS for d in domains)


def test_a_worker_gets_its_domain_and_the_rest_of_the_set_up():
    env = ros_env.apply_for_worker('gw1', {'ROS_DOMAIN_ID': '10'})
    assert env['ROS_DOMAIN_ID'] == str(1 + (10 - 1 + 37) % 100) == '47'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert ros_env.apply_for_worker(None, {'ROS_DOMAIN_ID': '10'})['ROS_DOMAIN_ID'] == '10'


@pytest.mark.parametrize('session', [0, 1, 37, 50, 64, 100, 101])
def test_the_lanes_and_their_workers_never_meet(session):
    """scripts/test runs three lanes of pytest (the stack tests in one process, the pure and
    the realtime tests with two and three workers): every process its own domain, all safe,
    for up to three workers in every lane."""
    domains = [ros_env.worker_domain_id(ros_env.lane_domain_id(session, lane), f'gw{k}')
               for lane in range(3) for k in range(3)]
    assert len(set(domains)) == len(domains) and all(d in ros_env.SAFE_DOMAIN_IDS
                                                     for d in domains)
    assert ros_env.lane_domain_id(session, 0) == session


def test_the_shell_form_takes_a_lane():
    env = {k: v for k, v in os.environ.items() if not k.startswith('ROS_')}
    env['ROS_DOMAIN_ID'] = '20'
    out = subprocess.run([sys.executable, str(SCRIPT), '--lane', '1'], env=env,
                         capture_output=True, text=True, check=True).stdout
    assert 'export ROS_DOMAIN_ID=45' in out
    bad = subprocess.run([sys.executable, str(SCRIPT), '--lane'], env=env,
                         capture_output=True, text=True)
    assert bad.returncode == 2 and 'usage' in bad.stderr
