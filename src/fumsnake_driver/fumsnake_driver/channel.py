"""What the driver knows about each servo (:class:`ServoChannel`, one per joint, kept by the
:class:`~fumsnake_driver.controller.Controller`) and what it gives out of a cycle
(:class:`JointSample`, :func:`jam_report`). Pure."""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from fumsnake_description.robot_config import ServoSpec
from fumsnake_driver import rx64
from fumsnake_driver.health import JamReport
from fumsnake_driver.jam import JamDetector


@dataclass
class ServoChannel:
    """What the driver knows about one servo."""

    spec: ServoSpec
    mapping: rx64.JointMapping
    position_reg: int | None = None
    speed_reg: int = 0
    load_reg: int = 0
    torque_limit_reg: int = 0
    voltage_v: float = math.nan
    temperature_c: float = math.nan
    error: int = 0
    last_ok_s: float | None = None
    #: state reads in a row without a reply (health.SILENT_HOLD_READS)
    unanswered: int = 0
    comm_errors: dict = field(default_factory=lambda: {'no_reply': 0, 'corrupt': 0,
                                                       'rejected': 0})
    alarm: bool = False
    alarm_clear_since_s: float | None = None
    alarms: int = 0
    recoveries: int = 0
    resuming: bool = True
    resume_gap_rad: float = 0.0   # gait - goal at the last ramp write (0: none yet)
    goal_rad: float | None = None
    goal_reg: int | None = None
    #: The guard's state: the goal's speed (rad/s) and the start of the cycle whose SYNC_WRITE
    #: sent it (monotonic s; None: the goal was set outside the cycle's SYNC_WRITE, by a
    #: start-up, torque-on or recovery WRITE, and the next SYNC_WRITE repeats it).
    goal_velocity_rad_s: float = 0.0
    goal_s: float | None = None
    #: the jam detector (fumsnake_driver.jam) and the servo's own compliance slopes (registers
    #: 28/29, read at start-up: what a probe's stiffening is undone to)
    jam: JamDetector = field(default_factory=JamDetector)
    own_slopes: tuple[int, int] = (32, 32)
    #: the slopes last written by the jam detector's actions (None: the servo's own)
    stiff: bool = False
    #: the jam is on /diagnostics (from the first verdict until it clears)
    reported_jam: bool = False
    #: a compliance write that failed is tried again from this time (monotonic s)
    slope_retry_s: float = 0.0
    last_error_text: str = ''
    #: (position rad, velocity rad/s, effort N·m) of the last state read; NaN before the first.
    joint_state: tuple[float, float, float] = (math.nan, math.nan, math.nan)

    @property
    def position_rad(self) -> float:
        """Joint position of the last state read, rad (NaN before the first)."""
        return self.joint_state[0]

    @property
    def held_register(self) -> int:
        """The position last read, within the joint's register limits: the goal that holds
        the servo where it is (torque on, a jam relaxed or retried, a recovery)."""
        lo, hi = self.mapping.register_limits
        return min(max(self.position_reg, lo), hi)

    @property
    def load_fraction(self) -> float:
        """|Present Load| as a fraction of the servo's Torque Limit (0 while it is 0)."""
        if not self.torque_limit_reg:
            return 0.0
        return abs(rx64.decode_directional(self.load_reg)) / self.torque_limit_reg


def jam_report(detector: JamDetector) -> JamReport:
    """The jam detector's state and last evidence, for health."""
    ev = detector.evidence
    nan = math.nan
    return JamReport(state=detector.state.value, jams=detector.jams, probes=detector.probes,
                     retries=detector.retries,
                     goal_travel_rad=ev.goal_travel_rad if ev else nan,
                     shaft_travel_rad=ev.shaft_travel_rad if ev else nan,
                     load_fraction=ev.load_fraction if ev else nan,
                     still_s=ev.still_s if ev else nan, probed=bool(ev and ev.probed),
                     evidence=ev.text() if ev else '')


@dataclass(frozen=True)
class JointSample:
    """Measured joint state in config order; NaN for a servo never read."""

    stamp_s: float
    names: tuple[str, ...]
    positions: tuple[float, ...]
    velocities: tuple[float, ...]
    efforts: tuple[float, ...]
