"""mock.ground_truth: the goal-write file written, read back, tallied and summarised."""

import json
import math
from types import SimpleNamespace

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.mock.ground_truth import (
    GoalFile,
    GoalTally,
    GoalWrite,
    read_goal_writes,
    summary_text,
    tally_of,
)

CONFIG = load_robot_config('fumsnake5.yaml')
UNIT_DEG = 300.0 / 1023.0  # the RX-64's position register (e-Manual), written out here
#: servo 2 mounted the other way round and 10 deg off its centre at joint zero
ROBOT = SimpleNamespace(joint_limit_rad=math.radians(30.0), servos=[
    SimpleNamespace(id=1, joint='joint1_h', sign=1, zero_offset_rad=0.0),
    SimpleNamespace(id=2, joint='joint1_v', sign=-1, zero_offset_rad=math.radians(10.0))])


def test_the_file_format_is_one_json_object_a_line(tmp_path):
    path = tmp_path / 'goals.jsonl'
    truth = GoalFile(path)
    truth.write([GoalWrite(1.23456789, 3, 530, True), GoalWrite(2.0, 4, 900, False)])
    truth.close()
    assert truth.closed
    lines = path.read_text().splitlines()
    assert [json.loads(line) for line in lines] == [
        {'t_s': 1.234568, 'id': 3, 'value': 530, 'accepted': True},
        {'t_s': 2.0, 'id': 4, 'value': 900, 'accepted': False}]
    assert read_goal_writes(path) == [GoalWrite(1.234568, 3, 530, True),
                                      GoalWrite(2.0, 4, 900, False)]


def test_a_cut_last_line_and_a_missing_file_are_no_writes(tmp_path):
    path = tmp_path / 'goals.jsonl'
    GoalFile(path).write([GoalWrite(0.5, 1, 512, True)])
    with path.open('a') as f:
        f.write('{"t_s": 0.6, "id": 1, "val')  # the mock was killed while writing
    assert read_goal_writes(path) == [GoalWrite(0.5, 1, 512, True)]
    assert read_goal_writes(tmp_path / 'none.jsonl') == []


def test_registers_become_joint_angles_with_each_servos_sign_and_offset():
    # servo 2: servo angle = -joint + 10 deg, so register 512 is joint +10 deg and the register
    # 10 deg + 30 deg above the centre is joint -30 deg
    above = round(512 + 40.0 / UNIT_DEG)
    tally = tally_of([GoalWrite(0.0, 2, 512, True), GoalWrite(0.1, 2, above, True),
                      GoalWrite(0.2, 1, 512 + 10, False)], ROBOT)
    assert tally.writes == 3 and tally.refused == 1
    assert tally.goal_min == {2: 512, 1: 522} and tally.goal_max == {2: above, 1: 522}
    assert tally.max_abs_goal_deg[2] == pytest.approx(abs(10.0 - (above - 512) * UNIT_DEG))
    assert tally.max_abs_goal_deg[1] == pytest.approx(10 * UNIT_DEG)
    assert tally.beyond_limit == 0


def test_goals_beyond_the_limit_are_counted():
    limit = CONFIG.joint_limit_rad
    edge = round(512 + math.degrees(limit) / UNIT_DEG)  # 102.3 units: 614 and 410 are inside
    tally = tally_of([GoalWrite(0.0, 1, edge, True), GoalWrite(0.0, 1, edge + 1, True),
                      GoalWrite(0.0, 1, 1024 - edge, True)], CONFIG)
    assert tally.beyond_limit == 1
    assert tally.largest_abs_goal_deg > math.degrees(limit)


def test_an_id_the_robot_lacks_is_read_from_the_centre():
    tally = GoalTally.of_robot(ROBOT)
    tally.add([GoalWrite(0.0, 9, 512 - 20, True)])
    assert tally.max_abs_goal_deg == {9: pytest.approx(20 * UNIT_DEG)}
    assert 'servo 9 (not in the robot config)' in summary_text(tally, ROBOT)


def test_the_service_summary_and_the_text():
    tally = tally_of([GoalWrite(0.0, 1, 512 + 34, True), GoalWrite(0.0, 2, 512, True)], ROBOT)
    summary = tally.summary()
    assert summary['goal_writes'] == 2 and summary['refused_goals'] == 0
    assert summary['max_abs_goal_deg'] == {1: round(34 * UNIT_DEG, 4), 2: 10.0}
    assert summary['max_abs_goal_deg_all'] == 10.0
    assert summary_text(tally, ROBOT) == (
        'Mock bus ground truth: 2 goal writes; largest |joint goal| 10.00 deg (limit 30)\n'
        f'  servo 1 (joint1_h): {34 * UNIT_DEG:.2f} deg\n'
        '  servo 2 (joint1_v): 10.00 deg\n')
    assert summary_text(GoalTally.of_robot(ROBOT), ROBOT) == (
        'Mock bus ground truth: no goal writes recorded\n')
