"""Who may command (command_sources: the decisions from the publishers on the topic, the
publication rate; ros_command_sources.CommandSourceFilter: on a real subscription, nodes of one
context)."""

import time

import pytest
import rclpy
from std_msgs.msg import String

from fumsnake_nodekit import ros_command_sources
from fumsnake_nodekit.command_sources import (
    UNNAMED,
    CommandPublisher,
    CommandSources,
    PublicationRate,
    check_sources,
    message_gid,
    only_discovery,
)
from fumsnake_nodekit.ros_command_sources import DISCOVERY_GRACE_S, CommandSourceFilter
from fumsnake_nodekit.ros_node import STREAM_QOS
from support.rclpy_helpers import Spinner, ros_context
from support.workspace import wait_for

GAIT = CommandPublisher(node='/gait_node', gid=b'g' * 16, reaches=True)
ROGUE = CommandPublisher(node='/_ros2cli_1234', gid=b'r' * 16, reaches=True)


@pytest.mark.parametrize('allowed, node, expected', [
    (['gait_node'], '/gait_node', True),
    (['gait_node'], '/robot2/gait_node', True),        # a bare name: any namespace
    (['/gait_node'], '/robot2/gait_node', False),      # a full name: exactly that node
    (['/robot2/gait_node'], '/robot2/gait_node', True),
    (['gait_node'], '/gait_node_2', False),
    (['gait_node', 'teleop'], '/teleop', True),
    (['gait_node'], '', False),                        # not yet named by discovery
    (['gait_node'], '/_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_', False),
    (['*'], '/anything', True),
    (['*'], '', True),
])
def test_allows(allowed, node, expected):
    assert CommandSources(allowed).allows(node) is expected


@pytest.mark.parametrize('bad, match', [
    ([], 'empty'), (['*', 'gait_node'], 'alone'), ([''], 'not a node name'),
    (['gait node'], 'not a node name'), (['/ns//gait'], 'not a node name'),
    (['2gait'], 'not a node name'),
])
def test_check_sources_refuses(bad, match):
    with pytest.raises(ValueError, match=match):
        check_sources(bad)


def test_one_foreign_publisher_makes_every_command_suspect():
    sources = CommandSources(['gait_node'])
    sources.update([GAIT], matched=1)
    assert sources.judge(None) is None
    sources.update([GAIT, ROGUE], matched=2)
    assert sources.judge(None) == ('/_ros2cli_1234', True)  # without the sender: all refused
    # a publisher whose QoS cannot reach the subscription cannot deliver: not counted
    sources.update([GAIT, CommandPublisher('/_ros2cli_1234', b'r' * 16, reaches=False)], 1)
    assert sources.judge(None) is None


def test_a_matched_publisher_the_graph_does_not_show_yet_blocks():
    sources = CommandSources(['gait_node'])
    sources.update([GAIT], matched=2)
    source, topic_wide = sources.judge(None)
    assert topic_wide and 'not yet in the ROS graph' in source and not sources.settled


@pytest.mark.parametrize('reason, expected', [
    (UNNAMED, True),
    ('1 publisher(s) not yet in the ROS graph', True),
    (f'{UNNAMED}, 2 publisher(s) not yet in the ROS graph', True),
    ('/intruder', False),
    (f'/intruder, {UNNAMED}', False),     # a named foreign publisher among them: not a start
    ('a flood of ~900 commands/s (above max_command_rate_hz 200)', False),
    ('', False),
])
def test_only_discovery(reason, expected):
    assert only_discovery(reason) is expected


def test_refusals_for_want_of_discovery_warn_for_the_grace_then_are_an_error(monkeypatch):
    """A publisher matched but not yet named (the stack's start): its refused commands are
    WARN 'waiting for discovery' for DISCOVERY_GRACE_S from the first, ERROR after; a refusal
    for a real reason is an ERROR at once; a status with nothing refused starts afresh."""
    with ros_context() as context:
        listener = rclpy.create_node('grace_listener', context=context)
        filt = CommandSourceFilter(listener, '/test_grace', STREAM_QOS, ['gait_node'])
        filt.attach(lambda: listener.create_subscription(String, '/test_grace',
                                                         lambda msg: None, STREAM_QOS))
        clock = [1000.0]
        monkeypatch.setattr(ros_command_sources.time, 'monotonic', lambda: clock[0])
        reason = [UNNAMED]
        monkeypatch.setattr(filt, '_judge', lambda info, now_s: (reason[0], False))

        def refused_then_status(after_s: float):
            clock[0] += after_s
            assert filt.refusal(None) == (reason[0], False)
            return filt.status('grace_listener')

        status = refused_then_status(0.0)
        assert status.level == b'\x01' and 'waiting for discovery' in status.message
        assert refused_then_status(DISCOVERY_GRACE_S - 0.1).level == b'\x01'
        status = refused_then_status(0.2)
        assert status.level == b'\x02' and UNNAMED in status.message
        clock[0] += 1.0
        assert filt.status('grace_listener').level == b'\x00'   # nothing refused: afresh
        assert refused_then_status(0.5).level == b'\x01'
        reason[0] = '/intruder'
        status = refused_then_status(0.1)
        assert status.level == b'\x02' and '/intruder' in status.message
        listener.destroy_node()


def test_with_the_senders_gid_only_its_commands_are_refused():
    sources = CommandSources(['gait_node'])
    sources.update([GAIT, ROGUE], matched=2)
    assert sources.judge(GAIT.gid) is None
    assert sources.judge(ROGUE.gid) == ('/_ros2cli_1234', False)
    assert sources.judge(b'x' * 16) == ('/_ros2cli_1234', True)  # unknown sender: topic-wide


def test_any_source():
    sources = CommandSources(['*'])
    sources.update([GAIT, ROGUE], matched=3)
    assert sources.judge(None) is None


@pytest.mark.parametrize('info, gid', [
    ({'source_timestamp': 1}, None),                                 # rclpy 7.1
    ({'publisher_gid': [1, 2, 3]}, b'\x01\x02\x03'),
    ({'publisher_gid': {'data': b'\x07' * 16}}, b'\x07' * 16),
    (None, None),
])
def test_message_gid(info, gid):
    assert message_gid(info) == gid


def test_the_filter_on_a_subscription():
    """In one context: commands from 'gait_node' are taken; while 'intruder' publishes too,
    every one is refused and the status names it (ERROR); a second gait_node is reported
    (WARN); when they are gone, commands are taken again."""
    with ros_context() as context:
        listener = rclpy.create_node('listener', context=context)
        verdicts = []
        filt = CommandSourceFilter(listener, '/test_commands', STREAM_QOS, ['gait_node'])
        filt.attach(lambda: listener.create_subscription(
            String, '/test_commands', lambda msg, info: verdicts.append(filt.refusal(info)),
            STREAM_QOS))
        gait = rclpy.create_node('gait_node', context=context)
        gait_pub = gait.create_publisher(String, '/test_commands', STREAM_QOS)
        with Spinner(context, listener, gait):
            def publish_and_judge():
                verdicts.clear()
                gait_pub.publish(String(data='q'))
                assert wait_for(lambda: verdicts, 5.0)
                return verdicts[-1]
            assert wait_for(lambda: filt.subscription.get_publisher_count() == 1, 5.0)
            assert publish_and_judge() is None
            status = filt.status('listener')
            assert status.level == b'\x00' and status.message == 'commanded by /gait_node'

            intruder = rclpy.create_node('intruder', context=context)
            intruder.create_publisher(String, '/test_commands', STREAM_QOS)
            assert wait_for(lambda: filt.subscription.get_publisher_count() == 2, 5.0)
            time.sleep(0.1)
            assert publish_and_judge() == ('/intruder', True)
            status = filt.status('listener')
            assert status.level == b'\x02' and '/intruder' in status.message
            assert filt.refused == 1 and filt.last_refused == '/intruder'
            intruder.destroy_node()

            twin = rclpy.create_node('gait_node', context=context, namespace='/second')
            twin.create_publisher(String, '/test_commands', STREAM_QOS)
            assert wait_for(lambda: filt.subscription.get_publisher_count() == 2, 5.0)
            time.sleep(0.1)
            assert publish_and_judge() is None
            status = filt.status('listener')
            assert status.level == b'\x01'
            assert status.message.startswith('2 publishers') and '/second/gait_node' in \
                status.message
            # the twin replaced by an intruder between two commands: the count stays 2, the
            # change is seen at the next command all the same (not SOURCES_REFRESH_S later)
            twin.destroy_node()
            intruder = rclpy.create_node('intruder', context=context)
            intruder.create_publisher(String, '/test_commands', STREAM_QOS)
            assert wait_for(lambda: {n for n, _ in listener.get_node_names_and_namespaces()}
                            >= {'intruder'}, 5.0)
            assert wait_for(lambda: filt.subscription.get_publisher_count() == 2, 5.0)
            assert publish_and_judge() == ('/intruder', True)
            intruder.destroy_node()
            assert wait_for(lambda: filt.subscription.get_publisher_count() == 1, 5.0)
            assert publish_and_judge() is None
        gait.destroy_node()
        listener.destroy_node()


def test_the_filter_unsubscribes_while_a_refused_publisher_is_there():
    """pause=True: while 'intruder' publishes on the topic the subscription is destroyed (a
    flood of its commands never reaches the node), on_block names it; when it is gone the
    subscription is back and on_clear is called."""
    with ros_context() as context:
        listener = rclpy.create_node('listener', context=context)
        got, events = [], []
        filt = CommandSourceFilter(listener, '/test_commands', STREAM_QOS, ['gait_node'])
        filt.attach(lambda: listener.create_subscription(
            String, '/test_commands',
            lambda msg, info: got.append(msg.data) if filt.refusal(info) is None else None,
            STREAM_QOS), pause=True, on_block=lambda s: events.append(('block', s)),
            on_clear=lambda: events.append(('clear',)))
        gait = rclpy.create_node('gait_node', context=context)
        gait_pub = gait.create_publisher(String, '/test_commands', STREAM_QOS)
        with Spinner(context, listener, gait):
            assert wait_for(lambda: filt.subscription.get_publisher_count() == 1, 5.0)
            gait_pub.publish(String(data='a'))
            assert wait_for(lambda: got == ['a'], 5.0)
            intruder = rclpy.create_node('intruder', context=context)
            intruder.create_publisher(String, '/test_commands', STREAM_QOS)
            assert wait_for(lambda: filt.paused, 2.0)
            assert filt.subscription is None and events == [('block', '/intruder')]
            assert listener.count_subscribers('/test_commands') == 0
            gait_pub.publish(String(data='b'))
            status = filt.status('listener')
            assert status.level == b'\x02' and 'unsubscribed' in status.message
            intruder.destroy_node()
            assert wait_for(lambda: not filt.paused, 2.0)
            assert events == [('block', '/intruder'), ('clear',)]
            assert wait_for(lambda: filt.subscription.get_publisher_count() == 1, 5.0)
            gait_pub.publish(String(data='c'))
            assert wait_for(lambda: got == ['a', 'c'], 5.0)  # 'b' never arrived
            assert filt.pauses == 1
        gait.destroy_node()
        listener.destroy_node()


def test_publication_rate_counts_what_was_published_not_what_was_taken():
    """A writer at 25 kHz of which the reader takes every 50th (KEEP_LAST overwriting), beside
    a 100 Hz gait: ~25 kHz. Two 100 Hz writers interleaved: ~100 Hz. One at 100 Hz: 100."""
    flood = PublicationRate()
    t_ns, gait_seq = 10**12, 5000
    for k in range(200):
        if k % 10 == 0:   # a gait message now and then
            gait_seq += 1
            flood.add(gait_seq, t_ns - 3_000_000)
        flood.add(1 + 50 * k, t_ns)
        t_ns += 2_000_000  # 50 published per 2 ms
    assert flood.rate_hz() == pytest.approx(25_000, rel=0.01)
    two = PublicationRate()
    for k in range(100):
        two.add(1000 + k, 10**12 + k * 10_000_000)            # writer A
        two.add(90_000 + k, 10**12 + k * 10_000_000 + 4_000_000)  # writer B, offset
    assert two.rate_hz() == pytest.approx(100.0, rel=0.01)
    one = PublicationRate()
    assert one.rate_hz() == 0.0
    for k in range(40):
        one.add(k + 1, k * 10_000_000)
    assert one.rate_hz() == pytest.approx(100.0)
