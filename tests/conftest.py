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
import pathlib
import time

import pytest

from ompr_experiments.ros_domain import allocate_domain_id

REPO = pathlib.Path(__file__).resolve().parents[1]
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
