"""The robot model calls the servo plant makes (plant.py): forward kinematics, the
Jacobian, the leg-space dynamics, the tool pose and the calibration pose of the elastic
transmission (P17), in one place (ompr_kinematics API). Pure numpy."""

import numpy as np

__all__ = ['PlantKinematics']


class PlantKinematics:
    """The robot model calls the plant needs (ompr_kinematics API), in one place."""

    def __init__(self, robot):
        from ompr_kinematics.core.dynamics import ParallelDynamics
        from ompr_kinematics.core.parallel import ParallelModule
        from ompr_kinematics.core.robot import OmprRobot
        self.robot = robot
        self.parallel = ParallelModule(robot)
        self.dynamics = ParallelDynamics(robot, self.parallel)
        self.home_r2 = np.array(self.parallel.home_r2, dtype=float)
        self.machine = OmprRobot(robot)

    def forward(self, legs, r2_guess):
        return self.parallel.forward(legs, r2_guess)

    def jacobian(self, r2):
        return self.parallel.jacobian(r2)

    def leg_space_terms(self, r2, r2dot):
        return self.dynamics.leg_space_terms(r2, r2dot)

    def centre_pose(self):
        """(q, r2) with the tool at the mirror centre (world (0, 0, mirror_plane_z)),
        spindle axis w = +Z, at rest: the pose the prototype is calibrated at (P17)."""
        from ompr_kinematics.core.samples import TaskSamples
        z = float(self.robot.frames.mirror_plane_z)
        one = np.ones((1, 1))
        task = TaskSamples(time=np.zeros(1), position=np.array([[0.0, 0.0, z]]),
                           velocity=np.zeros((1, 3)), acceleration=np.zeros((1, 3)),
                           tangent=one * [1.0, 0.0, 0.0], normal=one * [0.0, 1.0, 0.0],
                           binormal=one * [0.0, 0.0, 1.0], curvature_radius=np.full(1, np.inf),
                           surface_normal=one * [0.0, 0.0, 1.0])
        joints = self.machine.inverse_solution(task)
        return joints.position[0], joints.platform_position[0]

    def tool(self, q, qdot, r2, state):
        """Fill the tool pose and velocity of `state` (world frame) from the true q, qdot."""
        pose = self.machine.forward(q, r2_guess=r2)
        state.tool_position[:] = pose.position
        state.tool_axis[:] = pose.normal
        state.tool_rotation[:] = pose.spindle_rotation
        velocity = self.machine.tool_velocity(q, qdot, r2_guess=r2)
        state.tool_velocity[:] = velocity.velocity
        state.tool_angular_velocity[:] = velocity.angular_velocity
