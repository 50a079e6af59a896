"""link_sensors_node: the link boards' load cells and IR rangers as standard ROS 2 data.

A reader thread (``reader_node``, ``reconnecting_reader``: a lost port is reopened with
back-off) owns the serial port: it broadcasts one POLL per cycle (``rate_hz``; never closer to
the previous poll than the boards' reply slots need, ``poll_schedule``), decodes the replies
(``linkboard.Decoder``), stamps them with their poll's time (``poll_schedule.PollStamps``),
calibrates them (``calibration``), publishes, and counts them per board (``board_tally``, which
latches every frame's status bits). The executor only runs the diagnostics timer (levels:
``health``) and parameter callbacks. This module is the ROS adapter around those pure modules.
"""

from __future__ import annotations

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

from fumsnake_description.robot_config import load_robot_config
from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.ros_cdr import RawCloud, RawRange, RawWrench
from fumsnake_nodekit.ros_node import STREAM_QOS, destroyed_if_init_fails, make_status
from fumsnake_sensors.board_tally import BoardTally
from fumsnake_sensors.calibration import WrenchModel, load_link_sensors_config
from fumsnake_sensors.errors import LinkPortError
from fumsnake_sensors.health import Grade, grade_board
from fumsnake_sensors.linkboard import (
    BROADCAST,
    DataFrame,
    Decoder,
    encode_poll,
    min_poll_interval_s,
)
from fumsnake_sensors.parameters import LINK_SENSORS_NODE
from fumsnake_sensors.poll_schedule import PollSchedule, PollStamps
from fumsnake_sensors.port_io import write_all
from fumsnake_sensors.reader_node import ReaderNode, node_main
from fumsnake_sensors.reconnecting_reader import ReaderStatus, ReconnectingReader

NAME = 'link_sensors_node'

_CLOUD_FIELDS = ('x', 'y', 'z', 'normal_x', 'normal_y', 'normal_z', 'force')


class LinkSensorsNodeSettings(LINK_SENSORS_NODE.settings_type('LinkSensorsNodeSettings')):
    """The node's parameters, and the IR decimation they give."""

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
        self.tally = BoardTally()

    def publish(self, frame: DataFrame, stamp, ir_range_m) -> None:
        forces = self.model.cell_forces_n(frame.cells)
        self.wrench_pub.publish(self._raw_wrench.fill(stamp, self.model.wrench(forces).tolist()))
        self._cloud_values[:, 6] = forces
        self.cloud_pub.publish(self._raw_cloud.fill(stamp, self._cloud_values.tobytes()))
        if self.tally.frames % self.ir_decimation:
            return
        for pub, raw_range, raw in zip(self.range_pubs, self._raw_ranges, frame.ir, strict=True):
            pub.publish(raw_range.fill(stamp, ir_range_m(raw)))


class LinkSensorsNode(ReaderNode):
    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NAME, LinkSensorsNodeSettings, **node_kwargs)
        p = self.params
        self.robot = load_robot_config(p.robot_config)
        self.config = load_link_sensors_config(p.sensors_config, self.robot)
        try:
            self._boards = {c.address: _Board(self, p.topic_prefix, self.config, c,
                                              p.ir_decimation)
                            for c in self.config.boards}
        except NameValidationException as exc:
            raise ValueError(f'topic_prefix {p.topic_prefix!r}: {exc}') from exc
        self.min_poll_interval_s = min_poll_interval_s(self._boards, p.baud)
        # raises ValueError (a clear start error) when rate_hz is more than the slots allow
        PollSchedule(1.0 / p.rate_hz, self.min_poll_interval_s, 0.0)
        self._schedule: PollSchedule | None = None
        self._lock = threading.Lock()   # the decoder and the schedule
        self._decoder = Decoder()
        self._stamps = PollStamps()
        self._polls = 0
        self._unknown_addresses = 0
        self.start_reader(self._session, errors=(LinkPortError,), label='link bus',
                          hardware=p.port, thread_name='link-bus', idle_state='not opened yet')
        self.get_logger().info(
            f'{len(self._boards)} link boards ({", ".join(b.link for b in self._boards.values())}'
            f') on {p.port} at {p.rate_hz:g} Hz (polls at least '
            f'{1e3 * self.min_poll_interval_s:.3g} ms apart)')

    # --- the reader thread: one session per open port ---
    def _session(self, reader: ReconnectingReader) -> None:
        p = self.params
        try:
            port = serial.Serial(p.port, p.baud, timeout=0)   # polls: port_io.write_all
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkPortError(f'cannot open {p.port}: {exc}') from exc
        try:
            with self._lock:
                self._decoder.forget()
            for board in self._boards.values():
                board.tally.latch.new_session()
            reader.connected(f'open at {p.baud} baud')
            self._poll(port.fileno(), 1.0 / p.rate_hz, reader.stop)
        finally:
            try:
                port.close()
            except (OSError, serial.SerialException):
                pass

    def _poll(self, fd: int, period: float, stop: threading.Event) -> None:
        schedule = PollSchedule(period, self.min_poll_interval_s, time.monotonic())
        with self._lock:
            self._schedule = schedule
        clock = self.get_clock()
        while not stop.is_set():
            # the boards sample when the broadcast poll arrives and echo its seq: remember when
            seq = self._stamps.next(clock.now().to_msg())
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
                if remaining <= 0 or stop.is_set():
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
                    if isinstance(frame, DataFrame):   # else our poll echoed by a half-duplex
                        self._publish_frame(frame, clock)

    def _publish_frame(self, frame: DataFrame, clock) -> None:
        board = self._boards.get(frame.address)
        if board is None:
            self._unknown_addresses += 1
            return
        stamp = self._stamps.stamp_of(frame.seq)
        if stamp is None:
            stamp = clock.now().to_msg()
        board.publish(frame, stamp, self.config.ir_range_m)
        board.tally.frame(frame.status, now_s=time.monotonic(),
                          stamp_s=stamp.sec + 1e-9 * stamp.nanosec)

    # --- diagnostics ---
    def statuses(self, now: float, dt: float, port: ReaderStatus) -> list:
        p = self.params
        with self._lock:
            stats = self._decoder.stats
            bus_values = {
                'port': p.port, 'state': port.state, 'polls': self._polls,
                'good_frames': stats.frames, 'crc_errors': stats.crc_errors,
                'bytes_skipped': stats.bytes_skipped, 'resyncs': stats.resyncs,
                'port_opens': port.connects, 'port_losses': port.losses,
                'unknown_addresses': self._unknown_addresses,
                'unmatched_replies': self._stamps.unmatched,
                'min_poll_interval_ms': round(1e3 * self.min_poll_interval_s, 3),
            }
            schedule = self._schedule
            if schedule is not None:
                gap = schedule.shortest_gap_s
                bus_values.update(
                    shortest_poll_gap_ms='none yet' if gap is None else f'{1e3 * gap:.3f}',
                    polls_held_back=schedule.held_back, poll_grid_restarts=schedule.restarts)
            board_counters = {a: stats.board(a) for a in self._boards}
        # at start the port has not opened yet: WARN connecting until startup_timeout_s
        opening = not port.connected and port.connects == 0
        level, message = (Level.OK, 'open') if port.connected else (
            self.startup.grade(now, f'the link-board bus on {p.port}', port.state) if opening
            else (Level.ERROR, f'port down: {port.state}'))
        bus_values.update(self.startup.values(now, connecting=opening))
        statuses = [make_status(f'{NAME}: bus', hardware_id=p.port, level=level,
                                message=message, values=bus_values)]
        for address, board in self._boards.items():
            c = board_counters[address]
            period = board.tally.tick(now_s=now, dt_s=dt, crc_errors=c.crc_errors,
                                      lost_frames=c.lost_frames)
            grade = grade_board(
                port_open=port.connected, port_state=port.state, silent_s=period.silent_s,
                silent_timeout_s=p.silent_timeout_s, rate_hz=period.rate_hz,
                expected_rate_hz=p.rate_hz, new_crc_errors=period.new_crc_errors,
                new_lost_frames=period.new_lost_frames,
                events=board.tally.events_text(now, p.status_hold_s))
            age = period.silent_s
            if age is None:   # not heard since the start: WARN connecting until the timeout
                grade = Grade(*self.startup.grade(
                    now, f'the {board.link} board (address {address})', 'no frame'))
            statuses.append(make_status(
                f'{NAME}: {board.link} board', hardware_id=f'linkboard@{address}',
                level=grade.level, message=grade.message,
                values={'address': address, 'frame_rate_hz': period.rate_hz,
                        'frames': c.frames, 'crc_errors': c.crc_errors,
                        'lost_frames': c.lost_frames, 'duplicates': c.duplicates,
                        'restarts': c.restarts, 'status_flags': board.tally.last_status,
                        'silent_s': 'never heard' if age is None else f'{age:.3f}',
                        **board.tally.status_values(),
                        **self.startup.values(now, connecting=age is None)}))
        return statuses


def main(args=None):
    return node_main(LinkSensorsNode, LINK_SENSORS_NODE, args)


if __name__ == '__main__':
    raise SystemExit(main())
