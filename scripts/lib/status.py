"""The live status line of the simulated robot: gait, driver cycle rate, torque, risk flags."""

from __future__ import annotations

import math
import threading


class StackStatus:
    """Subscribes to /diagnostics and /fumsnake/predicted_effort on ``node``."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from fumsnake_description import topics

        self._lock = threading.Lock()
        self.statuses: dict[str, tuple[int, str, dict]] = {}
        self._peaks: dict[str, float] = {}
        self._subs = [
            node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                     50),
            node.create_subscription(JointState, topics.PREDICTED_EFFORT,
                                     self._on_effort, 50)]
        self._node = node

    def _on_diagnostics(self, msg):
        with self._lock:
            for s in msg.status:
                level = s.level if isinstance(s.level, int) else s.level[0]
                self.statuses[s.name] = (level, s.message, {kv.key: kv.value for kv in s.values})

    def _on_effort(self, msg):
        with self._lock:
            for name, effort in zip(msg.name, msg.effort, strict=False):
                if math.isfinite(effort):
                    self._peaks[name] = max(self._peaks.get(name, 0.0), abs(effort))

    def line(self, elapsed_s: float) -> str:
        """One line; the torque peaks are those since the previous line."""
        from fumsnake_nodekit.levels import Level, level_name
        from fumsnake_nodekit.startup import CONNECTING_KEY

        with self._lock:
            peaks, self._peaks = self._peaks, {}
            statuses = dict(self.statuses)
        gait = statuses.get('gait_node: gait', (0, '', {}))[2]
        bus = statuses.get('driver_node: bus', (3, 'no report', {}))
        rate = bus[2].get('loop_rate_hz', '?')
        try:
            rate = f'{float(rate):.0f} Hz'
        except ValueError:
            pass
        # nodes still connecting to their hardware at start (fumsnake_nodekit.startup)
        connecting: dict[str, float] = {}
        for name, (_, _, values) in statuses.items():
            if values.get(CONNECTING_KEY) == 'True':
                node = name.split(': ', 1)[0]
                try:
                    took = float(values.get('connecting_s', 'nan'))
                except ValueError:
                    took = math.nan
                connecting[node] = max(connecting.get(node, 0.0), took)
        driver = (f'driver connecting {connecting["driver_node"]:.0f} s'
                  if 'driver_node' in connecting and bus[0] < Level.ERROR
                  else f'driver {rate} {level_name(bus[0])}')
        flags = [f'{name.split(": ", 1)[1]} {level_name(level)}'
                 for name, (level, _, _) in sorted(statuses.items())
                 if name.startswith('dynamics_node: joint') and level >= Level.WARN]
        errors = sorted(name for name, (level, _, values) in statuses.items()
                        if level >= Level.ERROR and not name.startswith('dynamics_node: joint')
                        and values.get(CONNECTING_KEY) != 'True')   # STALE while connecting
        torque = ' '.join(f'{name.replace("joint", "")}={peak:.2f}'
                          for name, peak in sorted(peaks.items()))
        waiting = ', '.join(f'{node} {took:.0f} s' for node, took in sorted(connecting.items()))
        return (f't={elapsed_s:5.0f}s | {gait.get("gait", "?")} ({gait.get("state", "?")}) | '
                f'{driver} | peak N·m {torque or "-"} | '
                f'risk {", ".join(flags) or "none"}'
                + (f' | connecting: {waiting}' if waiting else '')
                + (f' | ERROR: {", ".join(errors)}' if errors else ''))

    def close(self):
        for sub in self._subs:
            self._node.destroy_subscription(sub)
