"""bag_reader streams: read_run keeps only the numbers RunData needs, one message at a time,
and gives exactly what the reader that held every message gave (its algorithm is kept
below as the reference), on a batch run's bag and on bags with republished states,
repeated commands, out-of-order log times across chunks, reordered joint names and
big-endian CDR (rclpy's path); `bag_tool export` writes the rows that `rosbags` reads."""

import csv
import json
import dataclasses
import math
import os

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from ompr_experiments import bag_reader
from ompr_experiments.bag_reader import BagReadError, iter_messages, read_messages, read_run
from ompr_experiments.cli import bag_tool
from ompr_experiments.core import message_codec
from ompr_experiments.core.bag_writer import BagWriter
from ompr_experiments.core.recorded_topics import GRAPH_TOPICS_BY_NAME
from ompr_experiments.core.run_data import RunData
from ompr_kinematics.ros.conversions import msg_to_joint_samples, msg_to_task_samples
from ompr_kinematics.core.robot_model import AXIS_NAMES
from support import REPO

MS = 1_000_000
T0 = 1_797_000_000_000_000_000          # log time of the first message (ns)


# ------------------------------------------------------------------ the old algorithm
def _stamp(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _first_by_key(items, key):
    seen, out = set(), []
    for item in items:
        k = key(item)
        if k not in seen:
            seen.add(k)
            out.append(item)
    out.sort(key=key)
    return out


def reference_read_run(bag):
    """read_run as it was before streaming (every message held as an rclpy object)."""
    messages = read_messages(bag)
    if not messages['/ompr/task_reference']:
        raise BagReadError('bag %s has no /ompr/task_reference: not an OMPR run' % bag)
    task = msg_to_task_samples(messages['/ompr/task_reference'][-1][1])
    joints = msg_to_joint_samples(messages['/ompr/joint_reference'][-1][1]) \
        if messages['/ompr/joint_reference'] else None
    run = bag_reader.run_description(messages)
    run.setdefault('path', task.path_name)
    states = _first_by_key([m for _, m in messages['/joint_states']],
                           lambda m: _stamp_ns(m.header))
    if not states:
        raise BagReadError('bag %s has no /joint_states' % bag)
    order = [list(states[0].name).index(n) for n in AXIS_NAMES]
    time = np.array([_stamp(m.header) for m in states])
    position = np.array([m.position for m in states])[:, order]
    velocity = np.array([m.velocity for m in states])[:, order]
    effort = np.array([m.effort for m in states])[:, order]
    poses = _first_by_key([m for _, m in messages['/ompr/tool_pose']],
                          lambda m: _stamp_ns(m.header))
    twists = {_stamp_ns(m.header): m for _, m in messages['/ompr/tool_twist']}
    paired = [(m, twists[_stamp_ns(m.header)]) for m in poses if _stamp_ns(m.header) in twists]
    if not paired:
        raise BagReadError('bag %s has no /ompr/tool_pose with its /ompr/tool_twist' % bag)
    commands = _first_by_key([m for _, m in messages['/ompr/servo_command']],
                             lambda m: m.step_index)
    errors = _first_by_key([m for _, m in messages['/ompr/contour_error']],
                           lambda m: m.step_index)

    def stack(items, field):
        return np.array([np.asarray(getattr(m, field)) for m in items]).reshape(len(items), -1)

    return RunData(
        run=run, task=task, joints=joints, time=time, position=position, velocity=velocity,
        effort=effort, tool_time=np.array([_stamp(p.header) for p, _ in paired]),
        tool_position=np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                                for p, _ in paired]),
        tool_velocity=np.array([[t.twist.linear.x, t.twist.linear.y, t.twist.linear.z]
                                for _, t in paired]),
        command_time=np.array([_stamp(m.header) for m in commands]),
        position_reference=stack(commands, 'position_reference'),
        compensation=stack(commands, 'compensation'),
        velocity_feedforward=stack(commands, 'velocity_feedforward'),
        torque_feedforward=stack(commands, 'torque_feedforward'),
        error_time=np.array([_stamp(m.header) for m in errors]),
        error_world=stack(errors, 'error_world'),
        error_magnitude=np.array([m.magnitude for m in errors]))


def assert_same_run(a, b):
    """Every RunData field identical: arrays bit for bit (dtype, shape, values)."""
    assert a.run == b.run
    for f in dataclasses.fields(RunData):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, (f.name, x.shape, y.shape)
            assert np.array_equal(x, y, equal_nan=True), f.name
    for samples in ('task', 'joints'):
        x, y = getattr(a, samples), getattr(b, samples)
        assert (x is None) == (y is None)
        if x is not None:
            assert np.array_equal(x.time, y.time) and np.array_equal(x.position, y.position)


# ------------------------------------------------------------------ bags
def _header(ns, frame_id='world'):
    return {'stamp': {'sec': ns // 10 ** 9, 'nanosec': ns % 10 ** 9}, 'frame_id': frame_id}


def _task_reference(path_name, n=4):
    return {'header': _header(0), 'path_name': path_name, 'path_parameters_yaml': '',
            'sample_count': n, 'sample_period': 0.02, 'duration': 0.02 * (n - 1),
            'time': [0.02 * i for i in range(n)], 'position': [0.1 * i for i in range(3 * n)],
            'velocity': [0.0] * (3 * n), 'acceleration': [1.0] * (3 * n),
            'tangent': [1.0, 0.0, 0.0] * n, 'normal': [0.0, 1.0, 0.0] * n,
            'binormal': [0.0, 0.0, 1.0] * n, 'curvature_radius': [0.2] * n,
            'surface_normal': [0.0, 0.0, 1.0] * n}


def _state(k, names, variant=0.0):
    """sensor_msgs/JointState of step k: position column j is j + 0.001 k (+ variant)."""
    index = {name: j for j, name in enumerate(AXIS_NAMES)}
    return {'header': _header(k * MS, ''), 'name': list(names),
            'position': [index[n] + 1e-3 * k + variant for n in names],
            'velocity': [-(index[n] + 1e-3 * k) - variant for n in names],
            'effort': [1e3 * index[n] + k + variant for n in names]}


def _pose(k, variant=0.0):
    return {'header': _header(k * MS), 'pose': {
        'position': {'x': 1e-3 * k + variant, 'y': -0.2, 'z': 1.1},
        'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}}}


def _twist(k, variant=0.0):
    return {'header': _header(k * MS), 'twist': {
        'linear': {'x': 0.01 + variant, 'y': 1e-4 * k, 'z': 0.0},
        'angular': {'x': 0.0, 'y': 0.0, 'z': 0.5}}}


def _command(k, variant=0.0):
    return {'header': _header(k * MS, ''), 'step_index': k, 'mode': 0,
            'position_reference': [1e-3 * k + j + variant for j in range(5)],
            'compensation': [1e-6 * k, -1e-6 * k, variant, 0.0, 0.0],
            'velocity_feedforward': [0.5 + variant] * 5,
            'torque_feedforward': [10.0 + k, 20.0, 30.0, variant, 0.0]}


def _error(k, variant=0.0):
    return {'header': _header(k * MS), 'step_index': k, 'estimator': 'osculating_circle',
            'error_frenet': [1e-6, 2e-6, 3e-6], 'error_world': [1e-6 * k + variant, 2e-6, 0.0],
            'magnitude': 1e-6 * k + variant, 'tracking_error_world': [0.0, 0.0, 0.0],
            'leg_tracking_error': [0.0, 0.0, 0.0], 'compensation_world': [0.0, 0.0, 0.0],
            'curvature_radius': math.inf}


STREAMS = {'/joint_states': _state, '/ompr/tool_pose': _pose, '/ompr/tool_twist': _twist,
           '/ompr/servo_command': _command, '/ompr/contour_error': _error}


class Bag:
    """A BagWriter with the graph's types and QoS; `put(topic, message, log_ns)`."""

    def __init__(self, path, chunk_size=4096, encode=None):
        self.writer = BagWriter(str(path), chunk_size=chunk_size)
        self.encode = encode

    def put(self, topic, message, log_time):
        info = GRAPH_TOPICS_BY_NAME[topic]
        if self.encode is None or topic not in STREAMS:
            self.writer.write_message(topic, info.type, message, log_time, log_time,
                                      [info.offered_profile()])
            return
        if not self.writer.has_topic(topic):
            self.writer.add_topic(topic, info.type, [info.offered_profile()])
        self.writer.write(topic, self.encode(info.type, message), log_time)

    def close(self):
        self.writer.close()


def write_messy_bag(path, encode=None, steps=60):
    """A run with everything the dedup rules are about. Returns what the rules keep."""
    names = tuple(reversed(AXIS_NAMES))                   # read_run reorders the columns
    bag = Bag(path, encode=encode)
    bag.put('/ompr/task_reference', _task_reference('first'), T0)
    bag.writer.write_run_description({'run_id': 'messy', 'strategy': 'pid', 'path': 'arc',
                                      'seed': 1, 'control_rate': 1000.0}, log_time=T0)
    for k in range(steps):
        log = T0 + (k + 1) * MS
        step = {30: 31, 31: 30}.get(k, k)                   # stamps 31 then 30
        bag.put('/joint_states', _state(step, names), log)
        if k not in (5, 6):                                 # poses 5 and 6 have no twist
            bag.put('/ompr/tool_twist', _twist(step), log)
        bag.put('/ompr/tool_pose', _pose(step), log)
        bag.put('/ompr/servo_command', _command(step), log + 1)
        bag.put('/ompr/contour_error', _error(step), log + 1)
        if k in (10, 20):                                   # republished: the copy is dropped
            bag.put('/joint_states', _state(step, names, variant=0.5), log + 2)
            bag.put('/ompr/tool_pose', _pose(step, variant=0.5), log + 2)
            bag.put('/ompr/servo_command', _command(step, variant=0.5), log + 2)
            bag.put('/ompr/contour_error', _error(step, variant=0.5), log + 2)
        if k == 12:                                         # same log time: file order
            bag.put('/joint_states', _state(step, names, variant=0.25), log)
        if k == 15:                                         # the later twist of a stamp wins
            bag.put('/ompr/tool_twist', _twist(step, variant=0.5), log + 2)
    bag.put('/ompr/tool_twist', _twist(steps + 5), T0 + (steps + 5) * MS)   # no pose
    # written last, logged first: in log-time order these copies come first and are kept
    early = T0 + 40 * MS + MS // 2
    bag.put('/joint_states', _state(45, names, variant=0.75), early)
    bag.put('/ompr/servo_command', _command(45, variant=0.75), early)
    bag.put('/ompr/tool_pose', _pose(45, variant=0.75), early)
    bag.put('/ompr/task_reference', _task_reference('second', 5), T0 + steps * MS)
    bag.writer.write_run_description({'run_id': 'messy', 'strategy': 'pid', 'path': 'arc',
                                      'seed': 2, 'control_rate': 1000.0},
                                     log_time=T0 + steps * MS)
    bag.close()
    return steps


@pytest.fixture(scope='module')
def batch_bag(arc_batch_bag):
    return arc_batch_bag


@pytest.fixture(scope='module')
def messy_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('stream') / 'messy'
    write_messy_bag(path)
    return path


# ------------------------------------------------------------------ read_run
def test_batch_bag_read_run_is_the_old_readers_and_the_batch_runs_data(batch_bag):
    bag, data = batch_bag
    fast = read_run(str(bag))
    assert_same_run(fast, reference_read_run(str(bag)))
    assert_same_run(read_run(str(bag), fast=False), fast)
    assert fast.run['mode'] == 'batch' and fast.run['seed'] == 3
    assert fast.time.size == data.time.size == 1001
    for name in ('position', 'velocity', 'effort', 'tool_position', 'tool_velocity',
                 'position_reference', 'compensation', 'velocity_feedforward',
                 'torque_feedforward', 'error_world', 'error_magnitude'):
        assert np.array_equal(getattr(fast, name), getattr(data, name)), name
    for name in ('time', 'tool_time', 'command_time', 'error_time'):
        assert np.abs(getattr(fast, name) - getattr(data, name)).max() < 1e-12, name
    assert np.array_equal(fast.joints.position, data.joints.position)


def test_duplicates_log_order_and_names_as_the_old_reader(messy_bag):
    new = read_run(str(messy_bag))
    assert_same_run(new, reference_read_run(str(messy_bag)))
    assert_same_run(read_run(str(messy_bag), fast=False), new)
    steps = np.arange(60)
    assert np.array_equal(np.rint(new.time / 1e-3), steps)            # sorted by stamp
    expected = np.arange(5) + 1e-3 * steps[:, None]                   # AXIS_NAMES order
    expected[45] += 0.75                           # the copy logged first (written last)
    assert np.array_equal(new.position, expected)
    assert np.array_equal(new.command_time, new.time)
    assert new.position_reference[45, 0] == 1e-3 * 45 + 0.75
    assert new.position_reference[10, 0] == 1e-3 * 10 and new.error_magnitude[20] == 1e-6 * 20
    pose_steps = np.rint(new.tool_time / 1e-3)
    assert 5 not in pose_steps and 6 not in pose_steps and pose_steps.size == 58
    assert new.tool_velocity[pose_steps == 15][0, 0] == 0.01 + 0.5     # the later twist
    assert new.tool_position[pose_steps == 45][0, 0] == 1e-3 * 45 + 0.75
    assert new.task.path_name == 'second' and new.run['seed'] == 2    # the last latched


def _be_encoder():
    store = get_typestore(Stores.ROS2_JAZZY)
    folder = REPO / 'ompr_ws' / 'src' / 'ompr_msgs' / 'msg'
    for name in ('ServoCommand', 'ContourError'):
        store.register(get_types_from_msg((folder / (name + '.msg')).read_text(),
                                          'ompr_msgs/msg/' + name))

    def encode(type_name, message):
        # decode our little-endian encoding with rosbags, re-encode big endian
        little = message_codec.encode(type_name, message)
        value = store.deserialize_cdr(little, type_name)
        return bytes(store.serialize_cdr(value, type_name, little_endian=False))
    return encode


def test_big_endian_stream_messages_go_through_rclpy_with_the_same_result(tmp_path,
                                                                         messy_bag):
    write_messy_bag(tmp_path / 'be', encode=_be_encoder())
    with open(bag_reader.mcap_file(str(tmp_path / 'be')), 'rb') as stream:
        assert b'\x00\x00\x00\x00' in stream.read()
    new = read_run(str(tmp_path / 'be'))
    assert_same_run(new, reference_read_run(str(tmp_path / 'be')))
    assert_same_run(new, read_run(str(messy_bag)))


def _without(tmp_path, name, skip):
    bag = Bag(tmp_path / name)
    bag.put('/ompr/task_reference', _task_reference('arc'), T0)
    for k in range(5):
        for topic, make in STREAMS.items():
            if topic not in skip:
                bag.put(topic, make(k, AXIS_NAMES) if topic == '/joint_states' else make(k),
                        T0 + k * MS)
    bag.close()
    return str(tmp_path / name)


@pytest.mark.parametrize('skip, message', [
    (('/ompr/tool_twist',), 'has no /ompr/tool_pose with its /ompr/tool_twist'),
    (('/ompr/tool_pose',), 'has no /ompr/tool_pose with its /ompr/tool_twist'),
    (('/joint_states',), 'has no /joint_states'),
])
def test_a_bag_lacking_a_stream_names_it_as_before(tmp_path, skip, message):
    bag = _without(tmp_path, 'bag', skip)
    for reader in (read_run, reference_read_run):
        with pytest.raises(BagReadError, match=message):
            reader(bag)


def test_no_commands_give_empty_arrays(tmp_path):
    data = read_run(_without(tmp_path, 'bag', ('/ompr/servo_command', '/ompr/contour_error')))
    assert data.time.size == 5
    assert data.position_reference.shape == (0, 5) and data.error_world.shape == (0, 3)
    assert data.command_time.shape == (0,) and data.error_magnitude.shape == (0,)


def test_bad_bags_give_clear_errors(tmp_path):
    with pytest.raises(BagReadError, match='does not exist'):
        read_run(str(tmp_path / 'nowhere'))
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagReadError, match='has no .mcap file'):
        read_run(str(tmp_path / 'empty'))
    bag = Bag(tmp_path / 'no_task')
    bag.put('/joint_states', _state(0, AXIS_NAMES), T0)
    bag.close()
    with pytest.raises(BagReadError, match='not an OMPR run'):
        read_run(str(tmp_path / 'no_task'))
    bag = Bag(tmp_path / 'names')
    bag.put('/ompr/task_reference', _task_reference('arc'), T0)
    state = _state(0, AXIS_NAMES[:4])
    bag.put('/joint_states', state, T0)
    bag.close()
    with pytest.raises(BagReadError,
                       match='has no /joint_states it can use .*1 invalid.* head_phi'):
        read_run(str(tmp_path / 'names'))
    whole = _without(tmp_path, 'whole', ())
    mcap = bag_reader.mcap_file(whole)
    size = os.path.getsize(mcap)
    with open(mcap, 'r+b') as stream:                    # a killed recording's file
        stream.truncate(size // 2)
    with pytest.raises(BagReadError, match='cannot read .*bag_tool repair'):
        read_run(whole)


def test_iter_messages_yields_what_read_messages_holds(messy_bag):
    topics = ['/joint_states', '/ompr/servo_command']
    items = list(iter_messages(str(messy_bag), topics))
    held = read_messages(str(messy_bag), topics)
    assert len(items) == sum(len(v) for v in held.values()) == (60 + 4) + (60 + 3)
    log_times = [t for _, t, _ in items]
    assert log_times == sorted(log_times)
    for topic in topics:
        assert [(t, m) for name, t, m in items if name == topic] == held[topic]
    with pytest.raises(BagReadError, match='no message type known for /ompr/unknown'):
        iter_messages(str(messy_bag), ['/ompr/unknown'])
    assert list(iter_messages(str(messy_bag), ['/ompr/fault'])) == []


# ------------------------------------------------------------------ export
def _rosbags_messages(bag):
    """{topic: [(log_time_ns, message)]} read with rosbags (types from the bag)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(str(bag)) as reader:
        for c in reader.connections:
            if c.msgtype.startswith('ompr_msgs/'):
                store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, store.deserialize_cdr(raw, connection.msgtype)))
    return out


def _flat(prefix, value, row):
    """Flattened fields of a rosbags message as the CSV cells (str of plain values)."""
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):      # (constants: upper case, not fields)
            if f.name != '__msgtype__' and not f.name.isupper():
                _flat('%s.%s' % (prefix, f.name) if prefix else f.name,
                      getattr(value, f.name), row)
    elif isinstance(value, (str, int, float)):
        row[prefix] = str(value)
    else:
        for i, item in enumerate(value):
            if dataclasses.is_dataclass(item):
                _flat('%s[%d]' % (prefix, i), item, row)
            else:
                row['%s[%d]' % (prefix, i)] = str(item.item() if hasattr(item, 'item')
                                                  else item)


def _csv(path):
    with open(path, newline='', encoding='utf-8') as stream:
        rows = list(csv.reader(stream))
    return rows[0], rows[1:]


def _export(bag, out, capsys, *extra):
    code = bag_tool.main(['export', str(bag), '--out', str(out), *extra])
    return code, capsys.readouterr()


@pytest.mark.parametrize('which', ['batch', 'messy'])
def test_export_rows_are_the_messages_rosbags_reads(which, batch_bag, messy_bag, tmp_path,
                                                    capsys):
    bag = batch_bag[0] if which == 'batch' else messy_bag
    code, printed = _export(bag, tmp_path / 'csv', capsys)
    assert code == 0, printed.err
    expected = _rosbags_messages(bag)
    for topic in ('/joint_states', '/ompr/tool_pose', '/ompr/tool_twist',
                  '/ompr/servo_command', '/ompr/contour_error', '/ompr/run_description'):
        path = tmp_path / 'csv' / (topic.strip('/').replace('/', '__') + '.csv')
        header, rows = _csv(path)
        want = []
        for log_time, message in expected[topic]:
            row = {'log_time_ns': str(log_time)}
            _flat('', message, row)
            want.append(row)
        assert header == list(want[0]), topic
        assert len(rows) == len(want), topic              # duplicates are rows too
        assert sorted(rows) == sorted([list(r.values()) for r in want]), topic
        assert [int(r[0]) for r in rows] == sorted(int(r[0]) for r in rows)  # log-time order
        assert '%s: %d rows -> %s' % (topic, len(rows), path) in printed.out
    header, rows = _csv(tmp_path / 'csv' / 'ompr__task_reference.csv')
    task = expected['/ompr/task_reference'][-1][1]
    assert header[:4] == ['time', 'position.x', 'position.y', 'position.z']
    assert len(rows) == task.sample_count
    assert [float(r[0]) for r in rows] == task.time.tolist()
    assert [float(r[3]) for r in rows] == task.position[2::3].tolist()
    if '/ompr/markers' in expected:       # a row per marker, points as JSON (lengths vary)
        header, rows = _csv(tmp_path / 'csv' / 'ompr__markers.csv')
        markers = [m for _, message in expected['/ompr/markers'] for m in message.markers]
        assert len(rows) == len(markers) > 0
        column = {name: i for i, name in enumerate(header)}
        for row, marker in zip(rows, markers):
            assert (row[column['ns']], int(row[column['id']])) == (marker.ns, marker.id)
            assert json.loads(row[column['points']]) == [[p.x, p.y, p.z]
                                                         for p in marker.points]


def test_export_of_one_topic_and_bad_requests(messy_bag, tmp_path, capsys):
    code, printed = _export(messy_bag, tmp_path / 'one', capsys, '--topics', '/ompr/tool_pose')
    assert code == 0, printed.err
    assert os.listdir(tmp_path / 'one') == ['ompr__tool_pose.csv']
    code, printed = _export(messy_bag, tmp_path / 'x', capsys, '--topics', '/ompr/nothing')
    assert code == 1 and 'the bag has no topic /ompr/nothing' in printed.err
    code, printed = _export(tmp_path / 'nowhere', tmp_path / 'y', capsys)
    assert code == 1 and 'does not exist' in printed.err
    bag = Bag(tmp_path / 'widths')                        # a later state has more joints
    bag.put('/joint_states', _state(0, AXIS_NAMES[:4]), T0)
    bag.put('/joint_states', _state(1, AXIS_NAMES), T0 + MS)
    bag.close()
    code, printed = _export(tmp_path / 'widths', tmp_path / 'z', capsys)
    assert code == 1
    assert '/joint_states: the message at log time %d ns has fields' % (T0 + MS) in printed.err
    assert 'position[4]' in printed.err and 'incomplete' in printed.err
