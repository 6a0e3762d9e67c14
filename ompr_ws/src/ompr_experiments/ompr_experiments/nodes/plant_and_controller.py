"""Process `plant_and_controller`: the nodes `servo_plant` and `contour_controller`
composed in one process (ROS 2 composition), for the fastest lock-step exchange.

    ros2 run ompr_experiments plant_and_controller --ros-args --params-file run.yaml

Both nodes keep their names, parameters (their own sections of the parameter files),
topics and QoS; the recorder and every other node see the same graph as with
`ros2 run ompr_sim_plant servo_plant` and `ros2 run ompr_contour_ctrl contour_controller`
started apart. What changes: they share one executor and one DDS participant, so Fast DDS
delivers /joint_states to the controller and /ompr/servo_command to the plant in-process
(no socket, no second process to wake up), and the two no longer compete with the
recorder for the CPUs as two processes (docs/performance.md).

The process ends with the plant (exit 0: run complete, 1: fault, 2: bad configuration of
either node, printed as "<node>: error: ..."). If a callback of either node raises, the
plant brakes to rest, raises a Fault (node_error) and delivers it before the process exits
1 with the traceback: a controller that can no longer answer can no longer be timed out on
by its plant, so the plant is told directly. Use the separate processes when one node must
survive the other (the fault tests of tests/e2e/test_faults.py kill the controller alone).
"""

import sys

from ompr_contour_ctrl.core.controller_config import ControllerConfigError
from ompr_contour_ctrl.nodes import contour_controller
from ompr_contour_ctrl.nodes.contour_controller import ContourControllerNode
from ompr_kinematics.core.robot_model import RobotConfigError
from ompr_kinematics.ros.node_runner import run_node
from ompr_sim_plant.nodes import servo_plant
from ompr_sim_plant.nodes.servo_plant import NODE_NAME, ServoPlantNode

# The composed nodes' own tables: their names and parameter file sections are unchanged.
PARAMETER_TABLES = (servo_plant.PARAMETERS, contour_controller.PARAMETERS)


def main(args=None):
    """Spin both nodes until the plant's run ends; the plant's exit status."""
    return run_node(ServoPlantNode, NODE_NAME, args=args,
                    config_errors=(RobotConfigError, ControllerConfigError),
                    companions=[(ContourControllerNode, contour_controller.NODE_NAME)])


if __name__ == '__main__':
    sys.exit(main())
