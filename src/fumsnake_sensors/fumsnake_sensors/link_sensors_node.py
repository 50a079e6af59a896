"""link_sensors_node: the link boards' load cells and IR rangers as standard ROS 2 data.

A reader thread owns the serial port: it broadcasts one POLL per cycle (``rate_hz``; never closer
to the previous poll than the boards' reply slots need, ``poll_schedule``), decodes the replies
(``linkboard.Decoder``), latches every frame's status bits (``status_latch``), calibrates them
(``calibration``) and publishes; a lost port is reopened with back-off. The executor only runs
the diagnostics timer and parameter callbacks.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import logging
import os
import select
import threading
import time

from geometry_msgs.msg import WrenchStamped
import numpy as np
from rclpy.exceptions import NameValidationException
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2, PointField, Range
import serial

from fumsnake_description.node_support import (
    ERROR,
    OK,
    STREAM_QOS,
    WARN,
    DiagnosticsPublisher,
    make_status,
    run_node,
)
from fumsnake_description.param_schema import print_help_if_asked
from fumsnake_description.robot_config import load_robot_config
from fumsnake_description.ros_schema import NodeParameters
from fumsnake_sensors.calibration import WrenchModel, load_link_sensors_config
from fumsnake_sensors.camera import Backoff
from fumsnake_sensors.errors import LinkPortError
from fumsnake_sensors.linkboard import (
    BROADCAST,
    DataFrame,
    Decoder,
    encode_poll,
    min_poll_interval_s,
)
from fumsnake_sensors.parameters import LINK_SENSORS_NODE
from fumsnake_sensors.poll_schedule import PollSchedule
from fumsnake_sensors.port_io import write_all
from fumsnake_sensors.raw_cdr import RawCloud, RawRange, RawWrench
from fumsnake_sensors.status_latch import EVENT_NAMES, StatusLatch

NAME = 'link_sensors_node'
_LOG = logging.getLogger(NAME)

_STAMP_RING = 64   # polls whose stamps are remembered (replies to older polls get receive time)
_CLOUD_FIELDS = ('x', 'y', 'z', 'normal_x', 'normal_y', 'normal_z', 'force')


@dataclass(frozen=True)
class LinkSensorsParams:
    robot_config: str
    sensors_config: str
    port: str
    baud: int
    rate_hz: float
    ir_rate_hz: float
    topic_prefix: str
    silent_timeout_s: float
    reconnect_min_s: float
    reconnect_max_s: float
    diagnostics_rate_hz: float
    status_hold_s: float

    @classmethod
    def from_values(cls, values: Mapping[str, object]) -> LinkSensorsParams:
        """From the values :data:`LINK_SENSORS_NODE` validated."""
        return cls(**{spec.name: values[spec.name] for spec in LINK_SENSORS_NODE})

    @property
    def ir_decimation(self) -> int:
        return max(1, round(self.rate_hz / self.ir_rate_hz))


class _Board:
    """Everything the node keeps per link board."""

    def __init__(self, node: Node, prefix: str, config, calibration, ir_decimation: int = 1):
        self.link = calibration.link
        self.address = calibration.address
        self.model = WrenchModel(config, calibration)
        base = f'{prefix}/{self.link}'
        self.wrench_pub = node.create_publisher(WrenchStamped, f'{base}/contact_wrench',
                                                STREAM_QOS)
        self.cloud_pub = node.create_publisher(PointCloud2, f'{base}/cell_forces', STREAM_QOS)
        self.range_pubs = [node.create_publisher(Range, f'{base}/{m.name}', STREAM_QOS)
                           for m in config.ir_sensors]
        self.wrench = WrenchStamped()
        self.wrench.header.frame_id = self.link
        self.cloud = PointCloud2()
        self.cloud.header.frame_id = self.link
        self.cloud.height = 1
        self.cloud.width = len(config.cells)
        self.cloud.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32,
                                        count=1) for i, n in enumerate(_CLOUD_FIELDS)]
        self.cloud.point_step = 4 * len(_CLOUD_FIELDS)
        self.cloud.row_step = self.cloud.point_step * self.cloud.width
        self.cloud.is_dense = True
        self._cloud_values = np.zeros((len(config.cells), len(_CLOUD_FIELDS)), dtype=np.float32)
        self._cloud_values[:, 0:3] = [c.position_m for c in config.cells]
        self._cloud_values[:, 3:6] = [c.direction for c in config.cells]
        self.cloud.data = self._cloud_values.tobytes()
        self.ranges = []
        for m in config.ir_sensors:
            r = Range()
            r.header.frame_id = f'{self.link}_{m.name}'
            r.radiation_type = Range.INFRARED
            r.field_of_view = config.ir_field_of_view_rad
            r.min_range = config.ir_min_range_m
            r.max_range = config.ir_max_range_m
            self.ranges.append(r)
        # fixed-layout messages: serialized once, only stamp and values rewritten per frame
        self._raw_wrench = RawWrench(self.wrench)
        self._raw_cloud = RawCloud(self.cloud)
        self._raw_ranges = [RawRange(r) for r in self.ranges]
        self.ir_decimation = ir_decimation
        self.frames = 0
        self.frames_at_tick = 0
        self.last_frame_monotonic: float | None = None
        self.last_status = 0
        self.latch = StatusLatch()
        self.errors_at_tick = (0, 0)

    def publish(self, frame: DataFrame, stamp, ir_range_m) -> None:
        forces = self.model.cell_forces_n(frame.cells)
        self.wrench_pub.publish(self._raw_wrench.fill(stamp, self.model.wrench(forces).tolist()))
        self._cloud_values[:, 6] = forces
        self.cloud_pub.publish(self._raw_cloud.fill(stamp, self._cloud_values.tobytes()))
        if self.frames % self.ir_decimation:
            return
        for pub, raw_range, raw in zip(self.range_pubs, self._raw_ranges, frame.ir, strict=True):
            pub.publish(raw_range.fill(stamp, ir_range_m(raw)))


class LinkSensorsNode(Node):
    def __init__(self):
        super().__init__(NAME)
        self._schema_params = NodeParameters(self, LINK_SENSORS_NODE)
        self.params = LinkSensorsParams.from_values(self._schema_params.declare())
        self.robot = load_robot_config(self.params.robot_config)
        self.config = load_link_sensors_config(self.params.sensors_config, self.robot)
        try:
            self._boards = {c.address: _Board(self, self.params.topic_prefix, self.config, c,
                                              self.params.ir_decimation)
                            for c in self.config.boards}
        except NameValidationException as exc:
            raise ValueError(f'topic_prefix {self.params.topic_prefix!r}: {exc}') from exc
        self.min_poll_interval_s = min_poll_interval_s(self._boards, self.params.baud)
        # raises ValueError (a clear start error) when rate_hz is more than the slots allow
        PollSchedule(1.0 / self.params.rate_hz, self.min_poll_interval_s, 0.0)
        self._schedule: PollSchedule | None = None
        self._lock = threading.Lock()
        self._decoder = Decoder()
        self._poll_seq = 0
        self._stamps: list = [(None, None)] * _STAMP_RING
        self._unmatched = 0
        self._port_open = False
        self._port_state = 'not opened yet'
        self._reconnects = 0
        self._port_losses = 0
        self._polls = 0
        self._unknown_addresses = 0
        self._tick_monotonic = time.monotonic()
        self._diag = DiagnosticsPublisher(self)
        self._schema_params.guard(apply=self._on_set)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._reader_main, name='link-bus', daemon=True)
        self._thread.start()
        self.create_timer(1.0 / self.params.diagnostics_rate_hz, self._publish_diagnostics)
        self.get_logger().info(
            f'{len(self._boards)} link boards ({", ".join(b.link for b in self._boards.values())}'
            f') on {self.params.port} at {self.params.rate_hz:g} Hz (polls at least '
            f'{1e3 * self.min_poll_interval_s:.3g} ms apart)')

    # --- parameters ---
    def _on_set(self, changes: dict, values: dict) -> None:
        self.params = LinkSensorsParams.from_values(values)

    # --- the reader thread ---
    def _reader_main(self):
        try:
            self._reader_loop()
        except Exception:   # thread top level: log loudly, diagnostics show the port as lost
            if self._stop.is_set() or not self.context.ok():
                return   # shutting down: publishers may already be invalid
            _LOG.exception('link bus reader thread died')
            self.get_logger().error('link bus reader thread died (see log)')
            with self._lock:
                self._port_open = False
                self._port_state = 'reader thread died'

    def _reader_loop(self):
        p = self.params
        backoff = Backoff(p.reconnect_min_s, p.reconnect_max_s)
        period = 1.0 / p.rate_hz
        while not self._stop.is_set():
            try:
                port = self._open(p)
            except LinkPortError as exc:
                if backoff.failures == 0:   # once per outage, not once per retry
                    self.get_logger().error(f'{exc}; retrying with back-off up to '
                                            f'{p.reconnect_max_s:g} s')
                self._set_port(False, str(exc))
                self._stop.wait(backoff.fail())
                continue
            backoff.succeed()
            try:
                self._run_port(port, period)
            except LinkPortError as exc:
                if self._stop.is_set():
                    return
                self.get_logger().warning(f'link bus lost: {exc}; reopening')
                with self._lock:
                    self._port_losses += 1
                self._set_port(False, str(exc))
                self._stop.wait(backoff.fail())
            finally:
                try:
                    port.close()
                except (OSError, serial.SerialException):
                    pass

    def _open(self, p: LinkSensorsParams):
        try:
            port = serial.Serial(p.port, p.baud, timeout=0)   # polls: port_io.write_all
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkPortError(f'cannot open {p.port}: {exc}') from exc
        with self._lock:
            self._decoder.forget()
            self._reconnects += 1
        for board in self._boards.values():
            board.latch.new_session()
        self._set_port(True, f'open at {p.baud} baud')
        if self._reconnects > 1:
            self.get_logger().info(f'link bus {p.port} reopened')
        return port

    def _set_port(self, is_open: bool, state: str):
        with self._lock:
            self._port_open = is_open
            self._port_state = state

    def _run_port(self, port, period: float):
        fd = port.fileno()
        schedule = PollSchedule(period, self.min_poll_interval_s, time.monotonic())
        with self._lock:
            self._schedule = schedule
        clock = self.get_clock()
        ir_range_m = self.config.ir_range_m
        while not self._stop.is_set():
            # the boards sample when the broadcast poll arrives and echo its seq: remember when
            seq = self._poll_seq = (self._poll_seq + 1) & 0xFFFF
            self._stamps[seq % _STAMP_RING] = (seq, clock.now().to_msg())
            write_all(fd, encode_poll(BROADCAST, seq))   # LinkPortError: the port is lost
            # after the write returned: the poll left no later than this, so the next one, not
            # before sent_s + min_poll_interval_s, is at least that far behind it
            sent_s = time.monotonic()
            self._polls += 1
            with self._lock:
                schedule.sent(sent_s)
                next_poll_s = schedule.due()
            while True:
                remaining = next_poll_s - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    break
                try:
                    ready, _, _ = select.select([fd], [], [], remaining)
                    if not ready:
                        continue
                    data = os.read(fd, 4096)
                except OSError as exc:
                    raise LinkPortError(f'read failed: {exc}') from exc
                if not data:
                    raise LinkPortError('port closed (device gone)')
                with self._lock:
                    frames = self._decoder.feed(data)
                for frame in frames:
                    if not isinstance(frame, DataFrame):
                        continue   # our own poll echoed by a half-duplex adapter
                    board = self._boards.get(frame.address)
                    if board is None:
                        self._unknown_addresses += 1
                        continue
                    known_seq, stamp = self._stamps[frame.seq % _STAMP_RING]
                    if known_seq != frame.seq:
                        self._unmatched += 1
                        stamp = clock.now().to_msg()
                    board.publish(frame, stamp, ir_range_m)
                    board.frames += 1
                    now_s = board.last_frame_monotonic = time.monotonic()
                    board.last_status = frame.status
                    board.latch.record(frame.status, now_s=now_s,
                                       stamp_s=stamp.sec + 1e-9 * stamp.nanosec)

    # --- diagnostics ---
    def _publish_diagnostics(self):
        now = time.monotonic()
        dt = max(1e-6, now - self._tick_monotonic)
        self._tick_monotonic = now
        p = self.params
        with self._lock:
            stats = self._decoder.stats
            port_open, port_state = self._port_open, self._port_state
            bus_values = {
                'port': p.port, 'state': port_state, 'polls': self._polls,
                'good_frames': stats.frames, 'crc_errors': stats.crc_errors,
                'bytes_skipped': stats.bytes_skipped, 'resyncs': stats.resyncs,
                'port_opens': self._reconnects, 'port_losses': self._port_losses,
                'unknown_addresses': self._unknown_addresses,
                'unmatched_replies': self._unmatched,
                'min_poll_interval_ms': round(1e3 * self.min_poll_interval_s, 3),
            }
            schedule = self._schedule
            if schedule is not None:
                gap = schedule.shortest_gap_s
                bus_values.update(
                    shortest_poll_gap_ms='none yet' if gap is None else f'{1e3 * gap:.3f}',
                    polls_held_back=schedule.held_back, poll_grid_restarts=schedule.restarts)
            board_counters = {a: stats.board(a) for a in self._boards}
        statuses = [make_status(
            f'{NAME}: bus', hardware_id=p.port, level=OK if port_open else ERROR,
            message='open' if port_open else f'port down: {port_state}', values=bus_values)]
        for address, board in self._boards.items():
            c = board_counters[address]
            rate = (board.frames - board.frames_at_tick) / dt
            board.frames_at_tick = board.frames
            age = None if board.last_frame_monotonic is None else now - board.last_frame_monotonic
            prev = board.errors_at_tick
            board.errors_at_tick = (c.crc_errors, c.lost_frames)
            new_crc, new_lost = c.crc_errors - prev[0], c.lost_frames - prev[1]
            bits = board.latch.snapshot()
            recent = board.latch.recent(now, p.status_hold_s)
            events = ', '.join(f'{name} {age:.1f} s ago ({bits[name].count} in total)'
                               for name, age in recent)
            if not port_open:
                level, message = ERROR, f'bus port down: {port_state}'
            elif age is None or age > p.silent_timeout_s:
                level = ERROR
                message = 'silent: no frame yet' if age is None else f'silent for {age:.1f} s'
            elif new_crc or new_lost or rate < 0.9 * p.rate_hz:
                level = WARN
                message = (f'{rate:.1f} Hz, {new_crc} CRC errors, {new_lost} lost frames in '
                           'the last period')
            elif recent:
                level, message = WARN, f'{rate:.1f} Hz'
            else:
                level, message = OK, f'{rate:.1f} Hz'
            if recent:
                message += f'; status: {events}'
            status_values = {}
            for name in EVENT_NAMES:
                rec = bits[name]
                status_values[f'{name}_count'] = rec.count
                status_values[f'{name}_last_s'] = ('never' if rec.last_stamp_s is None
                                                   else f'{rec.last_stamp_s:.3f}')
            statuses.append(make_status(
                f'{NAME}: {board.link} board', hardware_id=f'linkboard@{address}',
                level=level, message=message,
                values={'address': address, 'frame_rate_hz': rate, 'frames': c.frames,
                        'crc_errors': c.crc_errors, 'lost_frames': c.lost_frames,
                        'duplicates': c.duplicates, 'restarts': c.restarts,
                        'status_flags': board.last_status,
                        'silent_s': 'never heard' if age is None else f'{age:.3f}',
                        **status_values}))
        self._diag.publish(statuses)

    def destroy_node(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        super().destroy_node()


def main(args=None):
    if print_help_if_asked(LINK_SENSORS_NODE, args):
        return 0
    return run_node(LinkSensorsNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
