"""The installed recorder executable: SIGTERM/SIGINT close the bag, SIGKILL is repairable,
messages the middleware lost are counted and named."""

import os
import re
import signal
import subprocess

import pytest
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from support import installed_executable, kill_if_running

from ompr_msgs.msg import RunDescription
from sensor_msgs.msg import JointState

from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.core import repair
from ompr_kinematics.ros.qos import LATCHED

STREAM = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
N = 2000


def _start(bag_dir, *parameters):
    command = [str(installed_executable('ompr_experiments', 'recorder')), '--ros-args',
               '-p', 'output:=%s' % bag_dir, '-p', 'chunk_size:=8192',
               '-p', 'snapshot_period:=0.2', '-p', 'strategy:=pid']
    for parameter in parameters:
        command += ['-p', parameter]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=dict(os.environ))


def _message(k):
    msg = JointState()
    msg.header.stamp.sec = k
    msg.name = ['ups1', 'ups2', 'ups3', 'head_psi', 'head_phi']
    msg.position = [k * 1e-3] * 5
    msg.velocity = [float(k)] * 5
    msg.effort = [-float(k)] * 5
    return msg


class _Graph:
    """A publisher of /joint_states and a listener of the recorder's run description."""

    def __init__(self, context, qos=STREAM):
        self.node = Node('recorder_process_test', context=context)
        self.publisher = self.node.create_publisher(JointState, '/joint_states', qos)
        self.descriptions = []
        self.node.create_subscription(RunDescription, '/ompr/run_description',
                                      self.descriptions.append, LATCHED)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def wait_for_recorder(self, spin_until, process, bag_dir):
        """Until the recorder is subscribed and has itself discovered the publisher.

        A publisher may match the recorder's reader before that reader matches the
        publisher; samples sent in between are not delivered (volatile). The recorder lists
        a topic in its metadata snapshot once its side saw the publisher.
        """
        def ready():
            if process.poll() is not None:
                return True
            if self.publisher.get_subscription_count() < 1 or not self.descriptions:
                return False
            try:
                snapshot = bm.BagMetadata.from_yaml(
                    (bag_dir / bm.SNAPSHOT_FILENAME).read_text())
            except (OSError, bm.MetadataError):
                return False
            return any(t.name == '/joint_states' for t in snapshot.topics)

        ok = spin_until(self.executor, ready, 30)
        assert ok and process.poll() is None, 'recorder did not come up: %s' % (
            process.stdout.read() if process.poll() is not None else 'timeout')

    def publish(self, count):
        sent = []
        for k in range(count):
            msg = _message(k)
            self.publisher.publish(msg)
            sent.append(msg)
            if k % 50 == 0:
                self.executor.spin_once(timeout_sec=0)
        # reliable: every sample is in the recorder's reader once acknowledged
        assert self.publisher.wait_for_all_acked(Duration(seconds=30))
        return sent

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def _joint_states(bag_dir):
    with Reader(bag_dir) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        raws = [bytes(raw) for c, _, raw in reader.messages() if c.topic == '/joint_states']
    return counts, [deserialize_message(raw, JointState) for raw in raws]


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT])
def test_stop_signal_closes_a_readable_bag(ros_context, spin_until, tmp_path, signum):
    bag_dir = tmp_path / 'signal_run'
    process = _start(bag_dir)
    graph = _Graph(ros_context)
    try:
        graph.wait_for_recorder(spin_until, process, bag_dir)
        sent = graph.publish(N)
        process.send_signal(signum)
        output, _ = process.communicate(timeout=60)
    finally:
        kill_if_running(process)
        graph.close()
    assert process.returncode == (0 if signum == signal.SIGINT else 143), output
    assert 'Traceback' not in output
    from ompr_experiments.core.recorded_topics import DEFAULT_TOPIC_NAMES
    assert 'recording %d topics to %s' % (len(DEFAULT_TOPIC_NAMES), bag_dir) in output
    assert '%s: stopping' % signal.Signals(signum).name in output
    assert 'closed %s: %d messages' % (bag_dir, N + 1) in output
    assert '/joint_states                %d' % N in output
    counts, received = _joint_states(bag_dir)
    assert counts == {'/joint_states': N, '/ompr/run_description': 1}
    assert received == sent
    metadata = bm.BagMetadata.from_yaml((bag_dir / 'metadata.yaml').read_text())
    assert metadata.message_count == N + 1 and metadata.custom_data['strategy'] == 'pid'
    assert repair.mcap_is_complete(str(bag_dir / 'signal_run_0.mcap'))


def test_killed_recorder_is_repairable(ros_context, spin_until, tmp_path):
    bag_dir = tmp_path / 'killed_run'
    process = _start(bag_dir)
    graph = _Graph(ros_context)
    snapshot = bag_dir / bm.SNAPSHOT_FILENAME

    def snapshot_count():
        try:
            return bm.BagMetadata.from_yaml(snapshot.read_text()).message_count
        except (OSError, bm.MetadataError):
            return -1

    try:
        graph.wait_for_recorder(spin_until, process, bag_dir)
        sent = graph.publish(N)
        # the periodic snapshot flushes the chunk in progress: wait until it covers all
        assert spin_until(graph.executor, lambda: snapshot_count() == N + 1, 30), \
            snapshot_count()
        process.send_signal(signal.SIGKILL)
        process.communicate(timeout=30)
    finally:
        kill_if_running(process)
        graph.close()
    assert process.returncode == -signal.SIGKILL
    mcap_path = bag_dir / 'killed_run_0.mcap'
    assert not repair.mcap_is_complete(str(mcap_path))         # no summary, no footer
    assert not (bag_dir / 'metadata.yaml').exists()           # metadata.yaml: complete bags
    with open(mcap_path, 'rb') as stream:
        assert stream.read(8) == repair.MAGIC
        stream.seek(-8, os.SEEK_END)
        assert stream.read(8) != repair.MAGIC

    tool = subprocess.run([str(installed_executable('ompr_experiments', 'bag_tool')),
                           'repair', str(bag_dir)], capture_output=True, text=True,
                          env=dict(os.environ), timeout=120)
    assert tool.returncode == 0, tool.stderr
    assert 'recovered %d messages' % (N + 1) in tool.stdout
    counts, received = _joint_states(bag_dir)
    assert counts == {'/joint_states': N, '/ompr/run_description': 1}
    assert received == sent
    assert repair.mcap_is_complete(str(mcap_path))
    info = subprocess.run([str(installed_executable('ompr_experiments', 'bag_tool')), 'info',
                           str(bag_dir)], capture_output=True, text=True, timeout=60)
    assert 'Messages:          %d' % (N + 1) in info.stdout


def test_messages_lost_in_the_middleware_are_reported(ros_context, spin_until, tmp_path):
    """A recorder stopped (SIGSTOP) while a writer with a 10-sample history sends 20 000
    samples cannot get most of them back: the bag lacks them, and the recorder says how
    many, per topic, from the middleware's message-lost status (recorded + lost = sent)."""
    bag_dir = tmp_path / 'lost_run'
    sent_count = 20000
    process = _start(bag_dir)
    graph = _Graph(ros_context, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    try:
        graph.wait_for_recorder(spin_until, process, bag_dir)
        process.send_signal(signal.SIGSTOP)
        try:
            for k in range(sent_count):
                graph.publisher.publish(_message(k))
        finally:
            process.send_signal(signal.SIGCONT)
        # acknowledged: the recorder has every sample it can still get, or knows it lost it
        assert graph.publisher.wait_for_all_acked(Duration(seconds=60))
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=60)
    finally:
        kill_if_running(process)
        graph.close()
    assert process.returncode == 0, output
    counts, received = _joint_states(bag_dir)
    recorded = counts['/joint_states']
    lost = re.search(r'/joint_states +(\d+)  \((\d+) lost\)', output)
    assert lost, output[-3000:]
    assert int(lost.group(1)) == recorded
    assert int(lost.group(2)) > 0 and recorded + int(lost.group(2)) == sent_count, output
    assert 'the bag lacks %s message(s) the middleware lost (/joint_states %s)' % (
        lost.group(2), lost.group(2)) in output
    assert 'lost in the middleware' in output
    # what was recorded is intact and in order
    stamps = [m.header.stamp.sec for m in received]
    assert stamps == sorted(stamps) and received[-1] == _message(sent_count - 1)
