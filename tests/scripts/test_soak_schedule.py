"""The soak's fault schedule (scripts/lib/soak_schedule.py): seeded, every kind, lanes that
overlap each other but never themselves."""

import itertools
import math

import pytest
import soak_schedule as ss

SERVOS = {i: f'joint{(i + 1) // 2}_{"hv"[(i + 1) % 2]}' for i in range(1, 9)}
LINKS = [f'link{i}' for i in range(1, 6)]


def schedule(seed=1, duration_s=600.0, **kw):
    return ss.make_schedule(seed, duration_s, servos=SERVOS, links=LINKS, **kw)


def test_the_same_seed_gives_the_same_schedule_and_another_one_another():
    assert schedule(7) == schedule(7)
    assert schedule(7).faults != schedule(8).faults


def test_ten_minutes_throw_every_kind_several_times():
    s = schedule(1)
    counts = {name: sum(f.name == name for f in s.faults) for name in s.kinds()}
    assert set(counts) == {k.name for k in ss.KINDS} | {f'SIGKILL {s.killed}'}
    assert min(counts.values()) >= 3, counts


@pytest.mark.parametrize('seed', range(5))
def test_a_lane_never_overlaps_itself_and_lanes_overlap_each_other(seed):
    s = schedule(seed, 120.0)
    for lane, faults in itertools.groupby(sorted(s.faults, key=lambda f: (f.kind.lane,
                                                                           f.start_s)),
                                          key=lambda f: f.kind.lane):
        faults = list(faults)
        for a, b in zip(faults, faults[1:], strict=False):
            assert b.start_s - a.end_s >= 4.0, (lane, a, b)
    overlapping = sum(1 for a, b in itertools.combinations(s.faults, 2)
                      if a.kind.lane != b.kind.lane and a.start_s < b.end_s
                      and b.start_s < a.end_s)
    assert overlapping >= 5


@pytest.mark.parametrize('seed', range(5))
def test_faults_start_after_the_settling_and_end_before_the_tail(seed):
    s = schedule(seed, 60.0, settle_s=4.0, tail_s=8.0)
    assert all(4.0 <= f.start_s <= f.end_s <= 52.0 for f in s.faults)
    assert [f.index for f in s.faults] == list(range(len(s.faults)))
    assert s.faults == tuple(sorted(s.faults, key=lambda f: f.start_s))


def test_per_servo_and_per_link_faults_are_filled_in():
    s = schedule(3)
    absent = next(f for f in s.faults if f.name == 'absent servo')
    assert absent.inject == {'absent_ids': [absent.servo_id]}
    assert absent.clear == {'absent_ids': []}
    assert absent.statuses == (f'driver_node: servo {absent.servo_id} '
                               f'({SERVOS[absent.servo_id]})',)
    silent = next(f for f in s.faults if f.name == 'silent board')
    assert silent.inject == {'silent_links': [silent.link]}
    assert silent.statuses == (f'link_sensors_node: {silent.link} board',)
    assert silent.probe == f'/fumsnake/{silent.link}/cell_forces'


def test_the_killed_node_is_chosen_by_the_seed_or_given():
    assert schedule(1).killed in ss.KILLABLE
    s = schedule(1, killed='driver_node')
    kills = [f for f in s.faults if f.kind.action == 'kill']
    assert kills and all(f.kind.node == 'driver_node' and f.kind.lane == 'servo'
                         for f in kills)
    with pytest.raises(ValueError, match='cannot kill'):
        schedule(1, killed='plant')


def test_too_short_a_run_is_an_error():
    with pytest.raises(ValueError, match='no time for faults'):
        schedule(1, 10.0, settle_s=4.0, tail_s=8.0)


def test_the_rogue_commands():
    names = ['a', 'b', 'c']
    joints, q = ss.rogue_command('nan', names, limit_rad=0.5, step=0)
    assert joints == names and all(math.isnan(v) for v in q)
    assert ss.rogue_command('out_of_range', names, limit_rad=0.5, step=0)[1] == [1.0] * 3
    assert ss.rogue_command('out_of_range', names, limit_rad=0.5, step=1)[1] == [-1.0] * 3
    assert ss.rogue_command('wrong_length', names, limit_rad=0.5, step=0) == (['a', 'b'],
                                                                            [0.0, 0.0])
    with pytest.raises(ValueError, match='unknown rogue payload'):
        ss.rogue_command('poetry', names, limit_rad=0.5, step=0)
