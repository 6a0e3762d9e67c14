"""The marker_publisher node through topics: fed a batch run's joint states, contour errors
and task reference by a test node, it publishes one scene per viewer period of sim time,
every marker stamped with the state drawn, the legs ending at that state's hinges (its leg
lengths, 1 um), the error arrow the state's contour error magnified, whichever of the state
and its error comes first; it takes malformed bytes without dying, and refuses bad and
unknown parameters naming them."""

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from ompr_experiments.nodes.marker_publisher import PARAMETER_NAMES, MarkerPublisher
from ompr_kinematics.ros.conversions import task_samples_to_msg
from ompr_kinematics.core.robot_model import AXIS_NAMES, RobotConfigError
from ompr_kinematics.ros.node_runner import UnknownParameterError
from ompr_kinematics.ros.qos import LATCHED
from ompr_msgs.msg import ContourError, TaskReference

STREAM = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)
PERIOD_NS = 1_000_000
NS = 1_000_000_000


@pytest.fixture(scope='module')
def run():
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    params = batch_parameters('arc', 'ff_ccc', '/tmp/ompr_unused', duration=0.3, seed=4)
    data, _ = run_batch_parameters(params, full=True)
    return data


def _stamp(header):
    return header.stamp.sec * NS + header.stamp.nanosec


class Peer:
    """The node under test and a test node playing planner, plant and controller."""

    def __init__(self, context, **parameters):
        self.node = MarkerPublisher(context=context, parameter_overrides=[
            Parameter(name, value=value) for name, value in parameters.items()])
        self.peer = rclpy.create_node('marker_test_peer', context=context)
        self.task_pub = self.peer.create_publisher(TaskReference, '/ompr/task_reference',
                                                   LATCHED)
        self.state_pub = self.peer.create_publisher(JointState, '/joint_states', STREAM)
        self.error_pub = self.peer.create_publisher(ContourError, '/ompr/contour_error', STREAM)
        self.arrays, self.velocity = [], []
        self.peer.create_subscription(MarkerArray, '/ompr/markers', self.arrays.append, STREAM)
        self.peer.create_subscription(Vector3Stamped, '/ompr/velocity_error',
                                      self.velocity.append, STREAM)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)

    def wait_matched(self, spin_until):
        assert spin_until(self.executor, lambda: self.state_pub.get_subscription_count() and
                          self.error_pub.get_subscription_count() and
                          self.node._markers.get_subscription_count(), 10.0)

    def state(self, data, k, spin_until):
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * PERIOD_NS, NS)
        msg.name = list(reversed(AXIS_NAMES))             # any order: the node sorts by name
        msg.position = [float(v) for v in data.position[k][::-1]]
        msg.velocity = [float(v) for v in data.velocity[k][::-1]]
        msg.effort = [float(v) for v in data.effort[k][::-1]]
        received = self.node.received
        self.state_pub.publish(msg)
        assert spin_until(self.executor, lambda: self.node.received > received, 5.0)

    def error(self, data, k, spin_until):
        msg = ContourError()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * PERIOD_NS, NS)
        msg.header.frame_id = 'world'
        msg.step_index = k
        msg.estimator = 'osculating_circle'
        msg.error_world = [float(v) for v in data.error_world[k]]
        msg.error_frenet = [0.0, float(data.error_magnitude[k]), 0.0]   # |eps| = magnitude
        msg.magnitude = float(data.error_magnitude[k])
        msg.curvature_radius = float('inf')
        published = self.node.published
        pending = self.node._pending
        self.error_pub.publish(msg)
        if pending is not None and pending[0] == k * PERIOD_NS:
            assert spin_until(self.executor, lambda: self.node.published > published, 5.0)
        else:
            spin_until(self.executor, lambda: False, 0.02)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


def test_one_scene_per_viewer_period_at_the_hinges_of_the_state(ros_context, spin_until, run):
    peer = Peer(ros_context, rate=50.0)
    try:
        peer.wait_matched(spin_until)
        peer.task_pub.publish(task_samples_to_msg(run.task))
        assert spin_until(peer.executor, lambda: peer.node.scene.has_task, 10.0)
        steps = 120
        for k in range(steps):
            if k % 2:                                    # the error first, then the state
                peer.error(run, k, spin_until)
                peer.state(run, k, spin_until)
            else:
                peer.state(run, k, spin_until)
                peer.error(run, k, spin_until)
        assert spin_until(peer.executor, lambda: len(peer.arrays) == 6 and
                          len(peer.velocity) == 6, 10.0)
    finally:
        peer.close()
    drawn = [_stamp(a.markers[0].header) for a in peer.arrays]
    assert drawn == [k * PERIOD_NS for k in (0, 20, 40, 60, 80, 100)]
    assert drawn == [_stamp(v.header) for v in peer.velocity]
    for array in peer.arrays:
        k = _stamp(array.markers[0].header) // PERIOD_NS
        assert {_stamp(m.header) for m in array.markers} == {k * PERIOD_NS}
        legs = {m.id: m for m in array.markers if m.ns == 'legs'}
        assert sorted(legs) == [1, 2, 3]
        for i, leg in legs.items():
            a, b = (np.array([p.x, p.y, p.z]) for p in leg.points)
            assert abs(np.linalg.norm(b - a) - run.position[k, i - 1]) < 1e-6
        arrow = [m for m in array.markers if m.ns == 'contour_error'][0]
        tail, tip = (np.array([p.x, p.y, p.z]) for p in arrow.points)
        assert np.allclose(tail, run.tool_position[k], atol=1e-9)
        assert np.allclose(tip - tail, 1000.0 * run.error_world[k], atol=1e-9)
        assert [m for m in array.markers if m.ns == 'reference_path']


def test_a_state_whose_error_never_comes_is_drawn_without_it(ros_context, spin_until, run):
    peer = Peer(ros_context)                              # 30 Hz
    try:
        peer.wait_matched(spin_until)
        peer.state(run, 0, spin_until)                    # due, waits for its error
        peer.state_pub.publish(JointState())              # no names: ignored
        peer.state_pub.publish(b'\x00\x01\x00\x00not a joint state')   # raw bytes
        peer.state(run, 1, spin_until)                    # not due
        assert peer.node.published == 0
        peer.state(run, 40, spin_until)                   # due: state 0 drawn without error
        assert spin_until(peer.executor, lambda: len(peer.arrays) == 1, 5.0)
    finally:
        peer.close()
    array = peer.arrays[0]
    assert _stamp(array.markers[0].header) == 0
    assert not [m for m in array.markers if m.ns in ('contour_error', 'tool_trace')]
    assert 'unknown' in [m for m in array.markers if m.ns == 'legend'][0].text


def test_with_wait_for_recorder_states_are_taken_once_both_outputs_are_recorded(
        ros_context, spin_until):
    """The plant starts once /joint_states has its subscribers: with wait_for_recorder the
    marker publisher is not one of them before a recorder has matched both its outputs, so
    no scene of the first states is published to nobody."""
    node = MarkerPublisher(context=ros_context, parameter_overrides=[
        Parameter('wait_for_recorder', value=True)])
    peer = rclpy.create_node('marker_test_plant', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    try:
        states = peer.create_publisher(JointState, '/joint_states', STREAM)
        assert not spin_until(executor, lambda: states.get_subscription_count(), 1.0)
        peer.create_subscription(MarkerArray, '/ompr/markers', lambda _: None, STREAM)
        assert not spin_until(executor, lambda: states.get_subscription_count(), 1.0)
        peer.create_subscription(Vector3Stamped, '/ompr/velocity_error', lambda _: None,
                                 STREAM)
        assert spin_until(executor, lambda: states.get_subscription_count() == 1, 10.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()


@pytest.mark.parametrize('name, value, text', [('rate', 0.0, 'rate'),
                                               ('error_gain', -5.0, 'error_gain'),
                                               ('robot_file', '/no/such/robot.yaml',
                                                'robot.yaml')])
def test_bad_parameters_are_refused_naming_them(ros_context, name, value, text):
    with pytest.raises((ValueError, RobotConfigError)) as caught:
        MarkerPublisher(context=ros_context, parameter_overrides=[Parameter(name, value=value)])
    assert text in str(caught.value)


def test_unknown_parameter_and_the_table(ros_context):
    with pytest.raises(UnknownParameterError, match="'sead'"):
        MarkerPublisher(context=ros_context, parameter_overrides=[Parameter('sead', value=3)])
    node = MarkerPublisher(context=ros_context)
    try:
        declared = set(node._parameters) - {'use_sim_time', 'start_type_description_service'}
        assert declared == set(PARAMETER_NAMES)
        for name in PARAMETER_NAMES:
            descriptor = node.describe_parameter(name)
            assert descriptor.read_only and descriptor.description, name
    finally:
        node.destroy_node()
