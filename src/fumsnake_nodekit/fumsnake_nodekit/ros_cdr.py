"""Fast publishing of fixed-layout messages: serialize once, overwrite only what changes.

ROS adapter code (uses ``rclpy.serialization``). A message whose variable-length parts (frame id,
field list, data length) never change has a fixed CDR layout, so the node serializes a template
once, finds where the changing fields sit, and per frame packs the new values into a copy of the
bytes and hands them to ``Publisher.publish`` (which sends bytes as they are). Subscribers see the
ordinary message type. This halves the publish cost of link_sensors_node
(scripts/bench_sensors.py). Offsets are found, not assumed, and the tests check every template
against ``deserialize_message``.
"""

from __future__ import annotations

import copy
import struct

from rclpy.serialization import serialize_message

#: CDR encapsulation header of little-endian plain CDR (what rmw_fastrtps emits on x86/ARM).
CDR_LE = b'\x00\x01\x00\x00'
#: ``header.stamp`` (int32 sec, uint32 nanosec) is the first field of every stamped message.
STAMP_OFFSET = len(CDR_LE)
_STAMP = struct.Struct('<iI')


def _serialize(msg) -> bytearray:
    raw = serialize_message(msg)
    if raw[:4] != CDR_LE:
        raise ValueError(f'expected little-endian CDR, got encapsulation {raw[:4].hex()}')
    return bytearray(raw)


def _locate(msg, set_sentinel, sentinel: bytes) -> int:
    """Byte offset of a field: serialize a copy with the field set to a sentinel, find it."""
    probe = copy.deepcopy(msg)
    set_sentinel(probe)
    raw = serialize_message(probe)
    index = raw.find(sentinel)
    if index < 0 or raw.find(sentinel, index + 1) >= 0:
        raise ValueError(f'cannot locate a field of {type(msg).__name__} in its serialization')
    return index


class RawStamped:
    """Base: a template with a header stamp."""

    def __init__(self, msg):
        self._buf = _serialize(msg)

    def _stamp(self, stamp) -> None:
        _STAMP.pack_into(self._buf, STAMP_OFFSET, stamp.sec, stamp.nanosec)


class RawWrench(RawStamped):
    """geometry_msgs/WrenchStamped with a fixed frame id: ``fill(stamp, [fx..tz])``."""

    _SENTINEL = 123456.7890625

    def __init__(self, msg):
        super().__init__(msg)

        def mark(m):
            m.wrench.force.x = self._SENTINEL
        self._off = _locate(msg, mark, struct.pack('<d', self._SENTINEL))
        self._pack = struct.Struct('<6d')

    def fill(self, stamp, wrench6) -> bytes:
        self._stamp(stamp)
        self._pack.pack_into(self._buf, self._off, *wrench6)
        return bytes(self._buf)


class RawRange(RawStamped):
    """sensor_msgs/Range with fixed frame id, limits and field of view: ``fill(stamp, r)``."""

    _SENTINEL = 98765.4375

    def __init__(self, msg):
        super().__init__(msg)

        def mark(m):
            m.range = self._SENTINEL
        self._off = _locate(msg, mark, struct.pack('<f', self._SENTINEL))
        self._pack = struct.Struct('<f')

    def fill(self, stamp, range_m: float) -> bytes:
        self._stamp(stamp)
        self._pack.pack_into(self._buf, self._off, range_m)
        return bytes(self._buf)


class RawCloud(RawStamped):
    """sensor_msgs/PointCloud2 with fixed fields and size: ``fill(stamp, data_bytes)``."""

    def __init__(self, msg):
        size = len(msg.data)
        if size < 8:
            raise ValueError('point cloud template needs its full data size')
        super().__init__(msg)
        sentinel = bytes((37 * i + 11) % 251 for i in range(size))

        def mark(m):
            m.data = sentinel
        self._off = _locate(msg, mark, sentinel)
        self._size = size

    def fill(self, stamp, data: bytes) -> bytes:
        if len(data) != self._size:
            raise ValueError(f'point cloud data must be {self._size} bytes, got {len(data)}')
        self._stamp(stamp)
        self._buf[self._off:self._off + self._size] = data
        return bytes(self._buf)
