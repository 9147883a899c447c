"""
``bag play`` streams and reports, ``bag record`` says what it does, outputs honour the umask.

``play`` and ``record`` run in this process here (their own rclpy contexts); ``record`` in a
thread, so that this test's node can publish to it.
"""

import os
import stat
import threading
import time

from hydro_force_control.bag import rosio, storage
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.tools import bag
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
from test_bag import RELIABLE, serialize, short_scenario, write_bag

RELIABLE_10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _chatter_bag(path, n, period_ns=1_000_000):
    w = storage.BagWriter(path)
    w.add_topic('/bag_stream_chatter', 'std_msgs/msg/Float64', [RELIABLE])
    for k in range(n):
        w.write('/bag_stream_chatter', 1_000_000_000 + k * period_ns,
                serialize('std_msgs/msg/Float64', data=float(k)))
    w.close()
    return path


@pytest.mark.ros
def test_play_reads_the_bag_as_it_publishes_it(tmp_path, monkeypatch):
    """At every publish, at most a message or two have been read ahead (no bag in memory)."""
    from rclpy.publisher import Publisher
    path = _chatter_bag(tmp_path / 'long', 3000)
    drawn = [0]
    ahead = []
    read = storage.raw_messages

    def counting(*args, **kwargs):
        for item in read(*args, **kwargs):
            drawn[0] += 1
            yield item
    monkeypatch.setattr(storage, 'raw_messages', counting)
    publish = Publisher.publish

    def watched(self, msg):
        if self.topic_name == '/bag_stream_chatter':
            ahead.append(drawn[0] - len(ahead) - 1)
        return publish(self, msg)
    monkeypatch.setattr(Publisher, 'publish', watched)
    lines = []
    counts = rosio.play(path, rate=10.0, log=lines.append, progress_period=0.05)
    assert counts == {'/bag_stream_chatter': 3000} and len(ahead) == 3000
    assert max(ahead) <= 1, max(ahead)
    # One line when it starts (what, how long), then progress while it plays.
    assert lines[0].startswith(f'bag play: {path}: 3000 messages on 1 topics, 3.0 s')
    progress = [line for line in lines[1:] if 'messages published' in line]
    assert len(progress) >= 3, lines
    assert all(' s into the bag (' in line for line in progress)


@pytest.mark.ros
def test_play_of_a_topic_without_messages_says_so(tmp_path):
    path = _chatter_bag(tmp_path / 'one', 1)
    lines = []
    assert rosio.play(path, topics=['/bag_stream_chatter'], log=lines.append,
                      loop=False)['/bag_stream_chatter'] == 1
    assert lines and 'messages on 1 topics' in lines[0]


def _record_in_thread(output, topics, duration, lines):
    result = {}

    def target():
        result['counts'] = rosio.record(output, topics=topics, duration=duration,
                                        params_node='', log=lines.append, progress_period=0.5)
    thread = threading.Thread(target=target)
    thread.start()
    return thread, result


@pytest.mark.ros
def test_record_names_its_topics_reports_progress_and_the_topics_without_data(ros, tmp_path):
    node = ros.node('bag_stream_talker')
    pub = node.create_publisher(Float64, 'bag_stream_record', RELIABLE_10)
    lines = []
    out = tmp_path / 'rec'
    thread, result = _record_in_thread(out, ['/bag_stream_record', '/bag_stream_nobody'], 6.0,
                                       lines)
    try:
        assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 15.0), lines
        sent = 0
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            pub.publish(Float64(data=float(sent)))
            sent += 1
            ros.spin_for(0.01)
    finally:
        thread.join(timeout=30.0)
    assert not thread.is_alive()
    assert result['counts'] == {'/bag_stream_record': sent}
    assert lines[0].startswith(f'bag record: recording into {out}: /bag_stream_record, '
                               '/bag_stream_nobody')
    assert any(line.startswith('bag record: subscribed to /bag_stream_record '
                               '(std_msgs/msg/Float64, reliable, 1 publisher)') for line in lines)
    assert any('messages on 1 topics' in line and 'msg/s' in line for line in lines), lines
    assert 'bag record: no publisher seen on /bag_stream_nobody' in lines
    assert lines[-1] == f'bag record: wrote {sent} messages into {out}'
    assert not any('warning' in line for line in lines)


@pytest.mark.ros
def test_record_warns_when_it_wrote_an_empty_bag(tmp_path):
    lines = []
    out = tmp_path / 'empty'
    thread, result = _record_in_thread(out, ['/bag_stream_nobody'], 1.0, lines)
    thread.join(timeout=30.0)
    assert result['counts'] == {}
    warnings = [line for line in lines if 'warning' in line]
    assert warnings == [f'bag record: warning: {out} is an empty bag: no message was received '
                        '(no publisher of the topics was seen: is the graph running, on this '
                        'ROS_DOMAIN_ID?)']
    assert (out / 'metadata.yaml').is_file()


@pytest.fixture
def umask_002():
    old = os.umask(0o002)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def test_bags_and_command_outputs_get_the_modes_of_the_umask(tmp_path, umask_002):
    path = _chatter_bag(tmp_path / 'written', 10)
    assert _mode(path) == 0o775
    modes = {p.name: _mode(p) for p in path.iterdir()}
    assert modes == {'written.mcap': 0o664, 'metadata.yaml': 0o664}
    sim = write_bag(tmp_path / 'sim', simulate(short_scenario(duration=1.0)))
    out = tmp_path / 'replayed'
    assert bag.main(['replay', str(sim), '--out', str(out)]) == 0
    assert _mode(out) == 0o775 and _mode(out / 'bag') == 0o775
    assert all(_mode(p) == 0o664 for p in out.rglob('*') if p.is_file())
    assert bag.main(['export', str(sim), '--csv', str(tmp_path / 'x.csv')]) == 0
    assert _mode(tmp_path / 'x.csv') == 0o664
    assert bag.main(['plot', str(sim), '--out', str(tmp_path / 'x.png')]) == 0
    assert _mode(tmp_path / 'x.png') == 0o664
