"""The composed process `ros2 run ompr_experiments plant_and_controller` (the plant and
the controller in one process, node_runner.run_node with companions): a bad parameter of
either node is named with its node and exits 2 before anything moves, and when a callback
in the process raises, the plant first raises its Fault (node_error) and delivers it, then
the process exits 1 with the traceback. The composed lock-step run itself is in
tests/e2e/test_determinism.py (the same trajectory as the batch mode)."""

import os
import subprocess
import textwrap

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from support import kill_if_running, run_python

from ompr_kinematics.ros.qos import FAULT_QOS
from ompr_msgs.msg import Fault

COMMAND = ['ros2', 'run', 'ompr_experiments', 'plant_and_controller']


def _env(domain):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')


@pytest.mark.parametrize('node, key, value, expected', [
    ('contour_controller', 'strategy', 'bogus', "strategy of node contour_controller: "
     "'bogus' is not one of pid, ccc, ff_ccc, ff_ccc_ilc"),
    ('servo_plant', 'sead', 3, "unknown parameter 'sead'"),
    ('servo_plant', 'mass_scale', 'heavy', "mass_scale of node servo_plant: 'heavy' is a "
     "string; must be a double in [0.1, 10]"),
])
def test_a_bad_parameter_of_either_node_is_named_with_its_node(ros_domain_id, tmp_path,
                                                               node, key, value, expected):
    params = tmp_path / 'params.yaml'
    params.write_text('%s:\n  ros__parameters:\n    %s: %s\n' % (node, key, value))
    result = subprocess.run(COMMAND + ['--ros-args', '--params-file', str(params)],
                            capture_output=True, text=True, timeout=120,
                            env=_env(ros_domain_id))
    assert result.returncode == 2, result.stdout + result.stderr
    assert '%s: error:' % node in result.stderr and expected in result.stderr
    assert 'Traceback' not in result.stderr


# The plant and the controller composed with one more node whose timer raises once the
# test's fault subscriber is matched: a failure of any callback in the process.
FAILING_PROCESS = textwrap.dedent('''
    import sys
    from rclpy.node import Node
    from ompr_contour_ctrl.nodes.contour_controller import ContourControllerNode
    from ompr_kinematics.ros.node_runner import run_node
    from ompr_sim_plant.nodes.servo_plant import ServoPlantNode

    class FailingNode(Node):
        def __init__(self):
            super().__init__('failing_node')
            self.matched = 0
            self.create_timer(0.05, self.tick)

        def tick(self):
            if self.count_subscribers('/ompr/fault') > 0:
                self.matched += 1
            if self.matched > 4:
                raise RuntimeError('injected failure of a composed node')

    sys.exit(run_node(ServoPlantNode, 'servo_plant', args=sys.argv,
                      companions=[(ContourControllerNode, 'contour_controller'),
                                  (FailingNode, 'failing_node')]))
''')


def test_a_failing_callback_makes_the_plant_raise_its_fault_first(ros_context, spin_until):
    node = rclpy.create_node('fault_listener', context=ros_context)
    faults = []
    node.create_subscription(Fault, '/ompr/fault', faults.append, FAULT_QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    process = run_python(FAILING_PROCESS, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)             # the session's domain, as ros_context's
    try:
        assert spin_until(executor, lambda: any(f.code == 'node_error' for f in faults),
                          60.0), 'no node_error fault'
        out, err = process.communicate(timeout=60)
    finally:
        kill_if_running(process)
        executor.shutdown()
        node.destroy_node()
    fault = [f for f in faults if f.code == 'node_error'][0]
    assert fault.node == 'servo_plant' and fault.severity == Fault.SEVERITY_STOP
    assert 'RuntimeError: injected failure of a composed node' in fault.message
    assert process.returncode == 1, out + err
    assert 'Traceback' in err and 'injected failure of a composed node' in err
