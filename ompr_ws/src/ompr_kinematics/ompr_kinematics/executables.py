"""The node executables of ompr_kinematics (setup.py console_scripts): each installs the
signal handling of ompr_kinematics.ros.startup before it imports its node module, so that
SIGINT / SIGTERM end the process promptly and cleanly from its first moment on."""

from ompr_kinematics.ros.startup import run


def serial_inverse_solver():
    return run('ompr_kinematics.nodes.serial_inverse_solver')
