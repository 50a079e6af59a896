"""The jam detector (fumsnake_driver.jam): as pure code on synthetic readings, and against the
simulated robot's plant (MuJoCo, offline, in-process: tests/support/jam_plant.py), where a jam is
the plant's own locked joint and a healthy servo is loaded by the floor, a payload and a wall.

"Reported within 1 s of the goal moving away": the verdict within REPORT_BUDGET_S of the first
moment the goal is 4 units (1.2°, beyond the compliance margin, the resolution and a unit of
flicker) from the locked shaft, farther than when it locked, and 3 units (the detector's
resolution of goal travel) from the goal's place at the lock: a step of a unit or two at a
reversal of a small gait is no moving away; the driver publishes a verdict at once (the bus
loop sends its health in the same cycle, the node publishes on a guard condition).
"""

from dataclasses import replace
import math

import pytest

from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.jam import (
    LOAD_AT_LIMIT,
    PROBE_MAX_S,
    RETRY_NUDGE_UNITS,
    RETRY_S,
    STILL_BAND_UNITS,
    Action,
    JamDetector,
    JamSettings,
    State,
    retry_goal,
)
from support.jam_plant import UNIT_RAD, JamRig

ROBOT = load_robot_config('fumsnake5.yaml')
PAYLOAD = replace(ROBOT, links=replace(ROBOT.links, mass_kg=1.5))
JOINTS = range(ROBOT.n_joints)
#: the verdict's share of the 1 s: the rest is the report's way out (a cycle, the pipe, the
#: node's executor)
REPORT_BUDGET_S = 0.95
#: the governor's lowest scale (GovernorSettings.min_scale)
LOWEST_SCALE = 0.2
#: jams thrown at once on one run: every other joint, then the rest
GROUPS = ((0, 2, 4, 6), (1, 3, 5, 7))


def jam_every_joint(amplitude_deg: float, robot=ROBOT) -> JamRig:
    """One run: the gait ramped in, then each group of joints locked for 1.5 s, released."""
    rig = JamRig(robot, amplitude_deg)
    rig.run(3.5)
    for group in GROUPS:
        for joint in group:
            rig.lock(joint)
        rig.run(1.5)
        for joint in group:
            rig.release(joint)
            rig.forget(joint)
        rig.run(0.5)
    return rig


@pytest.fixture(scope='module')
def runs():
    cache = {}

    def get(amplitude_deg: float, robot=ROBOT):
        key = (amplitude_deg, robot.links.mass_kg)
        if key not in cache:
            cache[key] = jam_every_joint(amplitude_deg, robot)
        return cache[key]
    return get


def check_reported(rig: JamRig, joint: int) -> None:
    jam = next(j for j in rig.jams if j.joint == joint)
    verdict = rig.first_verdict(joint, jam.locked_s)
    assert verdict is not None and verdict.t_s <= jam.released_s, \
        f'joint {joint} at {rig.amplitude_deg:g} deg: locked at {jam.locked_s:.2f} s, not found'
    if jam.away_s is not None:   # else: found before its goal moved farther away than it was
        assert verdict.t_s - jam.away_s <= REPORT_BUDGET_S, \
            (f'joint {joint} at {rig.amplitude_deg:g} deg: goal away at {jam.away_s:.2f} s, '
             f'found at {verdict.t_s:.2f} s')
    ev = verdict.evidence
    assert ev.shaft_travel_rad <= STILL_BAND_UNITS * UNIT_RAD + 1e-9
    assert ev.goal_travel_rad > ev.shaft_travel_rad
    assert ev.load_fraction >= LOAD_AT_LIMIT
    assert not rig.false_verdicts(), [(v.t_s, v.joint, v.evidence.text())
                                      for v in rig.false_verdicts()]


@pytest.mark.parametrize('amplitude_deg', [2.0, 5.0, 15.0, 30.0])
@pytest.mark.parametrize('joint', JOINTS)
def test_a_jam_is_found_within_1_s_of_the_goal_moving_away(runs, joint, amplitude_deg):
    check_reported(runs(amplitude_deg), joint)


@pytest.mark.parametrize('request_deg', [15.0, 25.0, 30.0])
@pytest.mark.parametrize('joint', JOINTS)
def test_a_jam_is_found_at_the_governors_lowest_scale(runs, joint, request_deg):
    """The gait the governor runs at its lowest scale: 3°, 5° (the default preset's 25°) and 6°
    (the governor scenario's 30°). A request of 5° or less swings 1° or less there: within the
    servo's own dead band (margin 1 unit) and resolution, where a shaft never has to move."""
    check_reported(runs(LOWEST_SCALE * request_deg), joint)


def test_a_loaded_robot_at_the_wall_walks_without_a_verdict():
    """1.5 kg per link, the default scene (the wall and the crate), the default gait: the
    servos carry the payload, push the wall and stick at their reversals, and none is found
    jammed; a servo stuck long at a reversal may be probed, never judged."""
    from fumsnake_sim.scene_file import load_world
    from support.workspace import REPO
    rig = JamRig(PAYLOAD, 25.0, world=load_world(REPO / 'config' / 'sim_scene.yaml'))
    rig.run(15.0)
    assert not [v for v in rig.verdicts if v.action is Action.RELAX]


def test_small_gaits_on_a_payload_robot_are_probed_not_judged():
    """2° and 5° with 1.5 kg per link: on the plant's floor the shafts stick (the compliance
    torque does not break the links' friction), the detector probes them, and they follow."""
    for amplitude in (2.0, 5.0):
        rig = JamRig(PAYLOAD, amplitude)
        rig.run(8.0)
        assert not [v for v in rig.verdicts if v.action is Action.RELAX]
        assert sum(d.probes for d in rig.detectors) > 0


def test_a_standstill_raises_nothing_even_with_a_jam():
    """The gait stopped (every goal still): a locked joint with its goal at the shaft pushes
    nothing and is not reported, nor is any loaded servo."""
    rig = JamRig(PAYLOAD, 25.0)
    rig.run(5.0)
    rig.gait.stop(rig.t_s)
    rig.run(3.0)
    rig.lock(3)
    rig.run(3.0)
    assert not rig.verdicts


def test_a_released_servo_is_cleared_at_its_next_retry_and_a_held_one_confirmed(runs):
    rig = JamRig(ROBOT, 15.0)
    rig.run(3.5)
    rig.lock(3)
    rig.run(1.5)
    found = rig.first_verdict(3, 0.0)
    assert found is not None and rig.detectors[3].jammed
    rig.run(RETRY_S + PROBE_MAX_S)   # one retry while still locked: confirmed, still one jam
    assert rig.detectors[3].jammed and rig.detectors[3].jams == 1
    assert rig.detectors[3].retries >= 1
    rig.release(3)
    rig.run(RETRY_S + PROBE_MAX_S + 0.1)
    cleared = rig.first_verdict(3, rig.jams[0].released_s, Action.CLEAR)
    assert cleared is not None and rig.detectors[3].state is State.FOLLOWING
    assert cleared.t_s - rig.jams[0].released_s <= RETRY_S + PROBE_MAX_S
    assert rig.held_goal[3] is None


# -- pure: synthetic readings -------------------------------------------------------------------
def feed(det, readings, t0=0.0, dt=0.01):
    """Readings (goal, position, load) every ``dt``; the actions that were not NONE."""
    out = []
    for k, (goal, position, load) in enumerate(readings):
        action = det.update(t0 + k * dt, goal=goal, position=position, load_fraction=load)
        if action is not Action.NONE:
            out.append((round(t0 + k * dt, 2), action))
    return out


def test_a_loaded_servo_that_moves_with_its_goal_is_never_suspect():
    """A payload offsets the shaft 20 units from its goal, the goal swings 100 units: the
    shaft moves with it, the offset is no evidence."""
    det = JamDetector()
    readings = [(round(50 * math.sin(k / 30)), round(50 * math.sin(k / 30)) - 20, 0.6)
                for k in range(600)]
    assert feed(det, readings) == [] and det.state is State.FOLLOWING


def test_held_at_the_limit_after_the_goal_travelled_is_a_jam_with_its_evidence():
    det = JamDetector(JamSettings(hold_s=0.15))
    # the goal runs away from a still shaft at 100 units/s; the load follows the compliance
    # curve (margin 1, slope 32) up to the limit
    readings = [(k, 0, min(1.0, max(0.0, (k - 1) / 32))) for k in range(100)]
    actions = feed(det, readings)
    assert actions[-1][1] is Action.RELAX and det.jammed and det.jams == 1
    t_limit = 0.01 * math.ceil(1 + 32 * LOAD_AT_LIMIT)   # the load reads "at the limit"
    assert actions[-1][0] == pytest.approx(t_limit + 0.15, abs=0.015)
    ev = det.evidence
    assert ev.shaft_travel_rad == 0.0 and ev.load_fraction >= 1.0
    goal_at_verdict = round(actions[-1][0] / 0.01)   # the goal moves a unit per reading
    assert ev.goal_travel_rad == pytest.approx(goal_at_verdict * UNIT_RAD)
    assert 'goal travelled' in ev.text() and '% of the torque limit' in ev.text()


def test_the_held_load_case_needs_no_goal_travel():
    """At a standstill: a goal 40 units from a still shaft (beyond margin + slope + 2 = 35),
    the load at the limit: jammed; at 30 units, held at the limit, not (a payload can do that
    within the band)."""
    det = JamDetector()
    assert feed(det, [(40, 0, 1.0)] * 30)[-1][1] is Action.RELAX
    det = JamDetector()
    assert feed(det, [(30, 0, 1.0)] * 100) == []


def test_a_suspect_in_a_small_gait_is_probed_and_cleared_when_its_shaft_moves():
    det = JamDetector()
    # a 2-degree gait (swing 14 units): the goal moves 5 units from a still shaft, load low
    still = [(min(k // 4, 5), 0, 0.1) for k in range(40)]
    actions = feed(det, still)
    assert actions == [(0.2, Action.STIFFEN)] and det.state is State.PROBING
    # stiff, the shaft follows: cleared at once, slopes back
    moved = [(5, 4, 0.4)]
    assert feed(det, moved, t0=0.4) == [(0.4, Action.RESTORE)]
    assert det.state is State.FOLLOWING and det.jams == 0 and det.probes == 1


def test_a_probed_servo_held_at_the_limit_is_jammed_and_retried():
    det = JamDetector()
    feed(det, [(min(k // 4, 5), 0, 0.1) for k in range(21)])
    assert det.state is State.PROBING
    # stiff: the load at the limit, the shaft does not move
    actions = feed(det, [(5, 0, 1.0)] * 20, t0=0.21)
    relaxed_s, action = actions[-1]
    assert action is Action.RELAX and det.evidence.probed
    # relaxed (goal at the shaft) until the retry
    actions = feed(det, [(0, 0, 0.0)] * round(RETRY_S / 0.01 + 10), t0=0.5)
    assert actions == [(round(relaxed_s + RETRY_S, 2), Action.RETRY)]
    assert det.state is State.RETRYING and det.jammed


def test_a_probes_time_at_the_limit_adds_up_only_while_the_shaft_is_still():
    """0.1 s at the limit, a pause (the goal turning back across the shaft), 0.06 s more: a
    jam (0.15 s). The same with the shaft leaving the still band in the pause: it moved, the
    count starts again, no verdict (pushed back, away from the goal's side: not followed
    either, the probe goes on)."""
    det = JamDetector()
    feed(det, [(min(k // 4, 5), 0, 0.1) for k in range(21)])
    assert det.state is State.PROBING
    readings = [(5, 0, 1.0)] * 10 + [(0, 0, 0.2)] * 5 + [(-5, 0, 1.0)] * 6
    assert feed(det, readings, t0=0.21)[-1][1] is Action.RELAX
    det = JamDetector()
    feed(det, [(min(k // 4, 5), 0, 0.1) for k in range(21)])
    readings = [(5, 0, 1.0)] * 10 + [(0, -3, 0.2)] * 5 + [(-5, -3, 1.0)] * 6
    assert Action.RELAX not in [a for _, a in feed(det, readings, t0=0.21)]


def test_a_large_gait_is_not_probed_before_its_stick_is_long():
    """A 100-unit swing (a walking gait): a shaft standing 0.3 s at a reversal with its goal
    moving on is a healthy stick; it is probed only after SUSPECT_LARGE_S (0.5 s)."""
    det = JamDetector()
    swing = [(round(50 * math.sin(k / 30)), round(50 * math.sin(k / 30)), 0.3)
             for k in range(300)]
    feed(det, swing)
    assert det.swing_units() >= 70
    stick = [(g, 40, 0.3) for g in range(40, 30, -1) for _ in range(3)]   # 0.3 s still
    assert feed(det, stick, t0=3.0) == []
    longer = [(30, 40, 0.3)] * 25
    assert [a for _, a in feed(det, longer, t0=3.3)] == [Action.STIFFEN]


def test_settings_validate():
    with pytest.raises(ValueError, match='hold_s'):
        JamSettings(hold_s=0.0)
    with pytest.raises(ValueError, match='compliance'):
        JamSettings(slope_units=0)
    assert JamSettings().held_error == 35.0
    assert JamSettings(held_error_units=50).held_error == 50


def test_a_retry_takes_the_goal_at_least_the_nudge_from_the_shaft():
    nudge = RETRY_NUDGE_UNITS * UNIT_RAD
    limit = math.radians(30.0)
    kw = {'limit_rad': limit, 'unit_rad': UNIT_RAD}
    assert retry_goal(0.1, 0.3, **kw) == 0.3                      # the command is far enough
    assert retry_goal(0.1, 0.1, **kw) == pytest.approx(0.1 + nudge)   # none: nudged
    assert retry_goal(0.1, 0.09, **kw) == pytest.approx(0.1 - nudge)  # towards the command
    assert retry_goal(limit - 0.001, limit, **kw) == pytest.approx(limit - 0.001 - nudge)
