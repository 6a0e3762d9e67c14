"""Shared pytest fixtures of the OMPR test suite.

Every test that talks DDS gets:
  - the project's loopback-only Fast DDS profile (config/fastdds_loopback.xml), forced here
    so that no packet leaves 127.0.0.1 even if the caller forgot to source scripts/env.sh;
  - a ROS_DOMAIN_ID of its own, taken with an exclusive file lock so that two test runs on
    one machine never share a domain (ompr_experiments.ros_domain.allocate_domain_id).
Node-level tests use `ros_context` (a fresh rclpy Context per test, as in rclpy's own
tests) and `spin_until` (an executor spun against a deadline, waiting on a condition
instead of sleeping).
"""

import os
import time

import pytest
from support import REPO

from ompr_experiments.ros_domain import allocate_domain_id

LOOPBACK_PROFILE = REPO / 'config' / 'fastdds_loopback.xml'


def _force_loopback_environment():
    if os.environ.get('OMPR_ALLOW_NETWORK') == '1':
        return
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(LOOPBACK_PROFILE)
    os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = str(LOOPBACK_PROFILE)
    # LOCALHOST would make rmw_fastrtps override the profile's transports (LAN socket).
    os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
    os.environ.pop('ROS_STATIC_PEERS', None)


_force_loopback_environment()
SESSION_DOMAIN_ID = allocate_domain_id()
os.environ['ROS_DOMAIN_ID'] = str(SESSION_DOMAIN_ID)


@pytest.fixture(scope='session')
def repo_root():
    return REPO


# --------------------------------------------------------- the default robot and the arc
# One instance per test module (as each module had its own before): a test may configure
# the objects it gets, the next module gets fresh ones.
@pytest.fixture(scope='module')
def model():
    """The default RobotModel (config/ompr_robot.yaml of ompr_kinematics)."""
    from ompr_kinematics.core.robot_model import load_robot
    return load_robot()


@pytest.fixture(scope='module')
def robot(model):
    """OmprRobot of the default model (kinematics, inverse solution)."""
    from ompr_kinematics.core.robot import OmprRobot
    return OmprRobot(model)


@pytest.fixture(scope='module')
def config():
    """The default ControllerConfig (config/controller_gains.yaml of ompr_contour_ctrl)."""
    from ompr_contour_ctrl.core.controller_config import load_controller_config
    return load_controller_config()


@pytest.fixture(scope='module')
def arc_plan():
    """The planner's Plan of the paper's arc preset (20 s, sampled every 20 ms)."""
    from ompr_contour_ctrl.core.trajectories import plan_trajectory
    return plan_trajectory('arc')


@pytest.fixture(scope='module')
def arc_task(arc_plan):
    """TaskSamples of the arc preset."""
    return arc_plan.samples


@pytest.fixture(scope='module')
def arc_joints(robot, arc_task):
    """JointSamples of the arc preset (closed-form inverse solution)."""
    return robot.inverse_solution(arc_task)


@pytest.fixture(scope='session')
def arc_batch_bag(tmp_path_factory):
    """(bag directory, RunData) of a batch run written as a bag, read-only for the tests:
    the arc, 0.5 s of reference (+ 0.5 s settle), ff_ccc, seed 3, 64 KiB chunks."""
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    from ompr_experiments.core.batch_bag import write_bag
    out = tmp_path_factory.mktemp('batch') / 'arc_ff_ccc'
    params = batch_parameters('arc', 'ff_ccc', str(out), duration=0.5, seed=3)
    data, extras = run_batch_parameters(params, full=True)
    write_bag(data, extras, str(out), chunk_size=64 * 1024)
    return out, data


@pytest.fixture(scope='session')
def ros_domain_id():
    """The ROS domain id of this test session (also exported as ROS_DOMAIN_ID)."""
    return SESSION_DOMAIN_ID


@pytest.fixture
def fresh_domain_id():
    """A further domain id, held until the session ends (for a second graph)."""
    return allocate_domain_id()


@pytest.fixture(scope='session')
def second_domain_id():
    """One more domain id for the whole session, held until it ends: tests that run two
    independent graphs at once (tests/e2e) give the second one this domain."""
    return allocate_domain_id()


@pytest.fixture
def ros_context(ros_domain_id):
    """A fresh, initialised rclpy Context in the session's domain; shut down afterwards."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        context.try_shutdown()


def spin_until(executor, condition, timeout_sec, period_sec=0.01):
    """Spin `executor` until `condition()` is true; return whether it became true in time."""
    deadline = time.monotonic() + timeout_sec
    while True:
        if condition():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return bool(condition())
        executor.spin_once(timeout_sec=min(period_sec, remaining))


@pytest.fixture(name='spin_until')
def spin_until_fixture():
    return spin_until
