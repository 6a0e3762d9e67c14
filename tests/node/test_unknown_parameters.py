"""Every node of the graph refuses a parameter it does not have (rclpy alone ignores it),
naming the key; each node's PARAMETER_NAMES table (what prepare_run checks parameter files
against before any node starts) is exactly what the node declares; the shared executor."""

import pytest
from rclpy.parameter import Parameter

from ompr_kinematics.ros.node_runner import UnknownParameterError, make_executor
from ompr_kinematics.ros.parameter_table import ROS_OWN_PARAMETERS, unknown_parameters


def _nodes():
    from ompr_contour_ctrl.nodes import contour_controller
    from ompr_experiments.nodes import recorder
    from ompr_kinematics.nodes import serial_inverse_solver
    from ompr_sim_plant.nodes import servo_plant
    return {
        'servo_plant': (servo_plant.ServoPlantNode, servo_plant.PARAMETER_NAMES),
        'contour_controller': (contour_controller.ContourControllerNode,
                               contour_controller.PARAMETER_NAMES),
        'serial_inverse_solver': (serial_inverse_solver.SerialInverseSolver,
                                  serial_inverse_solver.PARAMETER_NAMES),
        'recorder': (recorder.Recorder, recorder.PARAMETER_NAMES),
    }


@pytest.mark.parametrize('name', ['servo_plant', 'contour_controller',
                                  'serial_inverse_solver', 'recorder'])
def test_node_rejects_an_unknown_parameter_naming_it(ros_context, name, tmp_path):
    cls, _ = _nodes()[name]
    with pytest.raises((UnknownParameterError, Exception)) as caught:
        cls(context=ros_context, parameter_overrides=[Parameter('sead', value=3)])
    assert "'sead'" in str(caught.value) and 'unknown parameter' in str(caught.value)
    # the refused node left nothing in the graph (a half-built plant or controller with
    # its latched subscriptions made the next graph run of the domain hang)
    import time
    import rclpy
    probe = rclpy.create_node('probe_%s' % name, context=ros_context)
    try:
        deadline = time.monotonic() + 5.0
        while name in probe.get_node_names() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert name not in probe.get_node_names()
        for topic in ('/ompr/joint_reference', '/joint_states', '/ompr/servo_command'):
            assert probe.count_subscribers(topic) == 0, topic
            assert probe.count_publishers(topic) == 0, topic
    finally:
        probe.destroy_node()


@pytest.mark.parametrize('name', ['servo_plant', 'contour_controller',
                                  'serial_inverse_solver', 'recorder'])
def test_parameter_table_is_what_the_node_declares(ros_context, name, tmp_path):
    cls, table = _nodes()[name]
    overrides = [Parameter('output', value=str(tmp_path / 'bag'))] if name == 'recorder' else []
    node = cls(context=ros_context, parameter_overrides=overrides)
    try:
        declared = set(node._parameters) - ROS_OWN_PARAMETERS
        assert declared == set(table)
        # rclpy's own parameters are accepted
        assert unknown_parameters({'use_sim_time': True}, table) == []
    finally:
        if name == 'recorder':
            node.close()
        node.destroy_node()


def test_unknown_parameters_helper():
    assert unknown_parameters({'a': 1, 'b': 2, 'use_sim_time': 0,
                               'qos_overrides./x.publisher.depth': 3}, ['a']) == ['b']


def test_events_executor_by_default_single_on_request(ros_context, monkeypatch):
    executor = make_executor(context=ros_context)
    assert type(executor).__name__ == 'EventsExecutor'
    executor.shutdown()
    monkeypatch.setenv('OMPR_EXECUTOR', 'single')
    executor = make_executor(context=ros_context)
    assert type(executor).__name__ == 'SingleThreadedExecutor'
    executor.shutdown()
    monkeypatch.setenv('OMPR_EXECUTOR', 'bogus')
    with pytest.raises(ValueError):
        make_executor(context=ros_context)
