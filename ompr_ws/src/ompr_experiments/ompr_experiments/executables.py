"""The node executables of ompr_experiments (setup.py console_scripts): each installs the
signal handling of ompr_kinematics.ros.startup before it imports its node module, so that
SIGINT / SIGTERM end the process promptly and cleanly from its first moment on."""

from ompr_kinematics.ros.startup import run


def recorder():
    return run('ompr_experiments.nodes.recorder')


def plant_and_controller():
    return run('ompr_experiments.nodes.plant_and_controller')


def marker_publisher():
    return run('ompr_experiments.nodes.marker_publisher')
