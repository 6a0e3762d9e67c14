"""The hot-path wire images and readers (ompr_kinematics.ros.wire, the plant's StateImages)
against rclpy's own serializer and an independent CDR reader (rosbags)."""

import math
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from ompr_kinematics.core.frames import quaternion_from_matrix
from ompr_kinematics.core.robot_model import AXIS_NAMES
from ompr_kinematics.ros.wire import (STAMP_FIELDS, CdrError, JointStateReader, MessageImage,
                                  read_contour_error_world, read_joint_state, read_pose_position,
                                  read_servo_command, read_twist_linear)
from ompr_msgs.msg import ContourError, ServoCommand
from ompr_sim_plant.conversions import StateImages, read_servo_command_bytes
from ompr_sim_plant.core.plant import PlantState

from support import REPO



@pytest.fixture(scope='module')
def typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    folder = REPO / 'ompr_ws' / 'src' / 'ompr_msgs' / 'msg'
    for name in ('ServoCommand', 'ContourError'):
        store.register(get_types_from_msg(Path(folder / (name + '.msg')).read_text(),
                                          'ompr_msgs/msg/' + name))
    return store


def _joint_state(names, frame_id=''):
    msg = JointState()
    msg.header.frame_id = frame_id
    msg.name = list(names)
    n = len(names)
    msg.position, msg.velocity, msg.effort = [0.0] * n, [0.0] * n, [0.0] * n
    return msg


def test_joint_state_image_is_the_message_for_rclpy_and_rosbags(typestore):
    image = MessageImage(_joint_state(AXIS_NAMES), serialize_message, dict(
        STAMP_FIELDS, position=('position', 'f8', 5), velocity=('velocity', 'f8', 5),
        effort=('effort', 'f8', 5)))
    assert not image.fields['position'].any()             # fields start at zero
    image.fields['sec'][0] = 12
    image.fields['nanosec'][0] = 345_000_000
    image.fields['position'][:] = [0.6, 0.61, 0.62, 0.1, -0.2]
    image.fields['velocity'][:] = [1e-3, -2e-3, 3e-3, math.inf, -0.5]
    image.fields['effort'][:] = [346.9, -359.6, -359.6, 1.5, 2.5]
    data = image.to_bytes()
    msg = deserialize_message(data, JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 345_000_000)
    assert list(msg.name) == list(AXIS_NAMES)
    assert list(msg.position) == [0.6, 0.61, 0.62, 0.1, -0.2]
    assert list(msg.velocity) == [1e-3, -2e-3, 3e-3, math.inf, -0.5]
    other = typestore.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
    assert list(other.effort) == [346.9, -359.6, -359.6, 1.5, 2.5]
    assert other.header.stamp.nanosec == 345_000_000
    image.fields['position'][0] = 7.0                      # in place, again
    assert deserialize_message(image.to_bytes(), JointState).position[0] == 7.0


def test_consecutive_scalar_fields_and_layout_errors():
    pose = PoseStamped()
    pose.header.frame_id = 'world'
    paths = tuple('pose.position.' + c for c in 'xyz') + tuple(
        'pose.orientation.' + c for c in 'xyzw')
    image = MessageImage(pose, serialize_message, {'pose': (paths, 'f8', 7)})
    image.fields['pose'][:] = np.arange(1.0, 8.0)
    msg = deserialize_message(image.to_bytes(), PoseStamped)
    assert (msg.pose.position.z, msg.pose.orientation.w) == (3.0, 7.0)
    assert msg.header.frame_id == 'world'
    with pytest.raises(ValueError, match='not consecutive'):     # y is between x and z
        MessageImage(PoseStamped(), serialize_message,
                     {'a': (('pose.position.x', 'pose.position.z'), 'f8', 2)})
    with pytest.raises(ValueError, match='has 0 values, not 5'):
        MessageImage(JointState(), serialize_message, {'p': ('position', 'f8', 5)})
    with pytest.raises(ValueError, match='fewer than 4 bytes'):
        MessageImage(ServoCommand(), serialize_message, {'mode': ('mode', 'u1', 1)})


@pytest.mark.parametrize('frame_id', ['', 'w', 'wor', 'world', 'base_link_7'])
def test_joint_state_reader_matches_rclpy_for_any_alignment(frame_id):
    rng = np.random.default_rng(len(frame_id))
    reader = JointStateReader()
    for names in (AXIS_NAMES, ['a'], ['joint_%d' % i for i in range(7)], []):
        msg = _joint_state(names, frame_id)
        n = len(names)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1797444384, 999_999_999
        msg.position = rng.normal(size=n).tolist()
        msg.velocity = rng.normal(size=n).tolist()
        msg.effort = rng.normal(size=max(0, n - 1)).tolist()      # a shorter sequence
        for _ in range(2):                                    # decoded, then from the cache
            view = reader(serialize_message(msg))
            assert view.header.frame_id == frame_id
            assert (view.header.stamp.sec, view.header.stamp.nanosec) == \
                (1797444384, 999_999_999)
            assert view.name == list(names)
            assert view.position.tolist() == list(msg.position)
            assert view.velocity.tolist() == list(msg.velocity)
            assert view.effort.tolist() == list(msg.effort)


@pytest.mark.parametrize('frame_id', ['', 'w', 'wo', 'wor', 'worl', 'world', 'world_frame'])
def test_servo_command_reader_matches_rclpy(frame_id):
    msg = ServoCommand()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec = 3
    msg.step_index = 2 ** 40 + 17
    msg.mode = ServoCommand.MODE_HOLD
    msg.position_reference[:] = [0.6, 0.61, 0.62, 0.1, 0.2]
    msg.compensation[:] = [1e-6, -1e-6, 2e-6, 0.0, 0.0]
    msg.velocity_feedforward[:] = [0.01, 0.02, 0.03, 0.04, float('nan')]
    msg.torque_feedforward[:] = [1500.0, 1600.0, 1700.0, 1.0, 2.0]
    view = read_servo_command(serialize_message(msg))
    assert view.header.frame_id == frame_id and view.header.stamp.sec == 3
    assert view.step_index == 2 ** 40 + 17 and view.mode == ServoCommand.MODE_HOLD
    assert view.position_reference.tolist() == [0.6, 0.61, 0.62, 0.1, 0.2]
    assert view.compensation.tolist() == [1e-6, -1e-6, 2e-6, 0.0, 0.0]
    assert math.isnan(view.velocity_feedforward[4])
    assert view.torque_feedforward.tolist() == [1500.0, 1600.0, 1700.0, 1.0, 2.0]


def test_readers_refuse_what_they_do_not_parse():
    good = serialize_message(_joint_state(AXIS_NAMES, 'world'))
    with pytest.raises(CdrError, match='not little-endian CDR'):
        read_joint_state(b'\x00\x00\x00\x00' + good[4:])          # big endian
    with pytest.raises(CdrError):
        read_joint_state(good[:40])                               # truncated in the names
    with pytest.raises(CdrError, match='does not fit'):
        read_joint_state(good[:-8])                               # truncated in the doubles
    broken = bytearray(good)
    broken[12:16] = (1000).to_bytes(4, 'little')                   # frame_id length
    with pytest.raises(CdrError, match='bad string'):
        read_joint_state(bytes(broken))
    with pytest.raises(CdrError):
        read_servo_command(serialize_message(ServoCommand())[:-4])
    # the plant's entry point falls back to rclpy for what the fast reader refuses
    command = ServoCommand()
    command.step_index = 9
    big_endian_free = serialize_message(command)
    assert read_servo_command_bytes(big_endian_free).step_index == 9


def test_plant_state_images_carry_the_state(typestore):
    images = StateImages(serialize_message, AXIS_NAMES)
    state = PlantState()
    state.step_index = 1234
    state.position = np.array([0.6, 0.61, 0.62, 0.1, 0.2])
    state.velocity = np.array([1e-3, 2e-3, 3e-3, 4e-3, 5e-3])
    state.effort = np.array([346.9, -359.6, -359.6, 1.0, 2.0])
    state.tool_position[:] = [0.01, -0.02, -0.9]
    rotation = Rotation.from_euler('xyz', [0.1, -0.2, 0.3])
    state.tool_rotation[:] = rotation.as_matrix()
    state.tool_velocity[:] = [0.035, 0.0, -0.001]
    state.tool_angular_velocity[:] = [0.0, 0.01, 0.02]
    images.fill(state, 1_000_000)
    joint = deserialize_message(images.joint.to_bytes(), JointState)
    assert (joint.header.stamp.sec, joint.header.stamp.nanosec) == (1, 234_000_000)
    assert list(joint.effort) == state.effort.tolist()
    pose = typestore.deserialize_cdr(images.pose.to_bytes(), 'geometry_msgs/msg/PoseStamped')
    assert pose.header.frame_id == 'world' and pose.header.stamp.nanosec == 234_000_000
    p, o = pose.pose.position, pose.pose.orientation
    assert [p.x, p.y, p.z] == [0.01, -0.02, -0.9]
    q = np.array([o.x, o.y, o.z, o.w])
    assert np.allclose(q * np.sign(q[3]), rotation.as_quat() * np.sign(rotation.as_quat()[3]),
                       atol=1e-12)
    twist = deserialize_message(images.twist.to_bytes(), TwistStamped).twist
    assert [twist.linear.x, twist.linear.z, twist.angular.z] == [0.035, -0.001, 0.02]
    clock = deserialize_message(images.clock.to_bytes(), Clock).clock
    assert (clock.sec, clock.nanosec) == (1, 234_000_000)
    state.tool_rotation[:] = np.nan                 # not finite: the orientation is kept
    state.step_index = 1235
    images.fill(state, 1_000_000)
    again = deserialize_message(images.pose.to_bytes(), PoseStamped).pose.orientation
    assert [again.x, again.y, again.z, again.w] == q.tolist()


@pytest.mark.parametrize('seed', range(4))
def test_quaternion_from_matrix_every_branch(seed):
    rng = np.random.default_rng(seed)
    rotations = [Rotation.random(random_state=seed)] + [
        Rotation.from_rotvec(axis * (math.pi - 1e-3 * rng.random()))       # trace < 0
        for axis in np.eye(3)]
    for rotation in rotations:
        q = quaternion_from_matrix(rotation.as_matrix())
        assert q[3] >= 0.0 and abs(np.linalg.norm(q) - 1.0) < 1e-15
        assert np.allclose(Rotation.from_quat(q).as_matrix(), rotation.as_matrix(),
                           atol=1e-12)


@pytest.mark.parametrize('frame_id', ['', 'w', 'world', 'tool_frame'])
def test_stream_readers_of_the_bag_reader_match_rclpy(frame_id):
    """read_pose_position / read_twist_linear / read_contour_error_world (bag_reader's fast
    path) give the fields rclpy serialized, at every frame_id alignment, and refuse a
    truncated message."""
    pose = PoseStamped()
    pose.header.frame_id = frame_id
    pose.header.stamp.sec, pose.header.stamp.nanosec = 12, 345
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 0.1, -0.2, 0.3
    pose.pose.orientation.w = 1.0
    assert read_pose_position(serialize_message(pose)) == (12, 345, 0.1, -0.2, 0.3)
    twist = TwistStamped()
    twist.header.frame_id = frame_id
    twist.header.stamp.sec = 7
    twist.twist.linear.x, twist.twist.linear.y, twist.twist.linear.z = 1.5, 2.5, -3.5
    twist.twist.angular.z = 9.0
    assert read_twist_linear(serialize_message(twist)) == (7, 0, 1.5, 2.5, -3.5)
    error = ContourError()
    error.header.frame_id = frame_id
    error.header.stamp.nanosec = 1000
    error.step_index = 42
    error.estimator = 'osculating_circle'[:len(frame_id) + 3]
    error.error_frenet = [1.0, 2.0, 3.0]
    error.error_world = [4e-6, -5e-6, 6e-6]
    error.magnitude = 7e-6
    assert read_contour_error_world(serialize_message(error)) == (
        0, 1000, 42, 4e-6, -5e-6, 6e-6, 7e-6)
    for reader, msg in ((read_pose_position, pose), (read_twist_linear, twist),
                        (read_contour_error_world, error)):
        data = serialize_message(msg)
        with pytest.raises(CdrError):
            reader(data[:len(data) // 2])
