"""scripts/stack.py finish(): a run whose bag is partial still gets its analysis and ground truth.

The run folder is built by hand (a bag the recorder did not close, the robot file, the mock
bus's goal writes) and finished with the installed ``analyze`` and ``reindex``.
"""

import json
import shutil

from mcap.reader import make_reader
import numpy as np
import pytest

import stack
from support.workspace import REPO

pytestmark = pytest.mark.integration

T0_NS = 1_700_000_000 * 10**9


def write_run(run_dir, *, chunks_kept: int | None):
    """A 3 s bag of 100 Hz joint states, a chunk every 0.5 s; ``chunks_kept``: cut the file
    after that many chunks and half of the next, drop metadata.yaml (a killed recorder)."""
    from rosbags.typesys import Stores, get_typestore

    from fumsnake_runs.bag_writer import BagWriter, TopicInfo

    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = typestore.types
    msgtype = 'sensor_msgs/msg/JointState'
    writer = BagWriter(run_dir / 'bag', fsync=False)
    channel = writer.add_topic(TopicInfo('/joint_states', msgtype),
                               typestore.generate_msgdef(msgtype, ros_version=2)[0])
    for k in range(300):
        if k and k % 50 == 0:
            writer.close_chunk()
        ns = T0_NS + k * 10**7
        msg = types[msgtype](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9),
                frame_id=''),
            name=['joint1_h'], position=np.array([0.01 * k]), velocity=np.zeros(0),
            effort=np.zeros(0))
        writer.write(channel, ns, typestore.serialize_cdr(msg, msgtype))
    writer.close()
    [mcap] = (run_dir / 'bag').glob('*.mcap')
    if chunks_kept is not None:
        with mcap.open('rb') as stream:
            indexes = sorted(make_reader(stream).get_summary().chunk_indexes,
                             key=lambda c: c.chunk_start_offset)
        cut = indexes[chunks_kept].chunk_start_offset + indexes[chunks_kept].chunk_length // 2
        mcap.write_bytes(mcap.read_bytes()[:cut])
        (run_dir / 'bag' / 'metadata.yaml').unlink()
    shutil.copy(REPO / 'config' / 'fumsnake5.yaml', run_dir / 'robot.yaml')
    (run_dir / 'goals.jsonl').write_text(
        json.dumps({'id': 1, 'value': 600, 'accepted': True}) + '\n')
    return mcap


def test_a_partial_bag_is_analysed_reindexed_and_reported(colcon_install, tmp_path, capsys):
    mcap = write_run(tmp_path, chunks_kept=3)
    cut_bytes = mcap.read_bytes()
    assert stack.finish(colcon_install, tmp_path) == 3
    printed = capsys.readouterr()
    assert 'the bag was only partly readable' in printed.err
    assert 'incomplete chunk' in printed.err and 'sim: reindex (exit 3)' in printed.err
    summary = (tmp_path / 'summary.txt').read_text()
    assert 'Bag: PARTIAL' in summary and '/joint_states: read up to 1.49 s' in summary
    assert 'Mock bus ground truth: 1 goal writes' in summary
    assert json.loads((tmp_path / 'summary.json').read_text())['topics']['/joint_states'][
        'count'] == 150
    # the bag is a standard one now; the original bytes are kept
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file()
    assert (tmp_path / 'bag' / f'{mcap.name}.orig').read_bytes() == cut_bytes
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / 'bag') as reader:
        assert reader.message_count == 150


def test_a_complete_bag_finishes_with_status_0(colcon_install, tmp_path, capsys):
    write_run(tmp_path, chunks_kept=None)
    assert stack.finish(colcon_install, tmp_path) == 0
    assert 'Bag: complete' in (tmp_path / 'summary.txt').read_text()


def test_an_unreadable_bag_still_gets_the_ground_truth(colcon_install, tmp_path, capsys):
    mcap = write_run(tmp_path, chunks_kept=None)
    mcap.write_bytes(b'\0' * 100)
    assert stack.finish(colcon_install, tmp_path) == 1
    summary = (tmp_path / 'summary.txt').read_text()
    assert 'not an MCAP file' in summary and 'Mock bus ground truth: 1 goal writes' in summary
    assert 'analysis failed' in capsys.readouterr().err
