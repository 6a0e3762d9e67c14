"""Message <-> core conversions of the servo plant (the only module outside nodes/ that
imports message packages). StateImages writes the per-step outputs into preallocated
serialized messages and ServoCommandReader reads commands into preallocated arrays (the
node's hot path); stamps are sim time k * T exactly (integer nanoseconds)."""

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ompr_msgs.msg import ServoCommand

from ompr_kinematics.core.frames import quaternion_from_matrix
from ompr_kinematics.ros.wire import STAMP_FIELDS, CdrError, MessageImage, read_servo_command

from .core.plant import MODE_HOLD, MODE_RUN, PlantCommand

__all__ = ['sim_time_of_step', 'stamp_of_step', 'servo_command_to_plant',
           'ServoCommandReader', 'StateImages', 'read_servo_command_bytes']

NS_PER_S = 1_000_000_000


def sim_time_of_step(k, period_ns):
    """(sec, nanosec) of sim time k * T (T = period_ns), exact integer nanoseconds."""
    return divmod(int(k) * int(period_ns), NS_PER_S)


def stamp_of_step(k, period_ns, stamp):
    """Write sim time k * T (T = period_ns) into a builtin_interfaces/Time `stamp`."""
    stamp.sec, stamp.nanosec = sim_time_of_step(k, period_ns)
    return stamp


def servo_command_to_plant(msg, out=None):
    """ServoCommand -> PlantCommand (arrays are copied; MODE_HOLD maps to the plant's hold).
    The values are not checked here: ServoPlant.check_command does that."""
    cmd = out if out is not None else PlantCommand(position_reference=None)
    cmd.position_reference = np.array(msg.position_reference, dtype=float)
    cmd.compensation = np.array(msg.compensation, dtype=float)
    cmd.velocity_feedforward = np.array(msg.velocity_feedforward, dtype=float)
    cmd.torque_feedforward = np.array(msg.torque_feedforward, dtype=float)
    if msg.mode == ServoCommand.MODE_RUN:
        cmd.mode = MODE_RUN
    elif msg.mode == ServoCommand.MODE_HOLD:
        cmd.mode = MODE_HOLD
    else:
        cmd.mode = int(msg.mode)           # unknown: the plant's check rejects it
    cmd.step_index = int(msg.step_index)
    return cmd


class ServoCommandReader:
    """servo_command_to_plant without allocation: `read` copies a ServoCommand into the
    spare one of two preallocated PlantCommands; `keep()` makes the command read last the
    kept one (the next read goes into the other), so a command kept for later (the
    real-time plant's latest valid command) stays intact while new ones are read and
    checked. A command that is used at once (lock step) needs no keep()."""

    def __init__(self):
        self._commands = [self._new(), self._new()]
        self._next = 0

    @staticmethod
    def _new():
        return PlantCommand(position_reference=np.zeros(5), compensation=np.zeros(5),
                            velocity_feedforward=np.zeros(5), torque_feedforward=np.zeros(5))

    def read(self, msg):
        """The PlantCommand of `msg` (valid until the next read unless kept)."""
        cmd = self._commands[self._next]
        try:
            cmd.position_reference[:] = msg.position_reference
            cmd.compensation[:] = msg.compensation
            cmd.velocity_feedforward[:] = msg.velocity_feedforward
            cmd.torque_feedforward[:] = msg.torque_feedforward
        except (ValueError, TypeError):          # not 5 values: the checked slow path
            return servo_command_to_plant(msg)
        mode = msg.mode
        cmd.mode = MODE_RUN if mode == ServoCommand.MODE_RUN else \
            MODE_HOLD if mode == ServoCommand.MODE_HOLD else int(mode)
        cmd.step_index = int(msg.step_index)
        return cmd

    def keep(self):
        """Keep the command read last: the next read fills the other buffer."""
        self._next ^= 1


class StateImages:
    """The plant's per-step messages as CDR images written in place (ompr_kinematics.ros.wire):
    sensor_msgs/JointState (names `names`, measured position / velocity, effort),
    geometry_msgs/PoseStamped (the true tool point S and the tool frame, z = w, world) and
    TwistStamped (tool point velocity and angular velocity, world), rosgraph_msgs/Clock.
    `fill(state, period_ns)` writes state k (stamps k * T) into all four; publish
    `joint.to_bytes()` etc. `fill_joint` and `fill_tool` are its two halves (the joint
    state, which the controller waits for, and the rest). `serialize`:
    rclpy.serialization.serialize_message."""

    def __init__(self, serialize, names):
        stamp = STAMP_FIELDS
        n = len(names)
        joint = JointState()
        joint.name = list(names)
        joint.position, joint.velocity, joint.effort = [0.0] * n, [0.0] * n, [0.0] * n
        self.joint = MessageImage(joint, serialize, dict(
            stamp, position=('position', 'f8', n), velocity=('velocity', 'f8', n),
            effort=('effort', 'f8', n)))
        pose = PoseStamped()
        pose.header.frame_id = 'world'
        self.pose = MessageImage(pose, serialize, dict(stamp, pose=(tuple(
            'pose.position.' + c for c in 'xyz') + tuple('pose.orientation.' + c for c in
                                                          'xyzw'), 'f8', 7)))
        self._pose = self.pose.fields['pose']
        self._pose[6] = 1.0                      # the identity until a finite rotation
        twist = TwistStamped()
        twist.header.frame_id = 'world'
        self.twist = MessageImage(twist, serialize, dict(stamp, twist=(tuple(
            'twist.%s.%s' % (part, c) for part in ('linear', 'angular') for c in 'xyz'),
            'f8', 6)))
        self._twist = self.twist.fields['twist']
        self.clock = MessageImage(Clock(), serialize, {'sec': ('clock.sec', 'i4', 1),
                                                       'nanosec': ('clock.nanosec', 'u4', 1)})
        self._stamps = [(image.fields['sec'], image.fields['nanosec'])
                        for image in (self.joint, self.pose, self.twist, self.clock)]
        self._p = self.joint.fields['position']
        self._v = self.joint.fields['velocity']
        self._e = self.joint.fields['effort']

    def fill(self, state, period_ns):
        self.fill_joint(state, period_ns)
        self.fill_tool(state)

    def fill_joint(self, state, period_ns):
        """The stamps of all four images and the joint state."""
        sec, nanosec = sim_time_of_step(state.step_index, period_ns)
        for sec_view, nanosec_view in self._stamps:
            sec_view[0] = sec
            nanosec_view[0] = nanosec
        self._p[:] = state.position
        self._v[:] = state.velocity
        self._e[:] = state.effort

    def fill_tool(self, state):
        """The tool pose and twist (after fill_joint of the same state)."""
        pose = self._pose
        pose[0:3] = state.tool_position
        if np.all(np.isfinite(state.tool_rotation)):
            pose[3:7] = quaternion_from_matrix(state.tool_rotation)
        twist = self._twist
        twist[0:3] = state.tool_velocity
        twist[3:6] = state.tool_angular_velocity


def read_servo_command_bytes(data):
    """A raw /ompr/servo_command (CDR bytes) -> a ServoCommand-like view with numpy arrays
    (ompr_kinematics.ros.wire), or the deserialized message when the fast reader does not
    parse it (a sender of another layout: the ordinary, checked path)."""
    try:
        return read_servo_command(data)
    except CdrError:
        from rclpy.serialization import deserialize_message
        return deserialize_message(data, ServoCommand)
