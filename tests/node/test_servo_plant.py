"""The servo_plant node in-process against a test node acting as the controller: lock-step
answering, the missing-command fault, rejected bad commands, the real-time handshake and
its named stops (hold, deadline misses), startup
timeout, and a clean SIGTERM of the process."""

import os
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped

from ompr_kinematics.ros.conversions import joint_samples_to_msg
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import AXIS_NAMES, load_robot
from ompr_kinematics.core.samples import TaskSamples
from ompr_msgs.msg import Fault, JointReference, ServoCommand
from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant
from ompr_sim_plant.nodes.servo_plant import (COMMAND_TOPIC, DIAGNOSTICS_QOS,
                                              DIAGNOSTICS_TOPIC, FAULT_QOS, FAULT_TOPIC,
                                              JOINT_REFERENCE_TOPIC, JOINT_STATE_TOPIC,
                                              LATCHED, STREAM, TOOL_POSE_TOPIC,
                                              ServoPlantNode)
from support import REPO, kill_if_running

ROBOT_FILE = str(REPO / 'ompr_ws' / 'src' / 'ompr_kinematics' / 'config' / 'ompr_robot.yaml')
PERIOD_NS = 1_000_000
DURATION = 0.03            # s of reference
SETTLE = 0.01              # s
FINAL_STEP = 40
GARBAGE = b'\x00\x01\x00\x00' + b'\xff' * 40    # a CDR header, then no ServoCommand


def _reference():
    n = 4
    t = np.linspace(0.0, DURATION, n)
    x = 0.035 * t
    S = np.column_stack([x, np.zeros(n), np.full(n, 1.097)])
    task = TaskSamples(time=t, position=S, velocity=np.tile([0.035, 0, 0], (n, 1)),
                       acceleration=np.zeros((n, 3)), tangent=np.tile([1.0, 0, 0], (n, 1)),
                       normal=np.tile([0, 1.0, 0], (n, 1)),
                       binormal=np.tile([0, 0, 1.0], (n, 1)),
                       curvature_radius=np.full(n, np.inf),
                       surface_normal=np.tile([0, 0, 1.0], (n, 1)), path_name='line')
    return OmprRobot(load_robot(ROBOT_FILE)).inverse_solution(task)


REFERENCE = _reference()
Q0 = REFERENCE.position[0]
RAMP = (REFERENCE.position[-1] - REFERENCE.position[0]) / DURATION


def command_for(k):
    """The test controller's command for step k: a ramp along the reference (+ feedforward)."""
    t = min(k * 1e-3, DURATION)
    return Q0 + RAMP * t, (RAMP if k * 1e-3 < DURATION else np.zeros(5))


class Controller(Node):
    """Answers every joint state k with one ServoCommand k (the lock-step protocol);
    `policy(k)` may return 'skip' (no answer), 'nan', 'stale', 'future', 'garbage' (bytes
    that are no ServoCommand) or None."""

    def __init__(self, context, policy=None):
        super().__init__('test_controller', context=context)
        self.policy = policy or (lambda k: None)
        self.states = {}
        self.stamps = []
        self.answered = {}
        self.seen = set()
        self.faults = []
        self.diagnostics = []
        self.poses = []
        self.pub = self.create_publisher(ServoCommand, COMMAND_TOPIC, STREAM)
        self.ref_pub = self.create_publisher(JointReference, JOINT_REFERENCE_TOPIC, LATCHED)
        self.create_subscription(JointState, JOINT_STATE_TOPIC, self.on_state, STREAM)
        self.create_subscription(Fault, FAULT_TOPIC, self.faults.append, FAULT_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self.diagnostics.append,
                                 DIAGNOSTICS_QOS)
        self.create_subscription(PoseStamped, TOOL_POSE_TOPIC, self.poses.append, STREAM)

    def send_reference(self):
        self.ref_pub.publish(joint_samples_to_msg(REFERENCE))

    def make(self, k, index=None, nan=False):
        pos, vel = command_for(k)
        msg = ServoCommand()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * PERIOD_NS, 10 ** 9)
        msg.step_index = k if index is None else index
        msg.mode = ServoCommand.MODE_RUN
        msg.position_reference = pos
        msg.velocity_feedforward = vel
        if nan:
            msg.position_reference[1] = float('nan')
        return msg

    def on_state(self, msg):
        stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
        k, rest = divmod(stamp, PERIOD_NS)
        assert rest == 0
        self.stamps.append(stamp)
        self.states[k] = (list(msg.name), np.array(msg.position), np.array(msg.velocity),
                          np.array(msg.effort))
        if k in self.answered:
            self.pub.publish(self.answered[k])       # a republished state: the same answer
            return
        action = self.policy(k) if k not in self.seen else None
        self.seen.add(k)
        if action == 'skip':
            self.seen.discard(k)
            return
        if action == 'nan':
            self.pub.publish(self.make(k, nan=True))
        elif action == 'stale':
            self.pub.publish(self.make(k, index=max(k - 2, 0)))
        elif action == 'future':
            self.pub.publish(self.make(k, index=k + 5))
        elif action == 'garbage':
            self.pub.publish(GARBAGE)
        if action in ('nan', 'stale', 'future', 'garbage'):
            return                                  # the valid answer comes on republish
        self.answered[k] = self.make(k)
        self.pub.publish(self.answered[k])


class Graph:
    def __init__(self, context, policy=None, **params):
        values = dict(robot_file=ROBOT_FILE, settle_time=SETTLE, command_timeout=3.0,
                      republish_period=0.05, startup_timeout=20.0, seed=3)
        values.update(params)
        self.plant = ServoPlantNode(context=context, parameter_overrides=[
            Parameter(name, value=value) for name, value in values.items()])
        self.controller = Controller(context, policy)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.plant)
        self.executor.add_node(self.controller)

    def close(self):
        self.executor.shutdown()
        self.controller.destroy_node()
        self.plant.destroy_node()


@pytest.fixture
def graph(ros_context):
    made = []

    def make(policy=None, **params):
        made.append(Graph(ros_context, policy, **params))
        return made[-1]

    yield make
    for g in made:
        g.close()


def _batch_positions(commands):
    """The same run in the core alone (no ROS): the node must add no numerical difference."""
    plant = ServoPlant(load_robot(ROBOT_FILE), PlantOptions(seed=3))
    plant.reset(Q0)
    out = [plant.state.position.copy()]
    for k in commands:
        pos, vel = command_for(k)
        out.append(plant.step(PlantCommand(position_reference=pos,
                                           velocity_feedforward=vel)).position.copy())
    return out


def test_lockstep_answers_step_by_step_and_finishes(graph, spin_until):
    g = graph()
    g.controller.send_reference()
    assert spin_until(g.executor, lambda: g.plant.done, 60.0), 'the run did not finish'
    assert g.plant.exit_code == 0
    assert spin_until(g.executor, lambda: FINAL_STEP in g.controller.states, 5.0)
    states = g.controller.states
    assert sorted(states) == list(range(FINAL_STEP + 1))
    assert g.plant.final_step == FINAL_STEP
    name, pos, vel, eff = states[0]
    assert name == list(AXIS_NAMES)
    assert np.array_equal(pos, Q0)                       # starts at the first pose, at rest
    assert np.all(vel == 0.0)
    G = OmprRobot(load_robot(ROBOT_FILE)).dynamics.static_leg_forces(
        REFERENCE.platform_position[0])
    assert np.allclose(eff[:3], G, rtol=1e-9)
    # bitwise the same as the core run with the same commands
    batch = _batch_positions(range(FINAL_STEP))
    for k in range(FINAL_STEP + 1):
        assert np.array_equal(states[k][1], batch[k]), k
    assert g.plant.stats['applied'] == FINAL_STEP and g.plant.stats['rejected'] == 0
    assert not [f for f in g.controller.faults if f.severity >= Fault.SEVERITY_HOLD]
    assert g.controller.poses and g.controller.poses[-1].header.frame_id == 'world'


def test_missing_command_raises_the_fault_and_stops(graph, spin_until):
    g = graph(policy=lambda k: 'skip' if k >= 5 else None, command_timeout=0.3)
    g.controller.send_reference()
    assert spin_until(g.executor, lambda: g.plant.done, 30.0)
    assert g.plant.exit_code == 1
    assert spin_until(g.executor, lambda: any(f.code == 'command_timeout'
                                              for f in g.controller.faults)
                      and max(g.controller.states) > 5, 5.0)
    fault = [f for f in g.controller.faults if f.code == 'command_timeout'][0]
    assert fault.severity == Fault.SEVERITY_STOP
    assert fault.node == 'servo_plant'
    assert 'step 5' in fault.message
    # it braked: the last published state is at rest, past step 5
    last = max(g.controller.states)
    assert last > 5
    assert np.max(np.abs(g.controller.states[last][2][:3])) < 1e-5
    assert g.plant.stats['applied'] == 5


def test_bad_commands_are_rejected_and_not_applied(graph, spin_until):
    bad = {3: 'nan', 6: 'future', 9: 'stale', 12: 'garbage'}
    g = graph(policy=lambda k: bad.get(k))
    g.controller.send_reference()
    assert spin_until(g.executor, lambda: g.plant.done, 60.0)
    assert g.plant.exit_code == 0
    assert spin_until(g.executor, lambda: FINAL_STEP in g.controller.states, 5.0)
    st = g.plant.stats
    assert st['rejected'] == 3                   # the NaN, the future one and the garbage
    assert st['future'] == 1
    assert st['ignored_old'] >= 1                        # the stale one (older index)
    assert spin_until(g.executor, lambda: {'bad_command', 'future_step_index'} <=
                      {f.code for f in g.controller.faults}, 5.0)
    assert all(f.severity == Fault.SEVERITY_WARN for f in g.controller.faults)
    # nothing bad was applied: the states equal the core run with the valid commands only
    batch = _batch_positions(range(FINAL_STEP))
    for k in range(FINAL_STEP + 1):
        assert np.array_equal(g.controller.states[k][1], batch[k]), k


def test_startup_timeout_without_a_reference(graph, spin_until):
    g = graph(startup_timeout=0.3)
    assert spin_until(g.executor, lambda: g.plant.done, 10.0)
    assert g.plant.exit_code == 1
    assert spin_until(g.executor, lambda: any(f.code == 'startup_timeout'
                                              for f in g.controller.faults), 5.0)
    assert not g.controller.states


def test_realtime_starts_its_clock_only_when_state_0_is_answered(graph, spin_until):
    """The readiness handshake: state 0 is republished until the controller answers it (here
    only at its third sight), and only then do the wall-clock periods start: no period
    without a command, no hold."""
    sights = []

    def policy(k):
        if k == 0:
            sights.append(k)
            return 'skip' if len(sights) < 3 else None
        return None
    g = graph(policy=policy, mode='realtime', republish_period=0.02,
              deadline_miss_limit=1.0, stale_command_limit=1.0)
    g.controller.send_reference()
    assert spin_until(g.executor, lambda: g.plant.done, 60.0)
    assert g.plant.exit_code == 0
    assert spin_until(g.executor, lambda: FINAL_STEP in g.controller.states, 5.0)
    assert len(sights) == 3 and g.plant.stats['republished'] >= 2
    first_later = next(i for i, stamp in enumerate(g.controller.stamps) if stamp > 0)
    assert g.controller.stamps[:first_later] == [0] * first_later and first_later >= 3
    st = g.plant.stats
    assert st['missing'] == 0 and st['held'] == 0 and st['applied'] == FINAL_STEP


def test_realtime_stops_when_the_plant_has_to_hold(graph, spin_until):
    g = graph(policy=lambda k: 'skip' if k >= 10 else None, mode='realtime',
              stale_command_limit=0.005, deadline_miss_limit=1.0, diagnostics_period=0.05)
    g.controller.send_reference()
    assert spin_until(g.executor, lambda: g.plant.done, 60.0)
    assert g.plant.exit_code == 1
    assert spin_until(g.executor, lambda: any(f.code == 'realtime_hold'
                                              for f in g.controller.faults), 5.0)
    fault = [f for f in g.controller.faults if f.code == 'realtime_hold'][0]
    assert fault.severity == Fault.SEVERITY_STOP and fault.node == 'servo_plant'
    assert 'the plant had to hold at step' in fault.message
    st = g.plant.stats
    assert st['stale'] == 1 and st['held'] == 1 and st['late'] >= 5
    assert spin_until(g.executor, lambda: any(
        kv.key == 'worst_late_steps' and int(kv.value) >= 6 for d in g.controller.diagnostics
        for s in d.status for kv in s.values), 5.0)
    last = max(g.controller.states)
    assert np.max(np.abs(g.controller.states[last][2][:3])) < 1e-5   # braked to rest


def test_realtime_stops_on_more_deadline_misses_than_allowed(graph, spin_until):
    """Every odd state unanswered: the plant applies the previous command (late by one
    step) in every second period, more than deadline_miss_limit 0.1 of 40 periods allow."""
    g = graph(policy=lambda k: 'skip' if k % 2 else None, mode='realtime',
              stale_command_limit=1.0, deadline_miss_limit=0.1)
    g.controller.send_reference()
    assert spin_until(g.executor, lambda: g.plant.done, 60.0)
    assert g.plant.exit_code == 1
    assert g.plant.allowed_misses == 4
    st = g.plant.stats
    # it stops at the first miss beyond the allowed 4; a busy machine may delay an answer
    # by more than one step (worst lateness), never to a hold (stale_command_limit 1 s)
    assert st['late'] == 5 and st['missing'] == 0 and st['held'] == 0
    assert st['worst_late_steps'] >= 1
    assert spin_until(g.executor, lambda: any(f.code == 'deadline_misses'
                                              for f in g.controller.faults), 5.0)
    fault = [f for f in g.controller.faults if f.code == 'deadline_misses'][0]
    assert fault.severity == Fault.SEVERITY_STOP
    assert '5 control periods missed their deadline' in fault.message


def test_process_exits_cleanly_on_sigterm(ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), PYTHONUNBUFFERED='1')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ompr_sim_plant.nodes.servo_plant', '--ros-args', '-p',
         'robot_file:=%s' % ROBOT_FILE, '-p', 'startup_timeout:=0.0'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    output = b''
    deadline = time.monotonic() + 60.0
    try:
        while b'waiting for the joint reference' not in output:
            remaining = deadline - time.monotonic()
            assert remaining > 0, output.decode(errors='replace')
            ready, _, _ = select.select([proc.stdout], [], [], remaining)
            if ready:
                chunk = os.read(proc.stdout.fileno(), 4096)
                assert chunk, 'the node exited early: %s' % output.decode(errors='replace')
                output += chunk
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=30.0)
        output += rest
    finally:
        kill_if_running(proc)
    assert proc.returncode == 143, output.decode(errors='replace')    # terminated
    assert b'Traceback' not in output
