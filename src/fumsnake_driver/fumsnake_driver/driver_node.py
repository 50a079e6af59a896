"""``driver_node``: the RX-64 servo driver as a ROS 2 node (thin adapter over Controller).

A dedicated bus thread runs :meth:`Controller.cycle` and publishes ``/joint_states``; the executor
only moves messages (commands in, diagnostics out) and answers the services. See docs/driver.md.
"""

from __future__ import annotations

import math
import sys
import threading
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from fumsnake_description.node_support import (
    ERROR,
    OK,
    STALE,
    STREAM_QOS,
    WARN,
    DiagnosticsPublisher,
    make_status,
    run_node,
)
from fumsnake_description.robot_config import load_robot_config
from fumsnake_driver.bus import Rx64Bus
from fumsnake_driver.controller import Controller, DriverSettings
from fumsnake_driver.errors import CommandRejectedError
from fumsnake_driver.params import GIL_SWITCH_INTERVAL_S, Param, declare, reject_read_only
from fumsnake_driver.timing import TIMER_SLACK_NS, set_timer_slack

NODE_NAME = 'driver_node'
COMMAND_TOPIC = '/fumsnake/joint_commands'
JOINT_STATES_TOPIC = '/joint_states'
_D = DriverSettings()

PARAMS = (
    Param('port', '/dev/ttyUSB0', 'string: serial device of the RS-485 adapter (or the mock '
          'bus symlink, default of mock_bus: /tmp/fumsnake_servo_bus)'),
    Param('baud', 1_000_000, 'int, bps: line rate; one the SDK accepts (default 1 000 000)'),
    Param('robot_config', '', "string: robot file path or name; '' = fumsnake5.yaml"),
    Param('command_timeout_s', _D.command_timeout_s,
          'double, s, > 0: no command for this long -> hold the current position'),
    Param('loop_rate_hz', _D.loop_rate_hz,
          'double, Hz, >= 0: bus cycle rate; 0 = as fast as the bus allows'),
    Param('publish_rate_hz', 100.0, 'double, Hz, > 0: at most this many /joint_states per s'),
    Param('diagnostics_rate_hz', 2.0, 'double, Hz, > 0: /diagnostics publication rate'),
    Param('reply_timeout_s', 0.01, 'double, s, > 0: wait for a state reply beyond its wire time '
          '(raise to >= 0.02 on an FTDI adapter whose latency timer is not 1 ms)'),
    Param('slow_read_period_s', _D.slow_read_period_s,
          'double, s, > 0: every servo has its voltage and temperature read once per period'),
    Param('min_speed_rad_s', _D.min_speed_rad_s,
          'double, rad/s, > 0: lowest Moving Speed sent (0 in the register would mean full '
          'speed)'),
    Param('speed_margin', _D.speed_margin,
          'double, > 0: Moving Speed = margin x abs(commanded velocity) + tracking gain x '
          'abs(position error), at least min_speed_rad_s'),
    Param('tracking_gain_per_s', _D.tracking_gain_per_s,
          'double, 1/s, > 0: Moving Speed added per rad of measured position error (catch-up)'),
    Param('resume_speed_rad_s', _D.resume_speed_rad_s,
          'double, rad/s, > 0: goal ramp after start-up, recovery, torque-on and reconnect'),
    Param('return_delay_us', _D.return_delay_us,
          'int, us, even 0..508: Return Delay Time written to every servo'),
    Param('max_torque_fraction', _D.max_torque_fraction,
          'double, (0, 1]: Max Torque / Torque Limit written, as a fraction of 1023'),
    Param('alarm_clear_s', _D.alarm_clear_s,
          'double, s, > 0: an alarm condition must stay clear this long before recovery'),
    Param('reconnect_min_s', _D.reconnect_min_s,
          'double, s, > 0: first reconnection back-off (doubles up to reconnect_max_s)'),
    Param('reconnect_max_s', _D.reconnect_max_s, 'double, s, > 0: longest back-off'),
    Param('stuck_error_rad', _D.stuck_error_rad,
          'double, rad, > 0: goal-position error of a servo reported as not following'),
    Param('stuck_timeout_s', _D.stuck_timeout_s,
          'double, s, > 0: how long the error must last with zero speed'),
    Param('torque_on_start', _D.torque_on_start,
          'bool: enable torque (holding the measured position) once the servos are verified'),
)


class DriverNode(Node):
    def __init__(self):
        super().__init__(NODE_NAME)
        values = declare(self, PARAMS)
        self.add_on_set_parameters_callback(reject_read_only(PARAMS))
        settings = DriverSettings(**{k: values[k] for k in (
            'command_timeout_s', 'loop_rate_hz', 'slow_read_period_s', 'min_speed_rad_s',
            'speed_margin', 'tracking_gain_per_s', 'resume_speed_rad_s', 'return_delay_us',
            'max_torque_fraction', 'alarm_clear_s', 'reconnect_min_s', 'reconnect_max_s',
            'stuck_error_rad', 'stuck_timeout_s', 'torque_on_start')})
        for name in ('publish_rate_hz', 'diagnostics_rate_hz', 'reply_timeout_s'):
            if not (math.isfinite(values[name]) and values[name] > 0):
                raise ValueError(f'{name} must be > 0, got {values[name]}')
        self.config = load_robot_config(values['robot_config'] or None)
        self.port = values['port']
        bus = Rx64Bus(self.port, int(values['baud']), reply_timeout_s=values['reply_timeout_s'])
        self.controller = Controller(self.config, settings, bus)
        self.publish_period_s = 1.0 / values['publish_rate_hz']
        self.loop_period_s = 1.0 / settings.loop_rate_hz if settings.loop_rate_hz > 0 else 0.0
        self.thread_errors = 0
        self.last_thread_error = ''
        self._last_logged_error = ''

        self.joint_pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, STREAM_QOS)
        self.diagnostics = DiagnosticsPublisher(self)
        self.create_subscription(JointTrajectory, COMMAND_TOPIC, self._on_command, STREAM_QOS)
        self.create_service(Trigger, '~/estop', self._on_estop)
        self.create_service(SetBool, '~/torque_enable', self._on_torque_enable)
        self.create_timer(1.0 / values['diagnostics_rate_hz'], self._publish_diagnostics)

        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._bus_loop, name='rx64-bus', daemon=True)
        self._thread.start()
        self.get_logger().info(f'driving {len(self.config.servos)} servos on {self.port} '
                               f'at {values["baud"]} bps')

    # -- bus thread ----------------------------------------------------------------------------
    def _bus_loop(self) -> None:
        if not set_timer_slack(TIMER_SLACK_NS):  # the GIL wait after each status packet
            self.get_logger().warning('cannot set the timer slack of the bus thread')
        next_publish = 0.0
        last_stamp = None
        while not self._stop.is_set() and self.context.ok():
            start = time.monotonic()
            try:
                self.controller.cycle(start)
                sample = self.controller.latest_sample()
                # (a quarter period of slack, so timer jitter never halves the rate)
                if (sample is not None and sample.stamp_s != last_stamp
                        and start >= next_publish - 0.25 * self.publish_period_s):
                    last_stamp = sample.stamp_s
                    next_publish = max(next_publish + self.publish_period_s, start)
                    self._publish_joint_state(sample)
                self._log_state_changes()
            except Exception as exc:  # thread top level: log with context, count, keep going
                if self._stop.is_set() or not self.context.ok():
                    break  # shutting down: the context went away under a publish
                self.thread_errors += 1
                self.last_thread_error = f'{type(exc).__name__}: {exc}'
                self.get_logger().error(f'bus cycle failed: {self.last_thread_error}')
                self._stop.wait(0.1)
                continue
            if not self.controller.connected:
                self._stop.wait(0.02)
            elif self.loop_period_s:
                remaining = self.loop_period_s - (time.monotonic() - start)
                if remaining > 0:
                    self._stop.wait(remaining)

    def _log_state_changes(self) -> None:
        err = self.controller.last_error
        if err and err != self._last_logged_error:
            self.get_logger().error(f'servo bus {self.port}: {err}; retrying')
        self._last_logged_error = err

    def _publish_joint_state(self, sample) -> None:
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = list(sample.names)
        msg.position = list(sample.positions)
        msg.velocity = list(sample.velocities)
        msg.effort = list(sample.efforts)
        self.joint_pub.publish(msg)

    # -- executor callbacks --------------------------------------------------------------------
    def _on_command(self, msg: JointTrajectory) -> None:
        if len(msg.points) != 1:
            self.controller.counters['rejected_commands'] += 1
            self.get_logger().warning(f'command rejected: {len(msg.points)} points, expected 1',
                                      throttle_duration_sec=1.0)
            return
        point = msg.points[0]
        try:
            self.controller.submit_command(msg.joint_names, list(point.positions),
                                           list(point.velocities), time.monotonic())
        except CommandRejectedError as exc:
            self.get_logger().warning(f'command rejected: {exc}', throttle_duration_sec=1.0)

    def _wait_applied(self, timeout_s: float = 0.2) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.controller.connected and not self.controller.torque_request_pending():
                return True
            time.sleep(0.002)
        return False

    def _on_estop(self, request, response):
        self.controller.request_torque(False)
        applied = self._wait_applied()
        response.success = applied
        response.message = ('torque off on every servo (broadcast)' if applied else
                            'bus not connected: torque stays off when it reconnects')
        self.get_logger().warning(f'estop: {response.message}')
        return response

    def _on_torque_enable(self, request, response):
        self.controller.request_torque(bool(request.data))
        applied = self._wait_applied()
        state = 'on' if request.data else 'off'
        response.success = applied
        response.message = (f'torque {state}' if applied else
                            f'bus not connected: torque {state} is applied when it reconnects')
        return response

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        health = self.controller.health(now)
        counters = health['counters']
        statuses = []
        if health['connected']:
            level, message = OK, 'running'
            if health['holding']:
                level, message = OK, 'running, holding (no fresh command)'
        else:
            level, message = ERROR, f'disconnected: {health["last_error"] or "connecting"}'
        if self.thread_errors:
            level = max(level, WARN)
        values = {'port': self.port, 'state': health['state'],
                  'loop_rate_hz': health['loop_rate_hz'], 'torque_wanted': health['torque_wanted'],
                  'thread_errors': self.thread_errors, 'last_thread_error': self.last_thread_error,
                  'last_error': health['last_error'], **counters}
        statuses.append(make_status(f'{NODE_NAME}: bus', hardware_id=self.port, level=level,
                                    message=message, values=values))
        for s in health['servos']:
            problems = []
            level = OK
            if not health['connected']:
                level = STALE
                problems.append('bus disconnected')
            if s['alarm']:
                level = max(level, ERROR) if level != STALE else level
                problems.append(f'alarm shutdown ({s["error_flags"]}), recovering')
            elif s['error']:
                level = max(level, WARN) if level != STALE else level
                problems.append(f'error flags {s["error_flags"]}')
            if s['stuck']:
                level = ERROR if level != STALE else level
                problems.append('not following its goal (stuck?)')
            if s['age_s'] > 0.5 and health['connected']:
                level = ERROR
                problems.append(f'no reading for {s["age_s"]:.2f} s')
            text = '; '.join(problems) or 'ok'
            values = {'joint': s['joint'], 'position_rad': s['position_rad'],
                      'temperature_c': s['temperature_c'], 'voltage_v': s['voltage_v'],
                      'error_flags': s['error_flags'], 'age_s': s['age_s'],
                      'no_reply': s['comm_errors']['no_reply'],
                      'corrupt': s['comm_errors']['corrupt'],
                      'rejected': s['comm_errors']['rejected'], 'alarms': s['alarms'],
                      'recoveries': s['recoveries'], 'stuck': s['stuck'],
                      'goal_register': s['goal_register'], 'last_error': s['last_error'],
                      'loop_rate_hz': health['loop_rate_hz']}
            statuses.append(make_status(f'{NODE_NAME}: servo {s["id"]} ({s["joint"]})',
                                        hardware_id=f'rx64-id{s["id"]}', level=level,
                                        message=text, values=values))
        self.diagnostics.publish(statuses)

    def destroy_node(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.controller.shutdown()  # torque off
        super().destroy_node()


def main(args=None) -> int:
    # The bus thread wakes for every status packet (~0.3 ms apart); with the default 5 ms GIL
    # switch interval it could wait that long behind an executor callback.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    return run_node(DriverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
