"""recorder node in-process: a publisher node and the recorder -> a bag with every message."""

import os
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from ompr_msgs.msg import ContourError, Fault, RunDescription, ServoCommand, TaskReference
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.nodes.recorder import Recorder, RecorderError, offered_profile
from ompr_kinematics.ros.qos import FAULT_QOS, LATCHED

STREAM = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
CLOCK = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
N = 300


def _parameters(**values):
    return [Parameter(name, value=value) for name, value in values.items()]


def _joint_state(k):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = k // 1000, (k % 1000) * 1_000_000
    msg.name = ['ups1', 'ups2', 'ups3', 'head_psi', 'head_phi']
    msg.position = [0.1 * k + j for j in range(5)]
    msg.velocity = [float(k)] * 5
    msg.effort = [1000.0 + k] * 5
    return msg


def _servo_command(k):
    msg = ServoCommand()
    msg.step_index = k
    msg.position_reference[:] = [k * 1e-3] * 5
    msg.torque_feedforward[:] = [float(k)] * 5
    return msg


def _task_reference():
    msg = TaskReference()
    msg.path_name = 'arc'
    msg.sample_count = 3
    msg.sample_period = 0.02
    msg.time = [0.0, 0.02, 0.04]
    msg.position = [0.1 * i for i in range(9)]
    return msg


def _read_bag(bag_dir):
    store = get_typestore(Stores.EMPTY)
    with Reader(bag_dir) as reader:
        for connection in reader.connections:
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        counts = {c.topic: c.msgcount for c in reader.connections}
        messages = {}
        for connection, timestamp, raw in reader.messages():
            messages.setdefault(connection.topic, []).append((timestamp, bytes(raw)))
    return counts, messages, store


@pytest.mark.parametrize('capture', ['thread', 'executor'])
def test_records_every_message(ros_context, spin_until, tmp_path, capture):
    source = Node('graph_source', context=ros_context)
    # a latched topic published before the recorder exists: it must still be recorded
    task_pub = source.create_publisher(TaskReference, '/ompr/task_reference', LATCHED)
    task = _task_reference()
    task_pub.publish(task)
    js_pub = source.create_publisher(JointState, '/joint_states', STREAM)
    cmd_pub = source.create_publisher(ServoCommand, '/ompr/servo_command', STREAM)
    clock_pub = source.create_publisher(Clock, '/clock', CLOCK)
    fault_pub = source.create_publisher(Fault, '/ompr/fault', FAULT_QOS)
    # a publisher that never publishes: the topic is in the bag with 0 messages (rosbag2 too)
    quiet_pub = source.create_publisher(ContourError, '/ompr/contour_error', STREAM)

    bag_dir = tmp_path / 'arc_pid'
    recorder = Recorder(context=ros_context, parameter_overrides=_parameters(
        output=str(bag_dir), strategy='pid', path='arc', mode='lockstep', seed=11,
        control_rate=1000.0, parameters_yaml='planner: {path: arc}\n', capture=capture,
        chunk_size=4096, snapshot_period=0.2))
    described = []
    listener = Node('description_listener', context=ros_context)
    listener.create_subscription(RunDescription, '/ompr/run_description', described.append,
                                 LATCHED)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (source, recorder, listener):
        executor.add_node(node)
    try:
        publishers = (js_pub, cmd_pub, clock_pub, fault_pub, quiet_pub, task_pub)
        assert spin_until(executor, lambda: all(p.get_subscription_count() >= 1
                                                for p in publishers) and described, 20)
        published = {'/joint_states': [], '/ompr/servo_command': [], '/clock': []}
        for k in range(N):
            for topic, pub, msg in (('/joint_states', js_pub, _joint_state(k)),
                                    ('/ompr/servo_command', cmd_pub, _servo_command(k)),
                                    ('/clock', clock_pub, Clock())):
                if topic == '/clock':
                    msg.clock.sec, msg.clock.nanosec = 0, k * 1000
                pub.publish(msg)
                published[topic].append(msg)
            if k % 20 == 0:
                executor.spin_once(timeout_sec=0)
        fault = Fault(node='test', severity=Fault.SEVERITY_WARN, code='none', message='test')
        fault_pub.publish(fault)
        counts = recorder.topic_counts
        assert spin_until(executor, lambda: counts()['/joint_states'] == N and
                          counts()['/ompr/servo_command'] == N and
                          counts()['/ompr/fault'] == 1 and
                          counts()['/ompr/task_reference'] == 1, 30), counts()
        spin_until(executor, lambda: counts()['/clock'] == N, 5)   # best effort: usually all
        offers = {topic: (source.get_publishers_info_by_topic(topic))
                  for topic in ('/joint_states', '/ompr/task_reference', '/clock',
                                '/ompr/contour_error')}
        description_info = recorder.get_publishers_info_by_topic('/ompr/run_description')
    finally:
        metadata = recorder.close()
        executor.shutdown()
        for node in (listener, recorder, source):
            node.destroy_node()

    assert sorted(os.listdir(bag_dir)) == ['arc_pid_0.mcap', 'metadata.yaml']
    counts_in_bag, messages, store = _read_bag(bag_dir)
    # every message, in order. The raw bytes are compared through the message they decode
    # to: CDR padding is not initialised by the publisher's serializer, and the wire form
    # of empty float64 sequences differs in alignment from serialize_message's.
    def same(topic, cls, expected):
        got = [raw for _, raw in messages.get(topic, [])]
        assert [deserialize_message(raw, cls) for raw in got] == expected, topic

    same('/joint_states', JointState, published['/joint_states'])
    same('/ompr/servo_command', ServoCommand, published['/ompr/servo_command'])
    clock = [deserialize_message(raw, Clock) for _, raw in messages['/clock']]
    assert clock and all(msg in published['/clock'] for msg in clock)
    same('/ompr/task_reference', TaskReference, [task])
    same('/ompr/fault', Fault, [fault])
    assert counts_in_bag == {'/joint_states': N, '/ompr/servo_command': N, '/clock': len(clock),
                             '/ompr/task_reference': 1, '/ompr/fault': 1,
                             '/ompr/contour_error': 0, '/ompr/run_description': 1}
    types = {'/joint_states': 'sensor_msgs/msg/JointState', '/clock': 'rosgraph_msgs/msg/Clock',
             '/ompr/servo_command': 'ompr_msgs/msg/ServoCommand',
             '/ompr/task_reference': 'ompr_msgs/msg/TaskReference',
             '/ompr/fault': 'ompr_msgs/msg/Fault',
             '/ompr/run_description': 'ompr_msgs/msg/RunDescription'}
    for topic, entries in messages.items():
        times = [t for t, _ in entries]
        assert times == sorted(times), topic
        for _, raw in entries:       # rosbags checks the CDR size strictly
            store.deserialize_cdr(raw, types[topic])
    # metadata: counts, offered QoS and type hash of the real publishers
    on_disk = bm.BagMetadata.from_yaml((bag_dir / 'metadata.yaml').read_text())
    assert on_disk.to_dict() == metadata.to_dict()
    assert {t.name: t.message_count for t in on_disk.topics} == counts_in_bag
    for topic, infos in offers.items():
        recorded = on_disk.topic(topic)
        assert recorded.offered_qos_profiles == [offered_profile(i.qos_profile) for i in infos]
        assert recorded.type_description_hash == str(infos[0].topic_type_hash)
        assert recorded.type_description_hash.startswith('RIHS01_')
    assert on_disk.topic('/ompr/task_reference').offered_qos_profiles[0].durability == \
        'transient_local'
    assert on_disk.topic('/clock').offered_qos_profiles[0].reliability == 'best_effort'
    assert on_disk.topic('/ompr/run_description').offered_qos_profiles == \
        [offered_profile(i.qos_profile) for i in description_info]
    custom = dict(on_disk.custom_data)
    wall_start = int(custom.pop('start_wall_time_ns'))         # header stamps are sim time
    assert abs(wall_start - time.time_ns()) < 3600e9
    assert custom == {'run_id': 'arc_pid', 'strategy': 'pid', 'path': 'arc',
                      'mode': 'lockstep', 'seed': '11', 'control_rate': '1000.0',
                      'recorder': 'ompr_experiments recorder'}
    # the run description: the published (latched) one is the stored one
    (_, raw), = messages['/ompr/run_description']
    assert deserialize_message(raw, RunDescription) == described[0]
    stored = store.deserialize_cdr(raw, 'ompr_msgs/msg/RunDescription')
    assert (stored.run_id, stored.strategy, stored.path, stored.mode, stored.seed,
            stored.control_rate, stored.parameters_yaml) == (
        'arc_pid', 'pid', 'arc', 'lockstep', 11, 1000.0, 'planner: {path: arc}\n')
    assert 'python:' in stored.versions_yaml and 'rclpy:' in stored.versions_yaml


def test_topic_outside_the_table_is_recorded_when_it_appears(ros_context, spin_until,
                                                             tmp_path):
    recorder = Recorder(context=ros_context, parameter_overrides=_parameters(
        output=str(tmp_path / 'extra'), topics=['/joint_states', '/custom/chatter']))
    source = Node('late_source', context=ros_context)
    pub = source.create_publisher(String, '/custom/chatter', STREAM)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(recorder)
    executor.add_node(source)
    try:
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20)
        for k in range(25):
            pub.publish(String(data='hello %d' % k))
        assert spin_until(executor, lambda: recorder.topic_counts().get('/custom/chatter') == 25,
                          20)
    finally:
        metadata = recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()
    topic = metadata.topic('/custom/chatter')
    assert topic.type == 'std_msgs/msg/String' and topic.message_count == 25
    counts, messages, store = _read_bag(tmp_path / 'extra')
    assert [store.deserialize_cdr(raw, 'std_msgs/msg/String').data
            for _, raw in messages['/custom/chatter']] == ['hello %d' % k for k in range(25)]


def test_refuses_a_non_empty_output(ros_context, tmp_path):
    used = tmp_path / 'used'
    used.mkdir()
    (used / 'keep.txt').write_text('precious')
    with pytest.raises(RecorderError, match='already exists and is not empty'):
        Recorder(context=ros_context, parameter_overrides=_parameters(output=str(used)))
    assert os.listdir(used) == ['keep.txt']


@pytest.mark.parametrize('overrides, message', [
    ({'capture': 'polling'}, "capture of node recorder: 'polling' is not one of thread, "
                             "executor"),
    ({'robot_file': '/no/such/robot.yaml'}, 'cannot read robot file /no/such/robot.yaml'),
])
def test_bad_parameters(ros_context, tmp_path, overrides, message):
    with pytest.raises(RecorderError, match=message):
        Recorder(context=ros_context,
                 parameter_overrides=_parameters(output=str(tmp_path / 'bad'), **overrides))
    assert not (tmp_path / 'bad').exists()


def test_parameters_are_described_and_read_only(ros_context, tmp_path):
    recorder = Recorder(context=ros_context,
                        parameter_overrides=_parameters(output=str(tmp_path / 'described')))
    try:
        for name in ('output', 'topics', 'strategy', 'path', 'robot_file', 'gains_file', 'seed',
                     'parameters_yaml', 'chunk_size', 'snapshot_period'):
            descriptor = recorder.describe_parameter(name)
            assert descriptor.description and descriptor.read_only, name
        result = recorder.set_parameters([Parameter('chunk_size', value=5000)])[0]
        assert not result.successful
    finally:
        recorder.destroy_node()
    assert rclpy.ok(context=ros_context)


def test_use_sim_time_stamps_receive_time_with_the_node_clock(ros_context, spin_until,
                                                              tmp_path):
    """rosbag2's rule: with use_sim_time the receive (log) time is the node's clock."""
    recorder = Recorder(context=ros_context, parameter_overrides=_parameters(
        output=str(tmp_path / 'sim'), topics=['/joint_states'], use_sim_time=True))
    source = Node('sim_source', context=ros_context)
    clock_pub = source.create_publisher(Clock, '/clock', CLOCK)
    pub = source.create_publisher(JointState, '/joint_states', STREAM)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(recorder)
    executor.add_node(source)
    sim = Clock()
    sim.clock.sec = 1234

    def clock_reached():
        clock_pub.publish(sim)
        return recorder.get_clock().now().nanoseconds >= 1234 * 10 ** 9

    try:
        assert spin_until(executor, clock_reached, 20)
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20)
        pub.publish(_joint_state(1))
        assert spin_until(executor, lambda: recorder.topic_counts()['/joint_states'] == 1, 20)
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()
    _, messages, _ = _read_bag(tmp_path / 'sim')
    (log_time, _), = messages['/joint_states']
    assert 1234 * 10 ** 9 <= log_time < 1235 * 10 ** 9
