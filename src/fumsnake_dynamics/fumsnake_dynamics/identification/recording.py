"""What a recorded run holds for the identification, and how much each sensor is trusted.

A :class:`Recording` is plain arrays (no bag, no ROS): the commanded joint trajectory (the model
re-runs it), the measured joint efforts, each link's measured contact force (link frame) and,
when present, the tail link's planar pose. :func:`~.bag_input.recording_from_run` builds one
from a bag; the synthetic tests build one from the model itself.

Sensor noise (:class:`SensorNoise`), from which every residual is weighted (``r / sigma``):

- **Joint efforts** (RX-64 Present Load): a 10-bit magnitude of the maximum torque, so one
  count is ``tau_max / 1023`` (4.1 mN m at 14.8 V) and rounding alone is ``count / sqrt(12)``.
  The register is an estimate from the motor's drive, not a torque sensor: it is taken as good
  to ``effort_accuracy_fraction`` of full scale (1 % by default, 10 counts) on top of the
  rounding, which keeps the fit from trusting the last count.
- **Load cells**: each link sums eight cells of ``gain_n_per_count`` (link_sensors.yaml:
  ~0.01 N per count) with ``cell_noise_counts`` of noise each (2 counts, the simulated boards'
  ``noise_counts``), and the bench calibration's gains scatter by their relative standard
  deviation (2-3 % in link_sensors.yaml): ``sigma_N^2 = 8 (g sigma_c)^2 + (s_g N)^2``.
- **Body motion**: the tail's mean planar velocity over ``motion_window_s`` windows, trusted to
  ``motion_sigma_m_s`` (5 mm/s: about a tenth of the gait's body speed, since the model's
  point contacts and the plant's shells are not expected to agree closer than that).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from fumsnake_nodekit.levels import Level

#: Present Load full scale (counts) of the RX-64.
LOAD_FULL_SCALE = 1023
DEFAULT_EFFORT_ACCURACY_FRACTION = 0.01
DEFAULT_CELL_NOISE_COUNTS = 2.0
DEFAULT_CELLS_PER_LINK = 8
DEFAULT_CELL_GAIN_N_PER_COUNT = 0.01
DEFAULT_CELL_GAIN_SCATTER = 0.025
DEFAULT_MOTION_SIGMA_M_S = 0.005
DEFAULT_MOTION_WINDOW_S = 2.0
#: The start of a recording left out of the fit (the body finding its gait), s.
DEFAULT_TRANSIENT_S = 3.0
#: A non-OK diagnostic status excludes this long around each of its samples, s (the
#: diagnostics come at 1 Hz: a fault is known to within a period).
DEFAULT_FAULT_MARGIN_S = 1.0


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations the residuals are divided by (see the module docstring)."""

    effort_full_scale_nm: float
    effort_accuracy_fraction: float = DEFAULT_EFFORT_ACCURACY_FRACTION
    cell_noise_counts: float = DEFAULT_CELL_NOISE_COUNTS
    cells_per_link: int = DEFAULT_CELLS_PER_LINK
    cell_gain_n_per_count: float = DEFAULT_CELL_GAIN_N_PER_COUNT
    cell_gain_scatter: float = DEFAULT_CELL_GAIN_SCATTER
    motion_sigma_m_s: float = DEFAULT_MOTION_SIGMA_M_S

    def __post_init__(self):
        for name in ('effort_full_scale_nm', 'motion_sigma_m_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value}')

    @property
    def effort_count_nm(self) -> float:
        return self.effort_full_scale_nm / LOAD_FULL_SCALE

    @property
    def effort_sigma_nm(self) -> float:
        rounding = self.effort_count_nm / math.sqrt(12.0)
        return math.hypot(rounding, self.effort_accuracy_fraction * self.effort_full_scale_nm)

    def normal_sigma_n(self, normal_n: np.ndarray) -> np.ndarray:
        """Per-sample sigma of a link's summed normal force (N) at force ``normal_n``."""
        floor = self.cells_per_link * (self.cell_gain_n_per_count * self.cell_noise_counts) ** 2
        return np.sqrt(floor + (self.cell_gain_scatter * np.asarray(normal_n)) ** 2)

    @classmethod
    def for_robot(cls, robot, sensors=None, **overrides) -> SensorNoise:
        """From a robot config (Present Load full scale = the available stall torque) and,
        when given, a link-sensors config (cell count, mean gain and its scatter)."""
        values = {'effort_full_scale_nm': robot.servo_model.available_stall_torque_nm}
        if sensors is not None:
            gains = np.array([g for board in sensors.boards for g in board.gain_n_per_count])
            if gains.size:
                values['cell_gain_n_per_count'] = float(gains.mean())
                values['cell_gain_scatter'] = float(gains.std() / gains.mean())
                values['cells_per_link'] = len(sensors.boards[0].gain_n_per_count)
        values.update(overrides)
        return cls(**values)


@dataclass(frozen=True)
class Recording:
    """A run as the identification sees it (times in s from a common origin, SI)."""

    joint_names: tuple[str, ...]
    t_command_s: np.ndarray          # (C,) strictly increasing
    q_command_rad: np.ndarray        # (C, J)
    qd_command_rad_s: np.ndarray     # (C, J)
    qdd_command_rad_s2: np.ndarray   # (C, J)
    t_effort_s: np.ndarray           # (E,)
    effort_nm: np.ndarray            # (E, J) measured joint efforts, NaN where absent
    #: per link: (times (W,), forces (W, 3) in the link frame: x along it, z up when flat)
    link_forces: tuple = ()
    t_pose_s: np.ndarray | None = None   # (P,) the tail link's planar pose, when measured
    pose_xy_m: np.ndarray | None = None  # (P, 2)
    pose_yaw_rad: np.ndarray | None = None
    #: (start, end) spans left out (faults), s
    excluded_s: tuple = ()
    source: str = ''
    notes: tuple = field(default_factory=tuple)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def start_s(self) -> float:
        return float(self.t_command_s[0])

    @property
    def end_s(self) -> float:
        return float(self.t_command_s[-1])

    def valid(self, t_s: np.ndarray, *, transient_s: float) -> np.ndarray:
        """Which of the times ``t_s`` the fit uses: inside the commands, after the start
        transient, outside every excluded span."""
        t_s = np.asarray(t_s, dtype=float)
        ok = (t_s >= self.start_s + transient_s) & (t_s <= self.end_s)
        for start, end in self.excluded_s:
            ok &= ~((t_s >= start) & (t_s <= end))
        return ok


def fault_spans(diagnostics, *, margin_s: float = DEFAULT_FAULT_MARGIN_S,
                ignore_prefixes: tuple[str, ...] = ('dynamics',)) -> tuple:
    """Spans around every non-OK diagnostic sample (merged), from ``Run.diagnostics``.

    The dynamics node's own statuses (its over-current and residual judgements of the model)
    are not faults of the measurements and are ignored (``ignore_prefixes``).
    """
    times = sorted(d.t for d in diagnostics
                   if d.level != Level.OK and not d.name.lower().startswith(ignore_prefixes))
    spans: list[list[float]] = []
    for t in times:
        if spans and t - margin_s <= spans[-1][1]:
            spans[-1][1] = t + margin_s
        else:
            spans.append([t - margin_s, t + margin_s])
    return tuple((a, b) for a, b in spans)
