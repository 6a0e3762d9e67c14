"""A strategy that fails is contained (docs/strategies.md, "When a strategy fails"): the
servo_plant and contour_controller nodes in one executor, the controller running a
strategy that raises, or returns a NaN command, at step 30. The controller publishes a
Fault (strategy_error) naming the strategy and the step, answers that state and every
later one with MODE_HOLD, never sends the bad command (the plant rejects nothing), and the
plant holds: it brakes to rest and the run ends."""

import math

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ompr_contour_ctrl.core.strategies import Strategy, registry
from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_contour_ctrl.nodes.contour_controller import ContourControllerNode
from ompr_kinematics.ros.conversions import joint_samples_to_msg
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import load_robot
from ompr_kinematics.ros.qos import FAULT_QOS, LATCHED, STREAM
from ompr_msgs.msg import Fault, JointReference, ServoCommand
from ompr_sim_plant.nodes.servo_plant import ServoPlantNode

FAIL_AT = 30
TASK = build_trajectory('arc', duration=0.3, **{'arc.sweep': 2 * math.pi * 0.3 / 20})
REFERENCE = OmprRobot(load_robot()).inverse_solution(TASK)


class RaisingStrategy(Strategy):
    """pid's command until FAIL_AT, then an exception."""

    def step(self, sample, measured, command):
        if sample.k >= FAIL_AT:
            raise ZeroDivisionError('injected failure')


class NanStrategy(Strategy):
    """pid's command until FAIL_AT, then NaN in the legs' compensation."""

    def step(self, sample, measured, command):
        if sample.k >= FAIL_AT:
            command.compensation[1] = float('nan')


@pytest.fixture(params=[('raising_test_strategy', RaisingStrategy, 'ZeroDivisionError'),
                        ('nan_test_strategy', NanStrategy, 'compensation[1] = nan')],
                ids=['raises', 'nan'])
def failing(request):
    name, cls, reason = request.param
    registry.register(name, cls)
    yield name, reason
    registry.unregister(name)


def test_a_failing_strategy_is_contained(ros_context, spin_until, failing):
    name, reason = failing
    plant = ServoPlantNode(context=ros_context, parameter_overrides=[
        Parameter('settle_time', value=0.2), Parameter('command_timeout', value=5.0)])
    controller = ContourControllerNode(context=ros_context, parameter_overrides=[
        Parameter('strategy', value=name)])
    peer = rclpy.create_node('test_peer', context=ros_context)
    faults, commands, states = [], [], []
    reference_pub = peer.create_publisher(JointReference, '/ompr/joint_reference', LATCHED)
    peer.create_subscription(Fault, '/ompr/fault', faults.append, FAULT_QOS)
    peer.create_subscription(ServoCommand, '/ompr/servo_command', commands.append, STREAM)
    peer.create_subscription(JointState, '/joint_states', states.append, STREAM)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (plant, controller, peer):
        executor.add_node(node)
    try:
        reference_pub.publish(joint_samples_to_msg(REFERENCE))
        assert spin_until(executor, lambda: plant.done, 120.0), 'the run did not end'
        assert spin_until(executor, lambda: {'strategy_error', 'hold_commanded'}
                          <= {f.code for f in faults} and states
                          and states[-1].header.stamp.nanosec
                          == plant.k * 1_000_000 % 1_000_000_000, 10.0)
    finally:
        executor.shutdown()
        for node in (plant, controller, peer):
            node.destroy_node()
    fault = next(f for f in faults if f.code == 'strategy_error')
    assert fault.node == 'contour_controller' and fault.step_index == FAIL_AT
    assert fault.severity == Fault.SEVERITY_HOLD
    assert name in fault.message and 'step %d' % FAIL_AT in fault.message
    assert reason in fault.message and 'holding' in fault.message
    by_step = {}
    for c in commands:
        by_step.setdefault(c.step_index, c.mode)
        assert np.all(np.isfinite(c.position_reference)) and \
            np.all(np.isfinite(c.compensation))                 # never the bad command
    assert all(by_step[k] == ServoCommand.MODE_RUN for k in range(FAIL_AT))
    assert all(mode == ServoCommand.MODE_HOLD for k, mode in by_step.items() if k >= FAIL_AT)
    assert plant.stats['rejected'] == 0
    stop = next(f for f in faults if f.code == 'hold_commanded')   # the plant stopped
    assert stop.node == 'servo_plant' and plant.exit_code == 1
    assert plant.k > FAIL_AT                            # braked to rest, then stopped
    assert np.abs(np.asarray(states[-1].velocity)[:3]).max() < 1e-4   # braked to rest
