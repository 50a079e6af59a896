"""The jam detector: is a servo's shaft following its goal? (pure: no I/O, no rclpy).

The RX-64 has no following error in firmware (ros2_control's trajectory controller checks path
tolerances, Dynamixel X servos raise a Following Error; the RX-64 does neither), so the driver
judges every servo from what it reads each cycle: Goal Position (what it sent), Present
Position, Present Load and Torque Limit. The judgement compares how far the **goal travelled**
with how far the **shaft travelled**, not the size of the error: a payload or a wall offsets a
servo's shaft from its goal by up to its whole compliance band, but a loaded servo still moves
with its goal.

Why the load decides, and when the driver asks the servo to push (docs/driver.md, "Jams"):

- A shaft that stood still while its goal moved away is *suspect*, never jammed by that alone.
  On the simulated robot's floor a healthy servo's shaft stands still at every reversal of the
  gait while its goal swings through the friction band of its links (up to 28 position units,
  8°, on a robot with a payload), and in a gait of 2° it never moves at all (the compliance
  torque at 7 units, a fifth of the torque limit, does not break the links' floor friction): the
  registers of such a servo are those of a jammed one.
- What a load cannot do is hold a shaft still against the servo's whole torque limit for long:
  a shaft that stays still (within :data:`STILL_BAND_UNITS`) while the servo's Present Load sits
  at its Torque Limit (:data:`LOAD_AT_LIMIT`) for ``hold_s``, after its goal travelled away from
  it, is jammed; so is one held at the limit against a goal beyond the compliance band (the
  held-load case, e.g. at a standstill).
- A large gait brings a jammed servo's goal beyond the compliance band (margin + slope, 33
  units, 9.7°) within a fraction of a gait period, so the servo reaches its limit by itself. A
  small one (the goal's swing under :data:`PROBE_SWING_UNITS`, e.g. 2° to 10°, or the governor's
  lowest scale) may never: there a suspect servo is **probed**: its compliance slope is set to
  the RX-64's stiffest step (:data:`PROBE_SLOPE_UNITS`) for at most :data:`PROBE_MAX_S`, so the
  goal error it has already asks for the full torque limit. A free servo follows (its shaft
  moves: cleared at once, slope back); a jammed one holds its load at the limit without moving.

Once jammed, the servo is relaxed (its goal := its shaft, so it stops pushing into the jam) and
every :data:`RETRY_S` it is asked to follow again, stiff: its shaft moving with the goal clears
the jam; its load at the limit with a still shaft confirms it.

While one servo is jammed the driver holds every other one (:func:`hold_target`): where its goal
comes to rest, unless it holds its load at the limit there (a payload it cannot lift, a link
against a wall): such a servo yields to its shaft instead, so it neither heats against a goal it
cannot reach nor looks jammed itself (the held-load case) because another servo is.

Units: position registers (0.29°), loads as a fraction of the servo's Torque Limit, seconds.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import enum
import math

from fumsnake_driver import rx64

#: A shaft whose position readings stay within this many units is standing still: one unit of
#: resolution (0.29°) plus one of quantisation flicker or gear backlash.
STILL_BAND_UNITS = 2
#: The goal moved while the shaft stood still when it travelled more than the still band.
GOAL_TRAVEL_UNITS = 3
#: Present Load at or above this fraction of the Torque Limit is "at the limit": a stalled RX-64
#: reads about 1023 of 1023 (UM110), less the back-EMF term of a shaft that creeps.
LOAD_AT_LIMIT = 0.9
#: A shaft the driver lets move at its slowest Moving Speed (``min_speed_rad_s``, 0.3 rad/s)
#: crosses the still band in 34 ms; still at the torque limit for ``hold_s`` (default 0.15 s,
#: four times that) it is not following.
DEFAULT_HOLD_S = 0.15
#: Suspect: still for this long after its goal travelled away (a shaft following at the
#: slowest Moving Speed would have left the still band six times over).
SUSPECT_S = 0.2
#: ... and in a large gait (a swing of at least :data:`PROBE_SWING_UNITS`), where a healthy
#: servo's shaft sticks at every reversal, for this long: longer than the sticks of a loaded
#: servo at the reversals of a large gait (at most 0.45 s on the plant: 1.5 kg per link, 30°,
#: the wall scene), so a walking robot's healthy servos are not probed.
SUSPECT_LARGE_S = 0.5
#: Below this swing of the goal (peak to peak over :data:`SWING_WINDOW_S`) a jammed servo's goal
#: may never leave the compliance band (two bands, 2 x 35 units, 20°): suspects are probed
#: after :data:`SUSPECT_S`; above it after :data:`SUSPECT_LARGE_S`.
PROBE_SWING_UNITS = 70
SWING_WINDOW_S = 4.0
#: The probe's compliance slope (registers 28/29; the RX-64's stiffest of its seven steps): an
#: error of 3 units asks for the whole torque limit.
PROBE_SLOPE_UNITS = 2
#: A probe needs the goal at least this far from the shaft to push at the limit.
PROBE_ERROR_UNITS = 3
#: A probe (and a retry) ends after this long without a verdict (the goal stayed near the
#: shaft). Stiff, a servo whose goal is near its shaft pushes little; the overload alarm needs
#: the load at the limit for ~0.5 s without a break (the mock's ``overload_trip_s``), and the
#: verdict comes after ``hold_s`` (0.2 s) of it.
PROBE_MAX_S = 1.0
#: A jammed servo is asked to follow again this often.
RETRY_S = 2.0
#: A retry takes the goal at least this far from the shaft (towards the command): a command
#: near the shaft, or none (the servos hold for a rogue publisher), would prove nothing, and a
#: freed shaft must move to be cleared. 5 units (1.5°) is beyond the still band and, stiff,
#: asks for the whole torque limit.
RETRY_NUDGE_UNITS = 5


def retry_goal(shaft_rad: float, target_rad: float, *, limit_rad: float,
               unit_rad: float) -> float:
    """A retried jam's goal target (rad): the command's ``target_rad``, but at least
    :data:`RETRY_NUDGE_UNITS` from the shaft, towards the target (inward at the joint limit)."""
    nudge = RETRY_NUDGE_UNITS * unit_rad
    if abs(target_rad - shaft_rad) >= nudge:
        return target_rad
    side = 1.0 if target_rad >= shaft_rad else -1.0
    if abs(shaft_rad + side * nudge) > limit_rad:
        side = -side
    return shaft_rad + side * nudge


def hold_target(stop_rad: float, shaft_rad: float, load_fraction: float) -> float:
    """Where a servo held while another is jammed is sent (rad): ``stop_rad``, where its goal
    comes to rest; its shaft ``shaft_rad`` while its load is at the limit (``load_fraction``
    >= :data:`LOAD_AT_LIMIT`). A held goal does not travel, so a servo that cannot reach it
    sits at its torque limit with a still shaft and a goal error, which is the held-load case
    of a jam (a payload-stalled vertical joint, seen in the soak: one jam hold made others);
    yielding, the shaft sinks to where the servo can hold its load below the limit and the goal
    stays there."""
    return shaft_rad if load_fraction >= LOAD_AT_LIMIT else stop_rad


class State(enum.Enum):
    FOLLOWING = 'following'
    PROBING = 'probing'
    JAMMED = 'jammed'
    RETRYING = 'retrying'


class Action(enum.Enum):
    """What the detector asks its driver to do after an update."""

    NONE = 'none'
    #: set the servo's compliance slopes to :data:`PROBE_SLOPE_UNITS`
    STIFFEN = 'stiffen'
    #: set the servo's compliance slopes back to its own
    RESTORE = 'restore'
    #: jammed: slopes back, goal := the shaft's position, hold it there
    RELAX = 'relax'
    #: let the servo follow its command again, stiff (slopes := probe slope)
    RETRY = 'retry'
    #: the jam is over: slopes back, follow the command (from the shaft, with the resume ramp)
    CLEAR = 'clear'


@dataclass(frozen=True)
class Evidence:
    """Why a servo was found jammed (or cleared): what its goal and shaft did."""

    #: how far the goal travelled while the shaft stood still, rad
    goal_travel_rad: float
    #: how far the shaft moved meanwhile, rad
    shaft_travel_rad: float
    #: Present Load as a fraction of the Torque Limit when it was judged
    load_fraction: float
    #: how long the shaft has stood still, s
    still_s: float
    #: the goal's distance from the shaft, rad
    error_rad: float
    #: the servo was probed (its compliance made stiff) for the verdict
    probed: bool

    def text(self) -> str:
        probe = ', probed stiff' if self.probed else ''
        return (f'goal travelled {math.degrees(self.goal_travel_rad):.1f} deg, shaft '
                f'{math.degrees(self.shaft_travel_rad):.1f} deg in {self.still_s:.2f} s, load '
                f'{100 * self.load_fraction:.0f} % of the torque limit{probe}')


@dataclass(frozen=True)
class JamSettings:
    """Thresholds of one servo: from its compliance registers and the driver's settings."""

    #: Compliance Margin (registers 26/27, the larger), position units
    margin_units: int = 1
    #: Compliance Slope (registers 28/29, the larger), position units
    slope_units: int = 32
    #: the still time at the torque limit that makes a jam, s
    hold_s: float = DEFAULT_HOLD_S
    #: the goal error beyond which a servo held at the limit is jammed without goal travel;
    #: 0 = the compliance band (margin + slope) plus the still band
    held_error_units: float = 0.0
    #: rad per position unit
    unit_rad: float = rx64.POSITION_UNIT_RAD

    def __post_init__(self):
        if not (math.isfinite(self.hold_s) and self.hold_s > 0):
            raise ValueError(f'hold_s must be > 0, got {self.hold_s}')
        if self.margin_units < 0 or self.slope_units < 1:
            raise ValueError(f'compliance margin {self.margin_units} / slope '
                             f'{self.slope_units} out of range')
        if not (math.isfinite(self.held_error_units) and self.held_error_units >= 0):
            raise ValueError(f'held_error_units must be >= 0, got {self.held_error_units}')

    @property
    def held_error(self) -> float:
        """The held-load case's goal error, position units."""
        return self.held_error_units or float(self.margin_units + self.slope_units
                                              + STILL_BAND_UNITS)


class JamDetector:
    """One servo's jam state, fed one reading per cycle (:meth:`update`)."""

    def __init__(self, settings: JamSettings = JamSettings()):
        self.settings = settings
        self.state = State.FOLLOWING
        self.evidence: Evidence | None = None
        self.jams = 0
        self.probes = 0
        self.retries = 0
        self._probe_from = 0          # the shaft where a probe began
        # the goal's running max and min over SWING_WINDOW_S (monotonic queues: O(1) a cycle)
        self._swing_max: deque[tuple[float, int]] = deque()
        self._swing_min: deque[tuple[float, int]] = deque()
        self._reset_still(None, None, None)
        self._since_s = 0.0           # when the present state began
        self._at_limit_since_s: float | None = None
        self._last_t_s: float | None = None

    # -- the still interval ---------------------------------------------------------------------
    def _reset_still(self, t_s, position, goal) -> None:
        self._still_since_s = t_s
        self._lo = self._hi = position
        self._goal_lo = self._goal_hi = goal
        self._at_limit_since_s = None
        self._probe_limit_s = 0.0     # a probe's time at the limit counts while the shaft is still

    @property
    def jammed(self) -> bool:
        """The servo is held as jammed (relaxed, or being retried)."""
        return self.state in (State.JAMMED, State.RETRYING)

    def alarmed(self, t_s: float) -> Action:
        """The servo's alarm shut it down (torque off) while it is held as jammed: its shaft is
        no freer for that (the alarm is the jam's own doing, an overload from pushing it before
        the verdict), so it stays jammed and is retried :data:`RETRY_S` after it recovers.
        A retry the alarm cut short is relaxed again (``Action.RELAX``: slopes back)."""
        was = self.state
        self.state, self._since_s = State.JAMMED, t_s
        self._reset_still(None, None, None)
        return Action.RELAX if was is State.RETRYING else Action.NONE

    def reset(self) -> None:
        """Forget everything but the counts (torque off, an alarm, a reconnection): the servo
        is judged afresh."""
        self.state = State.FOLLOWING
        self.evidence = None
        self._reset_still(None, None, None)

    def swing_units(self) -> int:
        """The goal's peak-to-peak over the last :data:`SWING_WINDOW_S`."""
        if not self._swing_max:
            return 0
        return self._swing_max[0][1] - self._swing_min[0][1]

    def _track_swing(self, t_s: float, goal: int) -> None:
        high, low = self._swing_max, self._swing_min
        while high and high[-1][1] <= goal:
            high.pop()
        high.append((t_s, goal))
        while low and low[-1][1] >= goal:
            low.pop()
        low.append((t_s, goal))
        oldest = t_s - SWING_WINDOW_S
        while high[0][0] < oldest:
            high.popleft()
        while low[0][0] < oldest:
            low.popleft()

    def _evidence(self, t_s: float, goal: int, position: int, load: float) -> Evidence:
        u = self.settings.unit_rad
        return Evidence(goal_travel_rad=(self._goal_hi - self._goal_lo) * u,
                        shaft_travel_rad=(self._hi - self._lo) * u, load_fraction=load,
                        still_s=t_s - self._still_since_s, error_rad=abs(goal - position) * u,
                        probed=self.state in (State.PROBING, State.RETRYING))

    # -- one reading -----------------------------------------------------------------------------
    def update(self, t_s: float, *, goal: int, position: int, load_fraction: float) -> Action:
        """Judge one reading: ``goal`` (Goal Position sent), ``position`` (Present Position),
        ``load_fraction`` (|Present Load| / Torque Limit; >= 1 at the limit). Returns what the
        driver is to do now."""
        self._track_swing(t_s, goal)
        dt = 0.0 if self._last_t_s is None else max(0.0, t_s - self._last_t_s)
        self._last_t_s = t_s
        if self._still_since_s is None:
            self._reset_still(t_s, position, goal)
        lo, hi = min(self._lo, position), max(self._hi, position)
        moved = hi - lo > STILL_BAND_UNITS
        if moved:
            self._reset_still(t_s, position, goal)
        else:
            self._lo, self._hi = lo, hi
            self._goal_lo, self._goal_hi = min(self._goal_lo, goal), max(self._goal_hi, goal)
        at_limit = load_fraction >= LOAD_AT_LIMIT
        if not at_limit:
            self._at_limit_since_s = None
        elif self._at_limit_since_s is None:
            self._at_limit_since_s = t_s
        held = (at_limit and t_s - self._at_limit_since_s >= self.settings.hold_s)
        travelled = self._goal_hi - self._goal_lo >= GOAL_TRAVEL_UNITS
        error = abs(goal - position)
        state = self.state
        if state is State.FOLLOWING:
            if held and (travelled or error >= self.settings.held_error):
                return self._jam(t_s, goal, position, load_fraction)
            if (not moved and travelled and not at_limit and error >= PROBE_ERROR_UNITS
                    and t_s - self._still_since_s >= (
                        SUSPECT_S if self.swing_units() < PROBE_SWING_UNITS
                        else SUSPECT_LARGE_S)):
                self.state, self._since_s = State.PROBING, t_s
                self.probes += 1
                self._probe_limit_s = 0.0
                self._probe_from = position
                return Action.STIFFEN
            return Action.NONE
        if state is State.PROBING:
            # the probe's time at the limit adds up while the shaft stays still: where the goal
            # turns back across a locked shaft the push pauses (30 deg: 0.13 s at the limit,
            # the turn, 0.16 s more), and a free servo pushed at its limit would have moved in
            # either stretch; a shaft that left the still band starts it again (a soak: a
            # probed servo found 'jammed' the moment its shaft moved, its readings a third lost)
            if at_limit:
                self._probe_limit_s += dt
            if held or self._probe_limit_s >= self.settings.hold_s:
                return self._jam(t_s, goal, position, load_fraction)
            # it follows when its shaft goes towards the goal, beyond the still band; a locked
            # shaft the stiff servo pushes gives a unit or so (the plant's locked joint: 1
            # unit, which with the flicker before it left the still band, and a probe that
            # ended there found a jam 1.1 s after the goal moved away). The goal coming back
            # to the shaft is no sign (a reversal of a small gait brings it to a locked shaft:
            # a probe that ended there found a 2 deg jam 1.35 s after the goal moved away)
            side = 1 if goal >= self._probe_from else -1     # the goal's side now
            followed = (position - self._probe_from) * side > STILL_BAND_UNITS
            if followed or t_s - self._since_s >= PROBE_MAX_S:
                # one probe per still interval: the next needs the shaft still again, and the
                # goal travelling away, from now
                self.state = State.FOLLOWING
                self._reset_still(t_s, position, goal)
                return Action.RESTORE
            return Action.NONE
        if state is State.JAMMED:
            if t_s - self._since_s >= RETRY_S:
                self.state, self._since_s = State.RETRYING, t_s
                self.retries += 1
                self._reset_still(t_s, position, goal)
                return Action.RETRY
            return Action.NONE
        # RETRYING: following its command again, stiff
        if held and travelled:
            return self._jam(t_s, goal, position, load_fraction)
        if moved:
            self.state, self._since_s = State.FOLLOWING, t_s
            self.evidence = self._evidence(t_s, goal, position, load_fraction)
            return Action.CLEAR
        if t_s - self._since_s >= PROBE_MAX_S:   # no verdict: relaxed again, retried later
            self.state, self._since_s = State.JAMMED, t_s
            return Action.RELAX
        return Action.NONE

    def _jam(self, t_s: float, goal: int, position: int, load: float) -> Action:
        if self.state is not State.RETRYING:
            self.jams += 1
        self.evidence = self._evidence(t_s, goal, position, load)
        self.state, self._since_s = State.JAMMED, t_s
        return Action.RELAX
