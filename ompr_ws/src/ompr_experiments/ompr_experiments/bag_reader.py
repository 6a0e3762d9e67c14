"""Read an OMPR bag back into a RunData (the signals the metrics and plots use).

The MCAP file is read with the `mcap` library. `read_run` streams: one linear pass over
the file, keeping of each message only the numbers RunData needs in compact columns
(about 0.4 kB per control step; the message is dropped), and settles the order at the
end with a stable sort by log time, so the result is that of a reader going through the
messages in log-time order. The per-step messages are parsed from their CDR bytes
(ompr_kinematics.ros.wire's readers and three small ones here); any other layout, and every
message of `iter_messages` / `read_messages` (log-time order), goes through rclpy's own
CDR deserializer into the installed message types (this module therefore needs the ROS
environment, unlike core/). Republished plant states (lock-step: state k sent again
while waiting) and repeated commands are kept once, at their first occurrence.

A bag holds every message as it was on the wire, a stranger's too (docs/architecture.md,
"Validation of the inputs"). Messages that do not decode as their topic's type
('undecodable': random bytes, truncated CDR) or break the rules of the graph's own
('invalid': non-finite values, wrong sizes or axis names) are skipped and counted per
topic: `RunData.skipped`, `iter_messages(..., skipped=dict)`; the tools say so. A read
error advises `bag_tool repair` only when the MCAP file really lacks its summary and
footer (a killed recording).
"""

import array
import glob
import os

import numpy as np
from mcap.reader import NonSeekingReader, make_reader
from rclpy.serialization import deserialize_message

from geometry_msgs.msg import PoseStamped, TwistStamped
from ompr_msgs.msg import (ContourError, Fault, JointReference, RunDescription, ServoCommand,
                            TaskReference)
from sensor_msgs.msg import JointState
import yaml

from ompr_kinematics.ros.conversions import msg_to_joint_samples, msg_to_task_samples
from ompr_kinematics.core.message_checks import (MessageProblem, check_joint_reference,
                                                 check_task_reference)
from ompr_kinematics.core.robot_model import AXIS_NAMES
from ompr_kinematics.ros.wire import (CdrError, JointStateReader, read_contour_error_world,
                                  read_pose_position, read_servo_command, read_twist_linear)

from .core.run_data import RunData

TYPES = {
    '/ompr/task_reference': TaskReference,
    '/ompr/joint_reference': JointReference,
    '/ompr/run_description': RunDescription,
    '/joint_states': JointState,
    '/ompr/tool_pose': PoseStamped,
    '/ompr/tool_twist': TwistStamped,
    '/ompr/servo_command': ServoCommand,
    '/ompr/contour_error': ContourError,
}
RUN_TOPICS = tuple(TYPES)          # what read_run reads
TYPES['/ompr/fault'] = Fault       # for iter_messages / read_messages / export
_LATCHED = ('/ompr/task_reference', '/ompr/joint_reference', '/ompr/run_description')


class _NoBounds:
    """The bag reader checks a recorded joint reference's layout, not the robot's limits
    (a bag may come from another robot description)."""
    low = high = None
    up_length = (-np.inf, np.inf)
    max_jacobian_condition = np.inf


_NO_BOUNDS = _NoBounds()
_NS = 1_000_000_000


class BagReadError(RuntimeError):
    """A bag that does not exist, cannot be read or lacks what a report needs."""


class _Skip(Exception):
    """A message left out: `reason` 'undecodable' or 'invalid'."""

    def __init__(self, reason):
        super().__init__(reason)
        self.reason = reason


def count_skipped(skipped, topic, reason):
    """Add one skipped message of `topic` to `skipped` ({topic: {reason: n}})."""
    counts = skipped.setdefault(topic, {})
    counts[reason] = counts.get(reason, 0) + 1


def skipped_text(skipped):
    """'/joint_states: 12 undecodable, 3 invalid; ...' ('' when none)."""
    return '; '.join('%s: %s' % (topic, ', '.join('%d %s' % (n, reason) for reason, n in
                                                  sorted(counts.items())))
                     for topic, counts in sorted(skipped.items()))


def mcap_file(bag):
    """The MCAP file of a bag directory (or the file itself)."""
    if os.path.isfile(bag):
        return bag
    if not os.path.isdir(bag):
        raise BagReadError('bag %s does not exist' % bag)
    files = sorted(glob.glob(os.path.join(bag, '*.mcap')))
    if not files:
        raise BagReadError('bag %s has no .mcap file' % bag)
    return files[0]


def _unreadable(path, error):
    """The error of a bag that cannot be read; the repair advice only for an MCAP file
    without its summary and footer (what a killed recorder leaves)."""
    from .core.repair import mcap_is_complete
    advice = '' if mcap_is_complete(path) else \
        ' (the file has no MCAP summary: a killed recording? try `bag_tool repair`)'
    return BagReadError('cannot read %s: %s%s' % (path, error, advice))


def _iter_raw(path, topics, log_time_order=True):
    """(topic, log_time_ns, CDR bytes) of the topics.

    In log-time order (ties in file order): the mcap seeking reader, a Python heap
    operation per message, the chunks that overlap in time in memory (a file without
    summary, a killed recording, is sorted whole). Else in file order: a linear pass with
    the non-seeking reader, one chunk in memory, 2-3x faster (the seeking reader's file
    order would first expand every chunk, the whole bag in memory: mcap 1.6)."""
    try:
        with open(path, 'rb') as stream:
            reader = make_reader(stream) if log_time_order else NonSeekingReader(stream)
            for _, channel, message in reader.iter_messages(topics=sorted(topics),
                                                           log_time_order=log_time_order):
                yield channel.topic, message.log_time, message.data
    except Exception as error:  # the mcap reader raises several exception types
        raise _unreadable(path, error) from None


def _types(topics):
    unknown = sorted(set(topics) - set(TYPES))
    if unknown:
        raise BagReadError('no message type known for %s (known: %s)'
                           % (', '.join(unknown), ', '.join(sorted(TYPES))))
    return {topic: TYPES[topic] for topic in topics}


def decode(data, message_type):
    """rclpy's deserializer; _Skip('undecodable') for bytes that are no such message."""
    try:
        return deserialize_message(data, message_type)
    except Exception:                    # rclpy raises RMWError / RuntimeError / ...
        raise _Skip('undecodable') from None


def iter_messages(bag, topics=None, skipped=None):
    """(topic, log_time_ns, message) of the wanted topics (default: TYPES), in log-time
    order, one message at a time (rclpy message objects). Undecodable messages are left
    out and counted in `skipped` ({topic: {'undecodable': n}}) when given."""
    types = _types(TYPES if topics is None else topics)
    path = mcap_file(bag)
    skipped = {} if skipped is None else skipped

    def messages():
        for topic, log_time, data in _iter_raw(path, types):
            try:
                message = decode(data, types[topic])
            except _Skip as skip:
                count_skipped(skipped, topic, skip.reason)
                continue
            yield topic, log_time, message
    return messages()


def read_messages(bag, topics=None, skipped=None):
    """{topic: [(log_time_ns, message), ...]} of the wanted topics (default: TYPES).
    Holds every message: for a few small topics; read_run streams."""
    wanted = set(TYPES if topics is None else topics)
    out = {name: [] for name in wanted}
    for topic, log_time, message in iter_messages(bag, wanted, skipped):
        out[topic].append((log_time, message))
    return out


def run_description(messages):
    """The run description as a dict ({} when the bag has none)."""
    if not messages.get('/ompr/run_description'):
        return {}
    msg = messages['/ompr/run_description'][-1][1]
    run = {name: getattr(msg, name) for name in ('run_id', 'strategy', 'path', 'mode',
                                                 'robot_file')}
    run['seed'] = int(msg.seed)
    run['control_rate'] = float(msg.control_rate)
    try:
        run['parameters'] = yaml.safe_load(msg.parameters_yaml) if msg.parameters_yaml else {}
    except yaml.YAMLError:
        run['parameters'] = {}
    return run


def _pose_msg(m):
    p = m.pose.position
    return m.header.stamp.sec, m.header.stamp.nanosec, p.x, p.y, p.z


def _twist_msg(m):
    v = m.twist.linear
    return m.header.stamp.sec, m.header.stamp.nanosec, v.x, v.y, v.z


def _contour_error_msg(m):
    w = m.error_world
    return (m.header.stamp.sec, m.header.stamp.nanosec, m.step_index, float(w[0]),
            float(w[1]), float(w[2]), m.magnitude)


# ----------------------------------------------------------------------------- read_run
def _keys(sec, nanosec):
    """int64 ns stamps of sec / nanosec columns."""
    return sec.astype(np.int64) * _NS + nanosec.astype(np.int64)


def _seconds(sec, nanosec):
    """s, as sec + nanosec * 1e-9 of each header."""
    return sec.astype(np.float64) + nanosec.astype(np.float64) * 1e-9


def _log_order(log_times):
    """Row order of log-time order (rows in file order: ties stay in file order)."""
    return np.argsort(np.frombuffer(log_times, np.int64), kind='stable')


def _first(log_times, keys):
    """Rows of the first occurrence (in log-time order) of each key, in increasing key order."""
    order = _log_order(log_times)
    return order[np.unique(keys[order], return_index=True)[1]]   # (unique sorts stably)


def _last(log_times, keys):
    """(sorted unique keys, row of the last occurrence in log-time order of each)."""
    order = _log_order(log_times)[::-1]
    unique, index = np.unique(keys[order], return_index=True)
    return unique, order[index]


def _append(column, values):
    """Append float64 values (numpy array or array.array) to an array.array('d')."""
    column.frombytes(memoryview(np.asarray(values, dtype=np.float64)).cast('B'))


def _rows(values, width):
    return np.frombuffer(values, dtype=np.float64).reshape(-1, width)


class _RunColumns:
    """What read_run keeps of a bag: per topic, columns of plain numbers."""

    def __init__(self, bag, fast):
        self.bag = bag
        self.fast = fast
        self.latched = dict.fromkeys(_LATCHED)     # topic -> (log time, CDR bytes) of the last
        self.state_log, self.pose_log, self.twist_log, self.command_log, self.error_log = \
            (array.array('q') for _ in range(5))         # log times (ns) of the rows
        self.state_sec, self.state_nsec = array.array('i'), array.array('I')
        self.state_names, self.names = array.array('H'), []   # index into self.names
        self.last_names, self.last_index = None, None
        self.state_values = [array.array('d') for _ in range(3)]   # position, velocity, effort
        self.state_widths = None
        self.pose_sec, self.pose_nsec, self.pose_xyz = (array.array('i'), array.array('I'),
                                                        array.array('d'))
        self.twist_sec, self.twist_nsec, self.twist_xyz = (array.array('i'), array.array('I'),
                                                           array.array('d'))
        self.command_sec, self.command_nsec = array.array('i'), array.array('I')
        self.command_step, self.command_values = array.array('Q'), array.array('d')
        self.error_sec, self.error_nsec = array.array('i'), array.array('I')
        self.error_step, self.error_values = array.array('Q'), array.array('d')
        self.joint_state = JointStateReader()
        self.handlers = {'/joint_states': self.add_state, '/ompr/tool_pose': self.add_pose,
                         '/ompr/tool_twist': self.add_twist,
                         '/ompr/servo_command': self.add_command,
                         '/ompr/contour_error': self.add_error}
        for topic in _LATCHED:
            self.handlers[topic] = self.latch(topic)

    def latch(self, topic):
        def keep(log_time, data):
            message = decode(data, TYPES[topic])      # the last valid one is kept
            if topic == '/ompr/task_reference':
                self._checked(check_task_reference, message, topic=topic)
            elif topic == '/ompr/joint_reference':
                self._checked(check_joint_reference, message, _NO_BOUNDS, topic=topic)
            last = self.latched[topic]
            if last is None or log_time >= last[0]:         # the last in log-time order
                self.latched[topic] = (log_time, data)
        return keep

    @staticmethod
    def _checked(check, *args, **kwargs):
        try:
            check(*args, **kwargs)
        except MessageProblem:
            raise _Skip('invalid') from None

    def _parse(self, reader, data, topic, from_message=None):
        """reader(data) (a CdrError, or fast=False: from_message of rclpy's message)."""
        if self.fast:
            try:
                return reader(data)
            except CdrError:
                pass
        message = decode(data, TYPES[topic])
        return message if from_message is None else from_message(message)

    def add_state(self, log_time, data):
        m = self._parse(self.joint_state, data, '/joint_states')
        values = (m.position, m.velocity, m.effort)
        widths = tuple(len(v) for v in values)
        if len(m.name) != len(AXIS_NAMES) or set(m.name) != set(AXIS_NAMES) or \
                widths[0] != len(AXIS_NAMES) or widths[1] != len(AXIS_NAMES) or \
                widths[2] not in (0, len(AXIS_NAMES)) or \
                not np.isfinite(np.sum(values[0]) + np.sum(values[1]) + np.sum(values[2])):
            raise _Skip('invalid')            # not a state of the graph's plant
        if widths != self.state_widths:
            if self.state_widths is not None:
                raise _Skip('invalid')
            self.state_widths = widths
        names = tuple(m.name)
        if names != self.last_names:
            if names not in self.names:
                self.names.append(names)
            self.last_names, self.last_index = names, self.names.index(names)
        self.state_names.append(self.last_index)
        self.state_log.append(log_time)
        self.state_sec.append(m.header.stamp.sec)
        self.state_nsec.append(m.header.stamp.nanosec)
        for column, value in zip(self.state_values, values):
            _append(column, value)

    def add_pose(self, log_time, data):
        sec, nsec, x, y, z = self._parse(read_pose_position, data, '/ompr/tool_pose', _pose_msg)
        if not np.isfinite(x + y + z) or nsec >= _NS or sec < 0:
            raise _Skip('invalid')
        self.pose_log.append(log_time)
        self.pose_sec.append(sec)
        self.pose_nsec.append(nsec)
        self.pose_xyz.extend((x, y, z))

    def add_twist(self, log_time, data):
        sec, nsec, x, y, z = self._parse(read_twist_linear, data, '/ompr/tool_twist', _twist_msg)
        if not np.isfinite(x + y + z) or nsec >= _NS or sec < 0:
            raise _Skip('invalid')
        self.twist_log.append(log_time)
        self.twist_sec.append(sec)
        self.twist_nsec.append(nsec)
        self.twist_xyz.extend((x, y, z))

    def add_command(self, log_time, data):
        m = self._parse(read_servo_command, data, '/ompr/servo_command')
        if any(len(field) != 5 for field in (m.position_reference, m.compensation,
                                             m.velocity_feedforward, m.torque_feedforward)):
            raise _Skip('invalid')
        self.command_log.append(log_time)
        self.command_sec.append(m.header.stamp.sec)
        self.command_nsec.append(m.header.stamp.nanosec)
        self.command_step.append(m.step_index)
        for field in (m.position_reference, m.compensation, m.velocity_feedforward,
                      m.torque_feedforward):
            _append(self.command_values, field)

    def add_error(self, log_time, data):
        sec, nsec, step, x, y, z, magnitude = self._parse(
            read_contour_error_world, data, '/ompr/contour_error', _contour_error_msg)
        if not np.isfinite(x + y + z + magnitude):
            raise _Skip('invalid')
        self.error_log.append(log_time)
        self.error_sec.append(sec)
        self.error_nsec.append(nsec)
        self.error_step.append(step)
        self.error_values.extend((x, y, z, magnitude))

    def message(self, topic):
        """The last message of a latched topic (None if none)."""
        last = self.latched[topic]
        return None if last is None else deserialize_message(last[1], TYPES[topic])

    def states(self):
        """time (K,) s, position, velocity, effort (K, 5) in AXIS_NAMES order."""
        sec, nsec = np.frombuffer(self.state_sec, np.int32), np.frombuffer(self.state_nsec,
                                                                          np.uint32)
        if not sec.size:
            raise BagReadError('bag %s has no /joint_states' % self.bag)
        keep = _first(self.state_log, _keys(sec, nsec))
        names = self.names[self.state_names[keep[0]]]       # add_state kept AXIS_NAMES only
        order = [names.index(n) for n in AXIS_NAMES]
        short = [w for w in self.state_widths if w <= max(order)]
        if short:
            raise BagReadError('bag %s: /joint_states has %d/%d/%d positions/velocities/'
                               'efforts for %d names' % ((self.bag,) + self.state_widths +
                                                         (len(names),)))
        columns = [_rows(column, width)[keep[:, None], order]
                   for column, width in zip(self.state_values, self.state_widths)]
        time = _seconds(sec[keep], nsec[keep])
        self.state_values = self.state_log = self.state_sec = self.state_nsec = None  # freed
        return (time,) + tuple(columns)

    def tool(self):
        """tool_time (K,) s, tool_position, tool_velocity (K, 3): each first pose of a
        stamp with the (last) twist of that stamp."""
        sec, nsec = np.frombuffer(self.pose_sec, np.int32), np.frombuffer(self.pose_nsec,
                                                                         np.uint32)
        keys = _keys(sec, nsec)
        poses = _first(self.pose_log, keys)
        unique, last = _last(self.twist_log, _keys(np.frombuffer(self.twist_sec, np.int32),
                                                   np.frombuffer(self.twist_nsec, np.uint32)))
        at = np.searchsorted(unique, keys[poses])
        found = at < unique.size
        found[found] = unique[at[found]] == keys[poses][found]
        if not found.any():
            raise BagReadError('bag %s has no /ompr/tool_pose with its /ompr/tool_twist'
                               % self.bag)
        poses, twists = poses[found], last[at[found]]
        out = (_seconds(sec[poses], nsec[poses]), _rows(self.pose_xyz, 3)[poses],
               _rows(self.twist_xyz, 3)[twists])
        self.pose_xyz = self.twist_xyz = None                                     # freed
        return out

    def commands(self):
        """command_time (K,) s and the four (K, 5) arrays, one command per step_index."""
        keep = _first(self.command_log, np.frombuffer(self.command_step, np.uint64))
        rows = _rows(self.command_values, 20)
        out = (_seconds(np.frombuffer(self.command_sec, np.int32)[keep],
                        np.frombuffer(self.command_nsec, np.uint32)[keep]),) + \
            tuple(rows[keep, 5 * i:5 * i + 5] for i in range(4))
        del rows
        self.command_values = None                                                # freed
        return out

    def errors(self):
        """error_time (K,) s, error_world (K, 3) m, error_magnitude (K,) m, per step_index."""
        keep = _first(self.error_log, np.frombuffer(self.error_step, np.uint64))
        rows = _rows(self.error_values, 4)
        return (_seconds(np.frombuffer(self.error_sec, np.int32)[keep],
                         np.frombuffer(self.error_nsec, np.uint32)[keep]),
                rows[keep, :3], rows[keep, 3])


def read_run(bag, *, fast=True):
    """RunData of a recorded run, read in one pass over the bag. `fast=False` parses
    every message with rclpy's deserializer (the reference for the CDR readers)."""
    path = mcap_file(bag)
    columns = _RunColumns(bag, fast)
    handlers = columns.handlers
    skipped = {}
    for topic, log_time, data in _iter_raw(path, RUN_TOPICS, log_time_order=False):
        try:
            handlers[topic](log_time, data)
        except _Skip as skip:
            count_skipped(skipped, topic, skip.reason)
        except BagReadError:
            raise
        except (ValueError, TypeError, IndexError, OverflowError, UnicodeDecodeError):
            count_skipped(skipped, topic, 'undecodable')      # a fast reader's surprise
    try:
        task_msg = columns.message('/ompr/task_reference')
        joints_msg = columns.message('/ompr/joint_reference')
        description = columns.message('/ompr/run_description')
    except Exception as error:
        raise _unreadable(path, error) from None
    if task_msg is None:
        raise BagReadError('bag %s has no /ompr/task_reference: not an OMPR run' % bag)
    task = msg_to_task_samples(task_msg)
    joints = msg_to_joint_samples(joints_msg) if joints_msg is not None else None
    run = run_description({'/ompr/run_description': [(0, description)]}
                          if description is not None else {})
    run.setdefault('path', task.path_name)
    try:
        time, position, velocity, effort = columns.states()
    except BagReadError as error:
        if '/joint_states' not in skipped:
            raise
        raise BagReadError('%s it can use (%s skipped: a state names the five axes %s, with '
                           'finite positions and velocities)' % (
                               error, skipped_text({'/joint_states': skipped['/joint_states']}),
                               ', '.join(AXIS_NAMES))) from None
    tool_time, tool_position, tool_velocity = columns.tool()
    command_time, position_reference, compensation, velocity_feedforward, \
        torque_feedforward = columns.commands()
    error_time, error_world, error_magnitude = columns.errors()
    return RunData(
        run=run, task=task, joints=joints, time=time, position=position, velocity=velocity,
        effort=effort, tool_time=tool_time, tool_position=tool_position,
        tool_velocity=tool_velocity, command_time=command_time,
        position_reference=position_reference, compensation=compensation,
        velocity_feedforward=velocity_feedforward, torque_feedforward=torque_feedforward,
        error_time=error_time, error_world=error_world, error_magnitude=error_magnitude,
        skipped=skipped)
