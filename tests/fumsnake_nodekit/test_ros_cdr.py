"""Pre-serialized templates deserialize to exactly the message an ordinary publish would send."""

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField, Range

from fumsnake_nodekit.ros_cdr import RawCloud, RawRange, RawWrench

STAMPS = [Time(sec=0, nanosec=0), Time(sec=1797213859, nanosec=752793473),
          Time(sec=2**31 - 1, nanosec=999999999)]


@pytest.mark.parametrize('frame_id', ['link1', 'link10', 'a_long_frame_name_for_alignment'])
def test_wrench(frame_id):
    template = WrenchStamped()
    template.header.frame_id = frame_id
    raw = RawWrench(template)
    rng = np.random.default_rng(1)
    for stamp in STAMPS:
        values = rng.normal(0, 50, 6).tolist()
        msg = deserialize_message(raw.fill(stamp, values), WrenchStamped)
        assert msg.header.stamp == stamp and msg.header.frame_id == frame_id
        w = msg.wrench
        assert [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z] == values
        # the same bytes as the ordinary serializer produces
        expect = WrenchStamped()
        expect.header.frame_id = frame_id
        expect.header.stamp = stamp
        (expect.wrench.force.x, expect.wrench.force.y, expect.wrench.force.z,
         expect.wrench.torque.x, expect.wrench.torque.y, expect.wrench.torque.z) = values
        filled, serialized = raw.fill(stamp, values), serialize_message(expect)
        # the CDR padding before the doubles (after the frame id) is whatever the serializer's
        # buffer held (seen to differ between two serializations of one message, so byte
        # equality failed by chance): every other byte agrees
        pad = padding(frame_id)
        assert len(filled) == len(serialized) and len(pad) < 8
        assert [b for i, b in enumerate(filled) if i not in pad] == \
            [b for i, b in enumerate(serialized) if i not in pad]


def padding(frame_id: str) -> range:
    """The byte offsets of a WrenchStamped's CDR padding: after the encapsulation (4), the
    stamp (8), the string's length (4) and its bytes with the terminating NUL, to the
    doubles' 8-byte alignment (counted from the end of the encapsulation)."""
    end = 4 + 8 + 4 + len(frame_id.encode()) + 1
    return range(end, end + (-(end - 4)) % 8)


@pytest.mark.parametrize('value', [0.0, 0.1234, 0.8, math.inf, -math.inf])
def test_range(value):
    template = Range()
    template.header.frame_id = 'link3_ir7'
    template.radiation_type = Range.INFRARED
    template.field_of_view = 0.1
    template.min_range = 0.1
    template.max_range = 0.8
    msg = deserialize_message(RawRange(template).fill(STAMPS[1], value), Range)
    assert msg.header.stamp == STAMPS[1] and msg.header.frame_id == 'link3_ir7'
    assert msg.range == pytest.approx(value, rel=1e-6) if math.isfinite(value) else \
        msg.range == value
    assert (msg.radiation_type, msg.min_range, msg.max_range) == (
        Range.INFRARED, pytest.approx(0.1), pytest.approx(0.8))


def test_cloud():
    template = PointCloud2()
    template.header.frame_id = 'link2'
    template.height, template.width = 1, 8
    template.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                       for i, n in enumerate('xyzf')]
    template.point_step, template.row_step = 16, 128
    template.data = bytes(128)
    raw = RawCloud(template)
    data = np.arange(32, dtype=np.float32).tobytes()
    msg = deserialize_message(raw.fill(STAMPS[2], data), PointCloud2)
    assert bytes(msg.data) == data and msg.header.stamp == STAMPS[2]
    assert [f.name for f in msg.fields] == list('xyzf') and msg.width == 8
    with pytest.raises(ValueError):
        raw.fill(STAMPS[0], data[:-4])
