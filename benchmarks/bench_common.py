"""Helpers shared by the benchmarks of benchmarks/run.sh: the loopback DDS environment, a
ROS domain of the benchmark's own (the same exclusive lock files as tests/conftest.py, so
a benchmark and a test session never share a domain), JSON output lines, machine load."""

import json
import os
import pathlib
import sys

REPO = pathlib.Path(__file__).resolve().parents[1]
LOOPBACK_PROFILE = REPO / 'config' / 'fastdds_loopback.xml'


def allocate_domain_id():
    """A ROS domain id no other process of this machine holds (held until exit;
    ompr_experiments.ros_domain, the lock files of tests/conftest.py)."""
    from ompr_experiments.ros_domain import allocate_domain_id as allocate
    return allocate(stride=7)


def loopback_environment(domain_id=None):
    """Force the loopback Fast DDS profile (unless OMPR_ALLOW_NETWORK=1) and a domain of
    this process's own in os.environ; returns the domain id."""
    if os.environ.get('OMPR_ALLOW_NETWORK') != '1':
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(LOOPBACK_PROFILE)
        os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = str(LOOPBACK_PROFILE)
        os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
        os.environ.pop('ROS_STATIC_PEERS', None)
    if domain_id is None:
        domain_id = allocate_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    return domain_id


def load_average():
    return [round(x, 2) for x in os.getloadavg()]


def emit(figure, value, unit, **extra):
    """One JSON line: {"figure": ..., "value": ..., "unit": ..., **extra}."""
    line = {'figure': figure, 'value': value, 'unit': unit}
    line.update(extra)
    print(json.dumps(line), flush=True)
    return line


def log(text):
    print('[bench] %s' % text, file=sys.stderr, flush=True)
