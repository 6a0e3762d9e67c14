"""Fuzz test of the node graph: a rogue node of the test process, on the run's domain,
publishes during a short run (scripts/run_experiment.sh, every node its own process) on
every topic a node of the graph subscribes to: random bytes, truncated CDR, and valid
but wrong messages (NaN, wrong sizes and names, past and future step indices,
out-of-stroke references, an empty and a second task reference, a second joint
reference).

- foreign_writers: reject (default): the run completes with the tool trajectory of the
  same run without the rogue (the batch mode's, to 1e-9 m: tests/e2e/test_determinism.py
  shows batch == graph), every rogue message counted as dropped by each lock-step node
  (their last /diagnostics status in the bag), the rogue reported by name and GID, no
  node exits with a traceback, and `bag_tool report --json` reads the bag, counting the
  undecodable messages per topic;
- foreign_writers: fault: the run ends in the named fault with the plant braked.
"""

import json
import math
import random
import subprocess

import numpy as np
import pytest
import yaml
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile,
                       QoSReliabilityPolicy)

from support import ScriptRun as Run

pytestmark = pytest.mark.e2e

PERIOD_NS = 1_000_000
NEWEST = QoSProfile(depth=1, history=QoSHistoryPolicy.KEEP_LAST,
                    reliability=QoSReliabilityPolicy.RELIABLE)
ROGUE_LATCHED = QoSProfile(depth=100, history=QoSHistoryPolicy.KEEP_LAST,
                           reliability=QoSReliabilityPolicy.RELIABLE,
                           durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
ROGUE_STREAM = QoSProfile(depth=1000, history=QoSHistoryPolicy.KEEP_LAST,
                          reliability=QoSReliabilityPolicy.RELIABLE)


def write_params(path, duration, **nodes):
    sections = {'trajectory_planner': {'ros__parameters': {
        'arc.sweep': 2.0 * math.pi * duration / 20.0, 'duration': duration}}}
    for node, values in nodes.items():
        sections[node] = {'ros__parameters': values}
    path.write_text(yaml.safe_dump(sections))
    return path


class Rogue:
    """A node of the test process in the run's domain, and a second one (a participant of
    its own) following the plant's states: Fast DDS refuses to publish bytes that are no
    message to a reader of the same participant."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.follower_context = rclpy.Context()
        rclpy.init(context=self.follower_context)
        self.node = rclpy.create_node('rogue', context=self.context)
        self.follower = rclpy.create_node('rogue_follower', context=self.follower_context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.follower_executor = SingleThreadedExecutor(context=self.follower_context)
        self.follower_executor.add_node(self.follower)
        self.states = []
        self.follower.create_subscription(JointState, '/joint_states', self.states.append,
                                          NEWEST)
        self.publishers = {}

    def step(self):
        """The newest plant step seen (-1 before any)."""
        if not self.states:
            return -1
        stamp = self.states[-1].header.stamp
        return (stamp.sec * 10 ** 9 + stamp.nanosec) // PERIOD_NS

    def publisher(self, topic, msg_type, qos):
        if topic not in self.publishers:
            self.publishers[topic] = self.node.create_publisher(msg_type, topic, qos)
        return self.publishers[topic]

    def spin_until(self, condition, timeout):
        import time
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not condition():
            self.executor.spin_once(timeout_sec=0.001)
            self.follower_executor.spin_once(timeout_sec=0.001)
        return condition()

    def close(self):
        for executor, node, context in ((self.executor, self.node, self.context),
                                        (self.follower_executor, self.follower,
                                         self.follower_context)):
            executor.shutdown()
            node.destroy_node()
            context.try_shutdown()


def _stamp(msg, k):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * PERIOD_NS, 10 ** 9)
    return msg


def payloads(k, q0):
    """{topic: (type, qos, [message or bytes, ...])}: what the rogue sends when the plant is
    at step k (q0: a pose within the strokes)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from ompr_contour_ctrl.core.trajectories import build_trajectory
    from ompr_kinematics.ros.conversions import joint_samples_to_msg, task_samples_to_msg
    from ompr_kinematics.core.robot import OmprRobot
    from ompr_kinematics.core.robot_model import AXIS_NAMES, load_robot
    from ompr_msgs.msg import (ContourError, Fault, JointReference, ServoCommand,
                               TaskReference)
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    rng = random.Random(18)

    def garbage(valid):
        data = serialize_message(valid)
        return [rng.randbytes(n) for n in (1, 7, 64, 300)] + [data[:len(data) // 2],
                                                             data[:-3]]

    def state(step, names=AXIS_NAMES, q=None, size=5):
        msg = _stamp(JointState(), step)
        msg.name = list(names)
        values = list(q0 if q is None else q)[:size]
        msg.position, msg.velocity, msg.effort = values, [0.0] * size, [0.0] * size
        return msg

    nan_q = list(q0)
    nan_q[1] = math.nan
    far = list(q0)
    far[0] = 5.0                                  # m: beyond every leg's stroke
    states = garbage(state(k)) + [
        state(k + 1, q=nan_q), state(k + 1, size=4), state(k + 1, names=AXIS_NAMES[::-1][:4] +
                                                           ('elbow',)),
        state(k - 50), state(k + 100), state(k + 2, q=far)]

    def command(step, position=None, mode=ServoCommand.MODE_RUN, index=None):
        msg = _stamp(ServoCommand(), step)
        msg.step_index = step if index is None else index
        msg.mode = mode
        msg.position_reference[:] = list(q0 if position is None else position)
        return msg
    commands = garbage(command(k)) + [
        command(k + 1, nan_q), command(k + 1, mode=7), command(k - 50), command(k + 100),
        command(k + 1, far), command(k + 1, index=k + 3), command(k + 1)]

    robot = OmprRobot(load_robot())
    line = build_trajectory('line', duration=1.0)
    second_task = task_samples_to_msg(line)
    second_joints = joint_samples_to_msg(robot.inverse_solution(line))
    tasks = garbage(second_task) + [TaskReference(), second_task]
    joints = garbage(second_joints) + [JointReference(), second_joints]

    error = _stamp(ContourError(), k)
    error.step_index = k
    error.magnitude = math.nan
    errors = garbage(error) + [error]
    pose = _stamp(PoseStamped(), k)
    pose.pose.position.x = math.nan
    return {
        '/joint_states': (JointState, ROGUE_STREAM, states),
        '/ompr/servo_command': (ServoCommand, ROGUE_STREAM, commands),
        '/ompr/task_reference': (TaskReference, ROGUE_LATCHED, tasks),
        '/ompr/joint_reference': (JointReference, ROGUE_LATCHED, joints),
        '/ompr/contour_error': (ContourError, ROGUE_STREAM, errors),
        '/ompr/tool_pose': (PoseStamped, ROGUE_STREAM, garbage(pose) + [pose]),
        '/ompr/tool_twist': (TwistStamped, ROGUE_STREAM, garbage(TwistStamped())),
        '/ompr/fault': (Fault, ROGUE_LATCHED, garbage(Fault())),
        '/diagnostics': (DiagnosticArray, ROGUE_STREAM, garbage(DiagnosticArray())),
        '/clock': (Clock, QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT),
                   [rng.randbytes(16), b'\x00\x01\x00\x00\x01']),
    }


def attack(rogue, run, start_step=100):
    """When the plant passes `start_step`: every payload once, each reliable publisher
    matched and acknowledged. Returns {topic: (type, [payload, ...])} sent."""
    from rclpy.duration import Duration
    assert rogue.spin_until(lambda: rogue.step() >= start_step or
                            run.process.poll() is not None, 120), run.finish()
    k = rogue.step()
    q0 = np.array(rogue.states[-1].position)
    sent = payloads(k, q0)
    for topic, (msg_type, qos, items) in sent.items():
        publisher = rogue.publisher(topic, msg_type, qos)
        assert rogue.spin_until(lambda: publisher.get_subscription_count() > 0, 20), topic
    from rclpy._rclpy_pybind11 import RCLError
    for topic, (msg_type, qos, items) in sent.items():
        on_wire = []
        for item in items:
            try:
                rogue.publishers[topic].publish(item)
            except RCLError:        # Fast DDS refuses bytes no plain (fixed-size) type has
                continue
            on_wire.append(item)
            rogue.spin_until(lambda: False, 0.002)
        items[:] = on_wire
    for topic, (msg_type, qos, items) in sent.items():
        if qos.reliability == QoSReliabilityPolicy.RELIABLE:
            assert rogue.publishers[topic].wait_for_all_acked(Duration(seconds=10)), topic
    return {topic: (msg_type, items) for topic, (msg_type, _, items) in sent.items()}


def undecodable(msg_type, items):
    """How many of `items` rclpy's deserializer refuses (independent of the bag tools)."""
    from rclpy.serialization import deserialize_message
    count = 0
    for item in items:
        if isinstance(item, bytes):
            try:
                deserialize_message(item, msg_type)
            except Exception:
                count += 1
    return count


def last_input_status(bag):
    """{node: {key: value}} of each node's last '<node>: inputs' (or plant) status."""
    from diagnostic_msgs.msg import DiagnosticArray
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from ompr_experiments.bag_reader import mcap_file
    out = {}
    with open(mcap_file(str(bag)), 'rb') as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=['/diagnostics']):
            try:
                array_msg = deserialize_message(message.data, DiagnosticArray)
            except Exception:
                continue                               # the rogue's bytes
            for status in array_msg.status:
                node = status.name.split(':')[0]
                if node in ('contour_controller', 'servo_plant', 'serial_inverse_solver',
                            'marker_publisher'):
                    out[node] = {kv.key: kv.value for kv in status.values}
    return out


def logs(bag):
    return {path.stem: path.read_text(errors='replace') for path in (bag / 'logs').glob('*.log')}


def test_rogue_on_every_topic_is_dropped_and_the_run_is_the_clean_one(tmp_path):
    params = write_params(tmp_path / 'p.yaml', 2.0, servo_plant={'expected_subscribers': 3})
    bag = tmp_path / 'bag'
    rogue = Rogue()
    run = Run(tmp_path, '--path', 'arc', '--strategy', 'ff_ccc', '--out', bag, '--params',
              params)
    try:
        sent = attack(rogue, run)
    finally:
        rogue.close()
    code, out, err = run.finish()
    texts = logs(bag)
    assert code == 0, out + err + texts.get('servo_plant', '')[-3000:]
    for node, text in texts.items():
        assert 'Traceback' not in text, (node, text[-3000:])
    # every rogue message dropped by every lock-step node that takes the topic
    status = last_input_status(bag)
    expected = {'contour_controller': ('/joint_states', '/ompr/joint_reference'),
                'servo_plant': ('/ompr/servo_command', '/ompr/joint_reference'),
                'serial_inverse_solver': ('/ompr/task_reference',)}
    for node, topics in expected.items():
        for topic in topics:
            assert int(status[node]['foreign_dropped.%s' % topic]) == len(sent[topic][1]), \
                (node, topic, status[node])
            reported = [v for key, v in status[node].items()
                        if key.startswith('foreign_writer.%s.' % topic)]
            assert len(reported) == 1 and '/rogue' in reported[0], status[node]
    assert 'a second publisher on /joint_states: node /rogue, GID 01.0f.' in \
        texts['contour_controller'], texts['contour_controller'][-3000:]
    # the motion is the clean run's: the batch mode with the same parameters
    from ompr_experiments.bag_reader import read_run
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    graph = read_run(str(bag))
    clean = run_batch_parameters(batch_parameters('arc', 'ff_ccc', str(tmp_path / 'b'),
                                                  params=str(params)))
    steps = np.rint(graph.tool_time / 1e-3).astype(int)
    assert steps[-1] == clean.tool_position.shape[0] - 1
    assert np.abs(graph.tool_position - clean.tool_position[steps]).max() <= 1e-9
    # bag_tool report reads the bag and counts the undecodable messages per topic
    report = subprocess.run(['ros2', 'run', 'ompr_experiments', 'bag_tool', 'report',
                             str(bag), '--json'], capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr
    metrics = json.loads(report.stdout)
    skipped = metrics['skipped_messages']
    for topic in ('/joint_states', '/ompr/servo_command', '/ompr/contour_error',
                  '/ompr/tool_pose', '/ompr/tool_twist', '/ompr/fault'):
        msg_type, items = sent[topic]
        # (the bag tools' fast CDR readers and rclpy's deserializer may disagree on one
        # truncated message: at most what rclpy refuses, and some)
        assert 0 < skipped[topic]['undecodable'] <= undecodable(msg_type, items), \
            (topic, skipped)
    assert skipped['/joint_states']['invalid'] >= 3          # NaN, 4 values, wrong names
    assert 'skipped' in report.stderr and 'undecodable' in report.stderr
    assert 'try `bag_tool repair`' not in report.stderr


def test_foreign_writer_fault_policy_stops_the_run_with_the_plant_braked(tmp_path):
    params = write_params(tmp_path / 'p.yaml', 1.5,
                          servo_plant={'expected_subscribers': 3, 'foreign_writers': 'fault'},
                          contour_controller={'foreign_writers': 'fault'})
    bag = tmp_path / 'bag'
    rogue = Rogue()
    run = Run(tmp_path, '--path', 'arc', '--strategy', 'pid', '--out', bag, '--params',
              params)
    try:
        from ompr_msgs.msg import ServoCommand
        assert rogue.spin_until(lambda: rogue.step() >= 100 or run.process.poll() is not None,
                                120), run.finish()
        publisher = rogue.publisher('/ompr/servo_command', ServoCommand, ROGUE_STREAM)
        assert rogue.spin_until(lambda: publisher.get_subscription_count() >= 2, 20)
        publisher.publish(b'\x00\x01\x00\x00' + b'\x07' * 30)
        rogue.spin_until(lambda: run.process.poll() is not None, 60)
    finally:
        rogue.close()
    code, out, err = run.finish()
    assert code == 1, out + err
    texts = logs(bag)
    for node, text in texts.items():
        assert 'Traceback' not in text, (node, text[-3000:])
    plant = texts['servo_plant']
    assert 'foreign_writer: a second publisher on /ompr/servo_command: node /rogue' in plant
    assert 'braked to rest at step' in plant, plant[-3000:]
    from ompr_experiments.bag_reader import read_messages
    faults = [m for _, m in read_messages(str(bag), ['/ompr/fault'])['/ompr/fault']]
    assert any(f.code == 'foreign_writer' and f.node == 'servo_plant' and f.severity == 3
               for f in faults), [(f.node, f.code) for f in faults]
