"""Compile (or load from numba's cache) the hot-path kernels of the plant and the
controller by building one of each: `python -m ompr_experiments.warm_up`.

scripts/setup.sh runs it after every colcon build, so that no node pays the first
compilation (about 30 s) at start-up.
"""

import sys
import time


def main():
    started = time.monotonic()
    from ompr_contour_ctrl.core.controller import ContourController
    from ompr_contour_ctrl.core.controller_config import load_controller_config
    from ompr_contour_ctrl.core.trajectories import build_trajectory
    from ompr_kinematics.core.robot import OmprRobot
    from ompr_kinematics.core.robot_model import load_robot
    from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant

    model = load_robot()
    joints = OmprRobot(model).inverse_solution(build_trajectory('arc', duration=1.0))
    controller = ContourController(model, joints, load_controller_config(), 'ff_ccc', 1e-3)
    plant = ServoPlant(model, PlantOptions(control_period=1e-3))
    state = plant.reset(joints.position[0])
    out = controller.step(0, state.position, state.velocity)
    plant.step(PlantCommand(out.position_reference, out.compensation,
                            out.velocity_feedforward, out.torque_feedforward))
    print('hot-path kernels ready in %.1f s (fast plant: %s, fast controller: %s)'
          % (time.monotonic() - started, plant.fast, getattr(controller, 'fast', None)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
