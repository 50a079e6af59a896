"""The soak's verdict: what was injected, detected on /diagnostics, recovered; what the bag holds
outside the fault windows; node exits; memory (no rclpy; times in s from the schedule's start).

Detection of a fault: one of its statuses rises above its level before the fault (OK, or
WARN on a host too busy for a stream's rate) or goes STALE (no report for ``STALE_S``, as
diagnostic_aggregator would mark it) between its injection and ``GRACE_S`` after it was
cleared. Recovery: every one of its statuses is back at that level (OK, at worst WARN), in a
report received after the clearing, and its probe stream has a message after that. A fault
that began on a WARN status is counted in the table (``from WARN``).
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
import math
import re
import statistics

#: A status with no report for this long is STALE (diagnostic_aggregator's default is 5 s;
#: every status here is published at 1 Hz or faster).
STALE_S = 2.0
#: A fault may be detected up to this long after it was cleared (a status published at 1 Hz).
GRACE_S = 3.0
#: A fault not recovered this long after its clearing is not recovered.
RECOVERY_LIMIT_S = 20.0
#: Outside its fault windows, no stream may miss more than this (s).
MAX_MISSING_S = 1.0
#: Growth allowed from minute 2 to the end of the run (bytes).
MAX_RSS_GROWTH_B = 10 * 2**20
RSS_FROM_S = 120.0
#: Topics of events, not streams: judged by their statuses (STALE), not by their coverage.
EVENT_TOPICS = ('/rosout', '/parameter_events', '/diagnostics')


@dataclass
class Injection:
    """A fault as it happened: ``fault`` (:class:`soak_schedule.Fault`), when it was injected
    and cleared (s), whether the injection took (e.g. the parameter set was accepted), and any
    detail the runner reports (the burst's answers)."""

    fault: object
    injected_s: float
    cleared_s: float
    took: bool = True
    detail: dict = field(default_factory=dict)
    #: only reports received after this count for recovery (a killed node: its restart)
    recover_after_s: float | None = None


@dataclass
class Outcome:
    injection: Injection
    detected_s: float | None      # delay after the injection
    detected_by: str
    recovered_s: float | None     # delay after the clearing
    window: tuple[float, float]   # when the fault's streams may be disturbed
    from_warn: bool = False       # one of its statuses was WARN before the fault

    @property
    def ok(self) -> bool:
        if not self.injection.took:
            return False
        expects_detection = bool(self.injection.fault.statuses)
        return (self.detected_s is not None or not expects_detection) and \
            self.recovered_s is not None


class DiagnosticsLog:
    """Every status report received: name -> times and levels (levels: 0 OK, 1 WARN, 2 ERROR,
    3 STALE)."""

    def __init__(self):
        self._times: dict[str, list[float]] = {}
        self._levels: dict[str, list[int]] = {}
        self._counters: dict[str, list[dict]] = {}

    def clear(self) -> None:
        self._times.clear()
        self._levels.clear()
        self._counters.clear()

    def add(self, t_s: float, name: str, level: int, counters: dict | None = None) -> None:
        """One report; ``counters``: the values of it the kinds count with (numbers). Reports
        are kept in time order (a report stamped before the last one goes in its place)."""
        times = self._times.setdefault(name, [])
        levels = self._levels.setdefault(name, [])
        values = self._counters.setdefault(name, [])
        i = bisect_right(times, t_s)
        times.insert(i, t_s)
        levels.insert(i, int(level))
        values.insert(i, counters or {})

    def counter_grew(self, name: str, counter: str, start_s: float,
                     end_s: float) -> float | None:
        """First WARN/ERROR report in [start, end] whose ``counter`` is above its value in the
        last report before ``start_s``."""
        times, levels, values = self._times[name], self._levels[name], self._counters[name]
        i = bisect_left(times, start_s)
        before = values[i - 1].get(counter, 0) if i else 0
        for k in range(i, bisect_right(times, end_s)):
            if levels[k] >= 1 and values[k].get(counter, before) > before:
                return times[k]
        return None

    def names(self, pattern: str) -> list[str]:
        return sorted(n for n in self._times if fnmatchcase(n, pattern))

    def level_before(self, name: str, t_s: float) -> int:
        """Level of the last report before ``t_s`` (OK if none)."""
        i = bisect_left(self._times[name], t_s)
        return self._levels[name][i - 1] if i else 0

    def first_not_ok(self, name: str, start_s: float, end_s: float,
                     above: int = 0) -> float | None:
        """First time in [start, end] the status is above level ``above`` or STALE."""
        times, levels = self._times[name], self._levels[name]
        first = None
        for i in range(bisect_left(times, start_s), bisect_right(times, end_s)):
            if levels[i] > above:
                first = times[i]
                break
        # STALE: a silence of STALE_S that ends after start_s
        i = max(0, bisect_left(times, start_s) - 1)
        while i < len(times) and times[i] <= end_s:
            following = times[i + 1] if i + 1 < len(times) else math.inf
            stale_at = max(times[i] + STALE_S, start_s)
            if following > stale_at and stale_at <= end_s:
                if first is None or stale_at < first:
                    first = stale_at
                break
            i += 1
        return first

    def last_report(self, name: str) -> tuple[float, int] | None:
        """(time, level) of the latest report of ``name`` (None: never reported)."""
        times = self._times.get(name)
        return (times[-1], self._levels[name][-1]) if times else None

    def ok_again(self, name: str, after_s: float, at_most: int = 0,
                 counter: str = '') -> float | None:
        """Time of the first report after ``after_s`` at level ``at_most`` or better; with a
        ``counter``, also the first WARN report after ``after_s`` on which the counter did not
        grow over the report before it: the fault's effect has stopped, and a WARN left is
        the host's (a rate a little low on a busy machine, which may last a whole run)."""
        times, levels = self._times[name], self._levels[name]
        values = self._counters[name]
        for i in range(bisect_right(times, after_s), len(times)):
            if levels[i] <= at_most:
                return times[i]
            if counter and levels[i] == 1 and i > 0 and counter in values[i] and \
                    values[i][counter] <= values[i - 1].get(counter, math.inf):
                return times[i]
        return None


def unseen(fault, log: DiagnosticsLog, now_s: float, connecting: set[str]) -> str:
    """Why the stack could not see ``fault`` now ('' = it can): each of its statuses must have
    reported within :data:`STALE_S`, its node no longer connecting at start
    (fumsnake_nodekit.startup), and below ERROR, so that the fault's ERROR (or STALE) is a
    change. A fault thrown at a stack that cannot see it is the schedule's bug, not the
    stack's: the schedule waits (soak.py)."""
    for pattern in fault.statuses:
        names = log.names(pattern)
        if not names:
            return f'{pattern}: no report yet'
        for name in names:
            t, level = log.last_report(name)
            if now_s - t > STALE_S:
                return f'{name}: no report for {now_s - t:.1f} s'
            if name in connecting:
                return f'{name}: still connecting'
            if level >= 2:
                return f'{name}: at ERROR already'
    return ''


#: The fault kinds after which a servo cannot follow its goal: a jam, and an overload (1.5 x
#: its stall torque on its shaft: pushed off its goal and held there at its torque limit, what
#: the driver's jam detector calls "held at the limit against a goal it does not reach").
JAM_KINDS = ('stuck servo', 'overload')


#: A jam report on a servo whose own alarm shutdown followed within this long, during an
#: injected overload, is a stall, not a false report, s: the servo's overload alarm needs its
#: load at the limit for ~0.5 s without a break (the mock's ``overload_trip_s``), and the jam
#: verdict comes after ``hold_s``.
STALL_ALARM_S = 1.0
#: ... or when the plant (the simulated robot's ground truth, /fumsnake/plant/joint_states)
#: shows that servo's joint not following at its torque limit: the torque its servo delivered
#: at least :data:`LIMIT_SHARE` of the limit in every sample for :data:`BLOCKED_S`, within the
#: :data:`BLOCKED_WINDOW_S` before the report, while the joint stayed within
#: :data:`STILL_RAD` (the detector's still band of 2 units, 0.6 deg, and as much again for the
#: contact chatter of a stalled link: +-0.3 rad/s about a still mean). What the report says is
#: then what happened: an overload of 1.5 x stall twists the whole body, and a payload soak
#: saw servos two to four joints from the overloaded one held at their limits so.
STILL_RAD = math.radians(1.2)
LIMIT_SHARE = 0.9
BLOCKED_S = 0.1
BLOCKED_WINDOW_S = 0.5


class PlantBlocked:
    """When each joint of the plant stood at its servo's torque limit (ground truth)."""

    def __init__(self, limit_nm: float):
        self.limit_nm = limit_nm
        self._rows: dict[str, list[tuple[float, float, bool]]] = {}

    def add(self, t_s: float, names, positions, efforts) -> None:
        for name, q, tau in zip(names, positions, efforts, strict=True):
            self._rows.setdefault(name, []).append(
                (t_s, q, abs(tau) >= LIMIT_SHARE * self.limit_nm))

    def before(self, t_s: float, joint: str) -> bool:
        """In the BLOCKED_WINDOW_S before ``t_s`` the joint stood at the limit, within
        STILL_RAD, for BLOCKED_S in a row."""
        run: list[tuple[float, float]] = []
        for t, q, at_limit in self._rows.get(joint, ()):
            if t < t_s - BLOCKED_WINDOW_S:
                continue
            if t > t_s:
                break
            run = [*run, (t, q)] if at_limit else []
            while run and max(p for _, p in run) - min(p for _, p in run) > STILL_RAD:
                run.pop(0)
            if run and run[-1][0] - run[0][0] >= BLOCKED_S:
                return True
        return False


def joint_of(status_name: str) -> str:
    """'driver_node: servo 4 (joint2_v)' -> 'joint2_v' ('' without one)."""
    m = re.search(r'\(([^)]+)\)\s*$', status_name)
    return m.group(1) if m else ''


def jam_reports_outside(reports: list[tuple[float, str]], injections, *,
                        settle_s: float = 5.0, kinds=JAM_KINDS,
                        alarm_shutdowns: list[tuple[float, str]] = (),
                        plant: PlantBlocked | None = None) -> list[tuple[float, str]]:
    """The jam reports (``(t, status name)`` when a servo status began to say jammed) outside
    the windows of the faults of ``kinds`` injected on that servo: from the injection until
    ``settle_s`` after the clearing (the driver retries a jammed servo every 2 s and clears it
    when it follows; on a loaded host a mock takes a cleared switch late).

    An injected overload twists the body, and a neighbour of the overloaded servo can be held
    at its own torque limit by it: its registers are a jam's, and it is stalled. Such a report
    (inside an overload's window, when ``'overload'`` is among ``kinds``) is not false when the
    servo's own alarm shutdown followed within :data:`STALL_ALARM_S` (``alarm_shutdowns``:
    ``(t, status name)`` of each one; its ``alarms`` count rose): the servo's firmware found it
    held at its limit too (by the time the driver reports the shutdown, the relaxed servo's
    error flags may have cleared: its cause reads "none"), or when the plant shows its joint
    blocked at its limit before the report (``plant``: :class:`PlantBlocked`). A jam reported
    on any other servo, or at any other time, is a false report."""
    windows = [(inj.injected_s, inj.cleared_s + settle_s, name)
               for inj in injections if inj.fault.kind.name in kinds
               for name in inj.fault.statuses]
    overloads = [(inj.injected_s, inj.cleared_s + settle_s) for inj in injections
                 if 'overload' in kinds and inj.fault.kind.name == 'overload']

    def stalled(t: float, name: str) -> bool:
        if not any(a <= t <= b for a, b in overloads):
            return False
        return any(alarm_name == name and t <= alarm_t <= t + STALL_ALARM_S
                   for alarm_t, alarm_name in alarm_shutdowns) or (
            plant is not None and plant.before(t, joint_of(name)))

    return [(t, name) for t, name in reports
            if not any(a <= t <= b and fnmatchcase(name, pattern) for a, b, pattern in windows)
            and not stalled(t, name)]


def starts_with_header(typestore, msgtype: str) -> bool:
    """The message type's first field is a std_msgs/Header (``rosbags`` typestore)."""
    fields = typestore.fielddefs[msgtype][1]
    if not fields:
        return False
    kind = fields[0][1]
    return kind[0] == 2 and kind[1] == 'std_msgs/msg/Header'   # 2: a message (Nodetype.NAME)


def header_stamp_ns(raw: bytes) -> int | None:
    """The header stamp (ns) of a little-endian CDR message that begins with a
    std_msgs/Header: after the 4-byte encapsulation, ``int32 sec, uint32 nanosec``."""
    if len(raw) < 12 or raw[1] != 1:   # encapsulation 0x0001: CDR little endian
        return None
    sec = int.from_bytes(raw[4:8], 'little', signed=True)
    nanosec = int.from_bytes(raw[8:12], 'little')
    return sec * 1_000_000_000 + nanosec


def _matching(log: DiagnosticsLog, patterns) -> list[str]:
    names: list[str] = []
    for pattern in patterns:
        names += log.names(pattern)
    return sorted(set(names))


def evaluate_fault(inj: Injection, log: DiagnosticsLog, streams: dict[str, list[float]],
                   *, end_s: float) -> Outcome:
    fault = inj.fault
    names = _matching(log, fault.statuses)
    # each status's level before the fault: OK, or WARN (a rate on a busy host), at worst
    baseline = {n: min(log.level_before(n, inj.injected_s), 1) for n in names}
    detected, by = None, ''
    if fault.statuses:
        for name in names:
            until = min(inj.cleared_s + GRACE_S, end_s)
            t = log.first_not_ok(name, inj.injected_s, until, above=baseline[name])
            if fault.counter:
                grew = log.counter_grew(name, fault.counter, inj.injected_s, until)
                t = grew if t is None or (grew is not None and grew < t) else t
            if t is not None and (detected is None or t < detected):
                detected, by = t, name
    recovered = None
    if not fault.statuses or names:
        after = max(inj.cleared_s, inj.recover_after_s or 0.0)
        ok_times = [log.ok_again(n, after, baseline[n], fault.counter) for n in names]
        if all(t is not None for t in ok_times):
            status_ok = max(ok_times, default=inj.cleared_s)
            probe = streams.get(fault.probe, [])
            i = bisect_right(probe, status_ok)
            if i < len(probe) and probe[i] - inj.cleared_s <= RECOVERY_LIMIT_S:
                recovered = probe[i]
    if fault.kind.action == 'burst' and not inj.detail.get('all_answered', False):
        recovered = None
    # the fault's streams may be disturbed until every one of them flows again after the
    # recovery (a node behind on its queue catches up after its status is OK again)
    limit = min(end_s, inj.cleared_s + RECOVERY_LIMIT_S)
    window_end = limit if recovered is None else \
        flowing_again(streams, fault.streams, recovered, limit)
    return Outcome(inj, None if detected is None else detected - inj.injected_s, by,
                   None if recovered is None else recovered - inj.cleared_s,
                   (inj.injected_s, max(window_end, inj.cleared_s)),
                   from_warn=any(level == 1 for level in baseline.values()))


def flowing_again(streams: dict[str, list[float]], patterns, after_s: float,
                  limit_s: float) -> float:
    """When every stream matching ``patterns`` has a message at or after ``after_s``;
    ``limit_s`` if one has none by then."""
    latest = after_s
    for topic, times in streams.items():
        if any(fnmatchcase(topic, p) for p in patterns):
            i = bisect_left(times, after_s)
            if i == len(times) or times[i] > limit_s:
                return limit_s
            latest = max(latest, times[i])
    return latest


@dataclass(frozen=True)
class StreamCoverage:
    topic: str
    messages: int
    rate_hz: float
    outside_s: float          # time outside its fault windows
    missing_s: float          # of which the bag has a hole
    longest_gap_s: float      # the longest hole outside the windows
    #: from the header stamp to the recorder's DDS reception, 99th percentile (s); None for a
    #: type without a header
    latency_p99_s: float | None = None

    @property
    def share(self) -> float:
        return 1.0 - self.missing_s / self.outside_s if self.outside_s > 0 else 1.0


def _subtract(interval: tuple[float, float], windows: list[tuple[float, float]]) -> float:
    """Length of ``interval`` not covered by ``windows``."""
    a, b = interval
    if b <= a:
        return 0.0
    covered = 0.0
    cursor = a
    for w0, w1 in sorted(windows):
        lo, hi = max(w0, cursor), min(w1, b)
        if hi > lo:
            covered += hi - lo
            cursor = hi
    return (b - a) - covered


def _merge(windows: list[tuple[float, float]]) -> list[tuple[float, float]]:
    merged: list[list[float]] = []
    for w0, w1 in sorted(windows):
        if merged and w0 <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], w1)
        else:
            merged.append([w0, w1])
    return [(a, b) for a, b in merged]


def stream_coverage(topic: str, times: list[float], windows: list[tuple[float, float]], *,
                    start_s: float, end_s: float,
                    latency_p99_s: float | None = None) -> StreamCoverage:
    """How much of [start, end] outside ``windows`` the stream's messages cover.

    A hole is a gap between two messages (or the span's ends) longer than four median periods
    and 0.2 s; it misses all but one period of it.
    """
    inside = [t for t in times if start_s <= t <= end_s]
    windows = _merge([(max(a, start_s), min(b, end_s)) for a, b in windows if b > start_s])
    outside = _subtract((start_s, end_s), windows)
    if len(inside) < 2:
        return StreamCoverage(topic, len(inside), 0.0, outside, outside, outside, latency_p99_s)
    period = statistics.median(b - a for a, b in zip(inside, inside[1:], strict=False))
    threshold = max(4 * period, 0.2)
    edges = [start_s, *inside, end_s]
    missing = longest = 0.0
    for a, b in zip(edges, edges[1:], strict=False):
        if b - a > threshold:
            lost = _subtract((a + period, b), windows)
            missing += lost
            longest = max(longest, lost)
    rate = (len(inside) - 1) / (inside[-1] - inside[0]) if inside[-1] > inside[0] else 0.0
    return StreamCoverage(topic, len(inside), rate, outside, missing, longest, latency_p99_s)


def stream_windows(topic: str, outcomes: list[Outcome]) -> list[tuple[float, float]]:
    """The windows of the faults that may disturb ``topic``."""
    return [o.window for o in outcomes
            if any(fnmatchcase(topic, p) for p in o.injection.fault.streams)]


@dataclass(frozen=True)
class NodeExit:
    t_s: float
    node: str
    code: int
    planned: bool


@dataclass(frozen=True)
class Memory:
    node: str
    start_b: int
    from_b: int | None      # at RSS_FROM_S (of its last start), None: the run was too short
    end_b: int
    restarts: int

    @property
    def growth_b(self) -> int | None:
        return None if self.from_b is None else self.end_b - self.from_b


def memory(node: str, samples: list[tuple[float, int, int]]) -> Memory:
    """``samples``: (t_s, start count, rss bytes of the node and its children), in order."""
    if not samples:
        raise ValueError(f'{node}: no RSS samples')
    last = samples[-1][1]
    own = [(t, b) for t, n, b in samples if n == last]
    born = own[0][0] if last else 0.0
    after = [b for t, b in own if t - born >= RSS_FROM_S]
    return Memory(node, samples[0][2], after[0] if len(after) > 1 else None, samples[-1][2],
                  last)


@dataclass
class Report:
    outcomes: list[Outcome]
    kinds: list[str]
    coverage: list[StreamCoverage]
    exits: list[NodeExit]
    goals_beyond_limit: int
    goal_writes: int
    memory: list[Memory]
    duration_s: float
    #: jam reports outside the injected stuck servos' and overloads' windows
    #: (:func:`jam_reports_outside`)
    false_jams: list[tuple[float, str]] = field(default_factory=list)
    #: every jam report (t, status name)
    jam_reports: int = 0
    #: of them, on an overloaded servo or a neighbour it stalled (its own overload alarm
    #: followed)
    overload_jams: int = 0
    #: faults the schedule held back until the stack could see them: (name, s, why)
    postponed: list[tuple[str, float, str]] = field(default_factory=list)
    #: faults it had no room for after waiting: (name, why)
    skipped: list[tuple[str, str]] = field(default_factory=list)

    @property
    def unplanned_exits(self) -> list[NodeExit]:
        return [e for e in self.exits if not e.planned]

    def failures(self) -> list[str]:
        """Every stated bound the run broke, in words; empty: the soak passed."""
        out = [f'{o.injection.fault.name} at {o.injection.injected_s:.1f} s: '
               + ('injection failed' if not o.injection.took else
                  'not detected' if o.detected_s is None and o.injection.fault.statuses else
                  'not recovered')
               for o in self.outcomes if not o.ok]
        if self.goals_beyond_limit:
            out.append(f'{self.goals_beyond_limit} goals beyond the joint limit on the bus')
        out += [f'unplanned exit of {e.node} (code {e.code}) at {e.t_s:.1f} s'
                for e in self.unplanned_exits]
        out += [f'{c.topic}: {c.missing_s:.2f} s missing outside its fault windows'
                for c in self.coverage if c.missing_s > MAX_MISSING_S]
        out += [f'{m.node}: RSS grew {m.growth_b / 2**20:.1f} MB from minute 2'
                for m in self.memory
                if m.growth_b is not None and m.growth_b > MAX_RSS_GROWTH_B]
        out += [f'{name} reported jammed at {t:.1f} s, no jam injected there'
                for t, name in self.false_jams]
        return out


def percentile(values: list[float], q: float) -> float:
    """The ``q``-th percentile (nearest rank) of ``values``."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q / 100 * len(ordered)) - 1))]


def _stats(values: list[float]) -> str:
    if not values:
        return '-'
    values = sorted(values)
    return f'{statistics.median(values):.2f} / {values[-1]:.2f}'


def format_table(report: Report) -> str:
    """The soak's one table (text, ``|``-separated, as the benchmarks print)."""
    lines = [f'soak: {report.duration_s:.0f} s, {len(report.outcomes)} faults injected',
             '',
             f'{"fault kind":26} | {"injected":>8} | {"detected":>8} | '
             f'{"detect s (median / max)":>23} | {"recovered":>9} | '
             f'{"recover s (median / max)":>24} | statuses',
             '-' * 130]
    for kind in report.kinds:
        mine = [o for o in report.outcomes if o.injection.fault.name == kind]
        expects = bool(mine and mine[0].injection.fault.statuses)
        detected = [o.detected_s for o in mine if o.detected_s is not None]
        recovered = [o.recovered_s for o in mine if o.recovered_s is not None]
        took = sum(o.injection.took for o in mine)
        by = sorted({o.detected_by.split(': ', 1)[-1] if len(mine) > 1 else o.detected_by
                     for o in mine if o.detected_by})
        detected_text = f'{len(detected)}' if expects else 'n/a'
        warned = sum(o.from_warn for o in mine)
        lines.append(f'{kind:26} | {took:>8} | {detected_text:>8} | {_stats(detected):>23} | '
                     f'{len(recovered):>9} | {_stats(recovered):>24} | '
                     f'{", ".join(by)[:60] or ("-" if expects else _burst_note(mine))}'
                     + (f'; {warned} from WARN' if warned else ''))
    lines += ['', f'goals beyond the joint limit on the bus: {report.goals_beyond_limit} '
              f'(of {report.goal_writes} goal writes; must be 0)',
              f'unplanned node exits: {len(report.unplanned_exits)} (must be 0)'
              + ''.join(f'\n  {e.node} exit {e.code} at {e.t_s:.1f} s'
                        for e in report.unplanned_exits),
              'planned kills: ' + (', '.join(f'{e.node} at {e.t_s:.1f} s' for e in report.exits
                                             if e.planned) or 'none'),
              f'jam reports outside the injected stuck servos and overloads: '
              f'{len(report.false_jams)} (of {report.jam_reports} jam reports, '
              f'{report.overload_jams} of them on an overloaded servo or one it stalled; '
              'must be 0)'
              + ''.join(f'\n  {name} at {t:.1f} s' for t, name in report.false_jams),
              f'faults held back until the stack could see them: {len(report.postponed)}'
              + (f' (longest {max(w for _, w, _ in report.postponed):.1f} s)'
                 if report.postponed else '')
              + ''.join(f'\n  {name}: waited {w:.1f} s ({why})'
                        for name, w, why in report.postponed if w >= 1.0),
              f'faults with no room left after waiting: {len(report.skipped)}'
              + ''.join(f'\n  {name} ({why})' for name, why in report.skipped),
              '',
              f'{"stream":52} | {"msgs":>7} | {"Hz":>6} | {"outside windows s":>17} | '
              f'{"missing s":>9} | {"covered":>8} | {"p99 latency s":>13}',
              '-' * 128]
    for c in sorted(report.coverage, key=lambda c: c.topic):
        latency = '-' if c.latency_p99_s is None else f'{c.latency_p99_s:.3f}'
        lines.append(f'{c.topic:52} | {c.messages:>7} | {c.rate_hz:>6.1f} | '
                     f'{c.outside_s:>17.1f} | {c.missing_s:>9.2f} | {100 * c.share:>7.2f}% | '
                     f'{latency:>13}')
    lines += ['', f'{"node RSS, MB":24} | {"start":>7} | {"minute 2":>8} | {"end":>7} | '
              f'{"growth":>7} | restarts', '-' * 72]
    for m in report.memory:
        frm = '-' if m.from_b is None else f'{m.from_b / 2**20:.1f}'
        growth = '-' if m.growth_b is None else f'{m.growth_b / 2**20:+.1f}'
        lines.append(f'{m.node:24} | {m.start_b / 2**20:>7.1f} | {frm:>8} | '
                     f'{m.end_b / 2**20:>7.1f} | {growth:>7} | {m.restarts}')
    failures = report.failures()
    lines += ['', 'PASS' if not failures else 'FAIL:\n  ' + '\n  '.join(failures)]
    return '\n'.join(lines)


def _burst_note(outcomes: list[Outcome]) -> str:
    answered = sum(o.injection.detail.get('answered', 0) for o in outcomes)
    sent = sum(o.injection.detail.get('sent', 0) for o in outcomes)
    refused = sum(o.injection.detail.get('refused', 0) for o in outcomes)
    return f'{answered}/{sent} sets answered, {refused} refused' if sent else '-'


def evaluate(injections: list[Injection], log: DiagnosticsLog, streams: dict[str, list[float]],
             *, kinds: list[str], exits: list[NodeExit], goals_beyond_limit: int,
             goal_writes: int, rss: dict[str, list[tuple[float, int, int]]], start_s: float,
             end_s: float, min_rate_hz: float = 1.0,
             latencies: dict[str, list[float]] | None = None,
             jam_reports: list[tuple[float, str]] | None = None,
             alarm_shutdowns: list[tuple[float, str]] | None = None,
             postponed: list | None = None, skipped: list | None = None,
             plant: PlantBlocked | None = None) -> Report:
    """The whole verdict. ``streams``: topic -> receive times (s, in order); only streams of at
    least ``min_rate_hz`` are judged for coverage. ``latencies``: topic -> header stamp to
    receive time of each message (s), reported as its 99th percentile. ``jam_reports``: every
    servo status that said jammed (t, name); outside the stuck servos' windows a failure unless
    an injected overload stalled it (``alarm_shutdowns``: each servo alarm shutdown, (t, name);
    ``plant``: the plant's ground truth, :class:`PlantBlocked`; :func:`jam_reports_outside`)."""
    latencies = latencies or {}
    outcomes = [evaluate_fault(inj, log, streams, end_s=end_s) for inj in injections]
    coverage = []
    for topic, times in sorted(streams.items()):
        if topic in EVENT_TOPICS:
            continue
        inside = [t for t in times if start_s <= t <= end_s]
        if len(inside) < 2 or (len(inside) - 1) / (end_s - start_s) < min_rate_hz:
            continue
        lags = latencies.get(topic)
        coverage.append(stream_coverage(topic, times, stream_windows(topic, outcomes),
                                        start_s=start_s, end_s=end_s,
                                        latency_p99_s=percentile(lags, 99) if lags else None))
    mem = [memory(node, samples) for node, samples in sorted(rss.items()) if samples]
    jams = jam_reports or []
    outside_stuck = jam_reports_outside(jams, injections, kinds=('stuck servo',))
    false_jams = jam_reports_outside(jams, injections, alarm_shutdowns=alarm_shutdowns or [],
                                     plant=plant)
    return Report(outcomes, kinds, coverage, exits, goals_beyond_limit, goal_writes, mem,
                  end_s - start_s, false_jams=false_jams, jam_reports=len(jams),
                  overload_jams=len(outside_stuck) - len(false_jams),
                  postponed=list(postponed or []),
                  skipped=list(skipped or []))
