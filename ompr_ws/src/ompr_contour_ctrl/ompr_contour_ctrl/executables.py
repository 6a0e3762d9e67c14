"""The node executables of ompr_contour_ctrl (setup.py console_scripts): each installs the
signal handling of ompr_kinematics.ros.startup before it imports its node module, so that
SIGINT / SIGTERM end the process promptly and cleanly from its first moment on."""

from ompr_kinematics.ros.startup import run


def trajectory_planner():
    return run('ompr_contour_ctrl.nodes.trajectory_planner')


def contour_controller():
    return run('ompr_contour_ctrl.nodes.contour_controller')
