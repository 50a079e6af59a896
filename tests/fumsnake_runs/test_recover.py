"""recover: bags left by a dead recorder or damaged on disk are read up to and around the damage.

The bags are written with the ``mcap`` library (an independent writer): two streams, a chunk
closed by hand every 20 messages, so what each chunk holds is known from the construction, and
where each chunk lies is read back with the ``mcap`` library's own summary reader.
"""

import functools
import io
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from fumsnake_runs.bag_scan import BagScan, scan
from fumsnake_runs.errors import UnreadableBag
from fumsnake_runs.rewrite import rewrite_bag

T0_NS = 1_700_000_000 * 10**9
PER_CHUNK = 20
CHUNKS = 10
TOPICS = ('/joint_states', '/camera')


@functools.cache
def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


@functools.cache
def message_bytes(k: int, topic: str) -> bytes:
    """Message k: a JointState whose position is k, or a 2-5 kB CompressedImage."""
    typestore = _typestore()
    types = typestore.types
    ns = T0_NS + k * 10**7
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9),
        frame_id='')
    if topic == '/joint_states':
        msg = types['sensor_msgs/msg/JointState'](
            header=header, name=['joint1_h'], position=np.array([float(k)]),
            velocity=np.zeros(0), effort=np.zeros(0))
    else:
        rng = np.random.default_rng(k)
        msg = types['sensor_msgs/msg/CompressedImage'](
            header=header, format='jpeg',
            data=rng.integers(0, 256, int(rng.integers(2000, 5000)), dtype=np.uint8))
    return typestore.serialize_cdr(msg, msg.__msgtype__)


def schedule():
    """(chunk, k, topic, log time) of every message: message k alternates between topics."""
    return [(k // PER_CHUNK, k, TOPICS[k % 2], T0_NS + k * 10**7)
            for k in range(CHUNKS * PER_CHUNK)]


def write_mcap(*, crcs=True, compression=CompressionType.NONE):
    """The bytes of the file after each chunk (a crash there) and of the closed file."""
    typestore = _typestore()
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=1 << 30, compression=compression, enable_crcs=crcs)
    writer.start(profile='ros2', library='test')
    channels = {}
    for topic, msgtype in zip(TOPICS, ('sensor_msgs/msg/JointState',
                                       'sensor_msgs/msg/CompressedImage'), strict=True):
        schema = writer.register_schema(msgtype, 'ros2msg',
                                        typestore.generate_msgdef(msgtype, ros_version=2)[0]
                                        .encode())
        channels[topic] = writer.register_channel(
            topic, 'cdr', schema, {'offered_qos_profiles': '', 'topic_type_hash': ''})
    after_chunk = []
    for _, k, topic, log_ns in schedule():
        writer.add_message(channels[topic], log_ns, message_bytes(k, topic), log_ns)
        if k % PER_CHUNK == PER_CHUNK - 1:
            writer.flush()
            after_chunk.append(stream.getvalue())
    writer.finish()
    return after_chunk, stream.getvalue()


@pytest.fixture(scope='module')
def files():
    return write_mcap()


def chunk_indexes(closed: bytes):
    """Where each chunk lies, read by the mcap library from the closed file's summary."""
    summary = make_reader(io.BytesIO(closed)).get_summary()
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def bag_with(tmp_path, data: bytes, name='bag') -> Path:
    bag = tmp_path / name
    bag.mkdir()
    (bag / f'{name}_0.mcap').write_bytes(data)
    return bag


def read_all(bag):
    """(topic, log time, bytes) of everything the scan yields, and its recovery."""
    scan_ = BagScan(bag)
    got = [(c.topic, t, data) for c, t, data in scan_.messages()]
    return got, scan_.recovery


def expected(chunks):
    return [(topic, log_ns, message_bytes(k, topic)) for chunk, k, topic, log_ns in schedule()
            if chunk in chunks]


def test_a_closed_file_is_read_whole(tmp_path, files):
    _, closed = files
    got, recovery = read_all(bag_with(tmp_path, closed))
    assert got == expected(range(CHUNKS))
    assert recovery.chunks == CHUNKS
    assert not recovery.losses
    assert recovery.metadata_yaml is False     # no metadata.yaml: the bag is not complete
    assert not recovery.complete
    assert recovery.lost_messages() == {}      # but the file's statistics say nothing is lost
    assert {t.topic: t.expected for t in recovery.topics.values()} == {
        '/joint_states': CHUNKS * PER_CHUNK // 2, '/camera': CHUNKS * PER_CHUNK // 2}


@pytest.mark.parametrize('chunks_on_disk', [1, 4, CHUNKS])
def test_a_recorder_killed_after_a_chunk_loses_nothing_on_disk(tmp_path, files, chunks_on_disk):
    after_chunk, _ = files
    got, recovery = read_all(bag_with(tmp_path, after_chunk[chunks_on_disk - 1]))
    assert got == expected(range(chunks_on_disk))
    assert not recovery.losses
    assert not recovery.closed
    assert recovery.lost_messages() is None    # what the writer still held: unknowable
    line = recovery.error_line()
    assert 'bag_0.mcap was not closed' in line and 'no metadata.yaml' in line
    assert f'read up to byte {len(after_chunk[chunks_on_disk - 1])} of' in line


def test_a_recorder_killed_while_writing_a_chunk_loses_that_chunk_only(tmp_path, files):
    after_chunk, closed = files
    index = chunk_indexes(closed)[6]
    cut = index.chunk_start_offset + index.chunk_length // 2   # half of chunk 6 on disk
    got, recovery = read_all(bag_with(tmp_path, closed[:cut]))
    assert got == expected(range(6))
    [loss] = recovery.losses
    assert (loss.what, loss.offset, loss.length) == (
        'incomplete chunk', index.chunk_start_offset, cut - index.chunk_start_offset)
    assert (loss.start_ns, loss.end_ns) == (index.message_start_time, index.message_end_time)
    assert f'{cut - index.chunk_start_offset} of {index.chunk_length} bytes' in loss.reason
    t0 = T0_NS
    assert '1.20-1.39 s' in loss.text(t0)      # chunk 6: messages 120..139, 10 ms apart


def test_a_damaged_chunk_is_named_and_the_rest_is_read(tmp_path, files):
    _, closed = files
    index = chunk_indexes(closed)[3]
    data = bytearray(closed)
    data[index.chunk_start_offset + index.chunk_length - 100] ^= 0x40   # inside its records
    got, recovery = read_all(bag_with(tmp_path, bytes(data)))
    assert got == expected(set(range(CHUNKS)) - {3})
    [loss] = recovery.losses
    assert loss.what == 'damaged chunk'
    assert loss.offset == index.chunk_start_offset and loss.length == index.chunk_length
    assert loss.reason.startswith('CRC mismatch')
    assert (loss.start_ns, loss.end_ns) == (index.message_start_time, index.message_end_time)
    assert loss.messages == {'/joint_states': PER_CHUNK // 2, '/camera': PER_CHUNK // 2}
    assert recovery.lost_messages() == {'/joint_states': 10, '/camera': 10}
    line = recovery.error_line(T0_NS)
    assert f'damaged chunk in bag_0.mcap at byte {index.chunk_start_offset}' in line
    assert '0.60-0.79 s' in line and 'CRC mismatch' in line
    assert 'Lost: 20 messages on 2 topics' in line


def test_a_damaged_length_field_in_an_unclosed_file_is_passed_by_finding_the_next_chunk(
        tmp_path, files):
    after_chunk, closed = files
    indexes = chunk_indexes(closed)
    data = bytearray(after_chunk[-1])   # no summary: the next chunk must be searched for
    data[indexes[2].chunk_start_offset + 1:indexes[2].chunk_start_offset + 9] = \
        (2**40).to_bytes(8, 'little')
    got, recovery = read_all(bag_with(tmp_path, bytes(data)))
    assert got == expected(set(range(CHUNKS)) - {2})
    [loss] = recovery.losses
    assert loss.what == 'unreadable bytes'
    assert loss.offset == indexes[2].chunk_start_offset
    assert loss.offset + loss.length == indexes[3].chunk_start_offset
    # the lost span: from the last message before it to the first chunk after it
    assert (loss.start_ns, loss.end_ns) == (indexes[1].message_end_time,
                                            indexes[3].message_start_time)


def test_without_crcs_a_chunk_whose_sizes_disagree_is_rejected(tmp_path):
    """rosbag2 writes no chunk CRCs by default: the structure is checked instead."""
    _, closed = write_mcap(crcs=False)
    index = chunk_indexes(closed)[5]
    data = bytearray(closed)
    size_at = index.chunk_start_offset + 9 + 16   # the chunk's uncompressed size field
    size = int.from_bytes(data[size_at:size_at + 8], 'little')
    data[size_at:size_at + 8] = (size - 7).to_bytes(8, 'little')
    got, recovery = read_all(bag_with(tmp_path, bytes(data)))
    assert got == expected(set(range(CHUNKS)) - {5})
    [loss] = recovery.losses
    assert loss.reason == (f'size mismatch: its header says {size - 7} bytes, its records are '
                           f'{size}')


def test_compressed_chunks_are_checked_too(tmp_path):
    after_chunk, closed = write_mcap(compression=CompressionType.ZSTD)
    got, recovery = read_all(bag_with(tmp_path, closed))
    assert got == expected(range(CHUNKS)) and not recovery.losses
    index = chunk_indexes(closed)[1]
    data = bytearray(closed)
    data[index.chunk_start_offset + index.chunk_length - 10] ^= 0xFF
    got, recovery = read_all(bag_with(tmp_path, bytes(data), 'damaged'))
    assert got == expected(set(range(CHUNKS)) - {1})
    assert recovery.losses[0].offset == index.chunk_start_offset


@pytest.mark.parametrize('data', [b'', b'not a bag at all', b'\x89MCAP0\r\n\x01garbage'])
def test_nothing_readable_is_one_error(tmp_path, data):
    with pytest.raises(UnreadableBag, match='not a readable rosbag2'):
        scan(bag_with(tmp_path, data))


def test_no_folder_and_no_storage_file_are_errors(tmp_path):
    with pytest.raises(UnreadableBag, match='no such folder'):
        scan(tmp_path / 'missing')
    with pytest.raises(UnreadableBag, match=r'no metadata.yaml and no \.mcap file'):
        scan(tmp_path)


def test_random_damage_never_lets_a_wrong_message_in_and_never_raises_anything_else(
        tmp_path, files):
    """Seeded damage anywhere in a closed and in an unclosed file: the scan yields only
    messages that were written, byte for byte, or raises UnreadableBag."""
    after_chunk, closed = files
    written = {(topic, log_ns): message_bytes(k, topic) for _, k, topic, log_ns in schedule()}
    rng = np.random.default_rng(17)
    outcomes = {'partial': 0, 'unreadable': 0}
    for trial in range(150):
        data = bytearray(closed if trial % 2 else after_chunk[-2])
        kind = trial % 3
        if kind == 0:       # flip a few bits
            for at in rng.integers(0, len(data), int(rng.integers(1, 6))):
                data[at] ^= 1 << int(rng.integers(0, 8))
        elif kind == 1:     # a run of garbage
            at = int(rng.integers(0, len(data) - 64))
            data[at:at + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
        else:               # cut anywhere
            data = data[:int(rng.integers(0, len(data)))]
        bag = bag_with(tmp_path, bytes(data), f'trial{trial}')
        try:
            got, recovery = read_all(bag)
        except UnreadableBag:
            outcomes['unreadable'] += 1
            continue
        outcomes['partial'] += 1
        for topic, log_ns, payload in got:
            assert written[(topic, log_ns)] == payload
        assert recovery.error_line()   # always says something, whatever the damage
    assert outcomes['partial'] > 100   # most damage leaves most of the file readable


def test_reindex_makes_an_unclosed_bag_standard_and_keeps_the_original(tmp_path, files):
    from rosbags.rosbag2 import Reader

    after_chunk, closed = files
    index = chunk_indexes(closed)[7]
    crashed = closed[:index.chunk_start_offset + 100]
    bag = bag_with(tmp_path, crashed)
    recovery = rewrite_bag(bag)
    assert not recovery.complete and recovery.losses[0].what == 'incomplete chunk'
    assert (bag / 'bag_0.mcap.orig').read_bytes() == crashed
    assert (bag / 'metadata.yaml').is_file()
    want = expected(range(7))
    # rosbags reads it (metadata.yaml, summary), every message intact
    with Reader(bag) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            '/joint_states': 70, '/camera': 70}
        got = sorted((c.topic, t, bytes(raw)) for c, t, raw in reader.messages())
    assert got == sorted(want)
    # so does the mcap library, checking CRCs; and rclpy deserialises what it holds
    with (bag / 'bag_0.mcap').open('rb') as stream:
        positions = [deserialize_message(m.data, JointState).position[0]
                     for _, c, m in make_reader(stream, validate_crcs=True).iter_messages()
                     if c.topic == '/joint_states']
    assert positions == [float(k) for k in range(0, 140, 2)]
    # and the repaired bag is complete now
    assert scan(bag).complete


def test_reindex_of_a_complete_bag_keeps_its_file_and_rebuilds_metadata(tmp_path, files):
    _, closed = files
    bag = bag_with(tmp_path, closed)
    recovery = rewrite_bag(bag)
    assert recovery.metadata_yaml is False and not recovery.losses
    assert (bag / 'bag_0.mcap').read_bytes() == closed
    assert not (bag / 'bag_0.mcap.orig').exists()
    assert scan(bag).complete
