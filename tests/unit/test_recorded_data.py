"""The recorded data of a batch run's bag, read back with `rosbags`: the velocities
integrate to the recorded positions (joints and tool, P19), and every header stamp is on
the simulated clock, in [0, duration] (docs/bags.md, "Time base")."""

import math

import pytest

from recorded_checks import header_stamps, read_messages, velocity_integral_residuals

from ompr_experiments.core.batch import simulate
from ompr_experiments.core.batch_bag import write_bag

PERIOD = 1e-3
ARC = {'arc.sweep': 2.0 * math.pi * 2.0 / 20.0, 'duration': 2.0, 'time_scaling': 'smooth',
       'ramp_time': 0.5}


@pytest.fixture(scope='module')
def batch_bag(tmp_path_factory):
    data, extras = simulate('arc', 'pid', path_parameters=ARC)
    bag = tmp_path_factory.mktemp('recorded') / 'arc_pid'
    write_bag(data, extras, bag)
    return bag, data


def test_batch_bag_velocities_integrate_to_the_recorded_positions(batch_bag):
    """Before P19 the heads' velocities integrated to 1.105e-4 more than their travel
    (the reference steps once per period, so the speed ripples at 1 kHz and its samples at
    the period ends are biased), the legs' to 0.6e-4..4.1e-4 more."""
    bag, _ = batch_bag
    residuals = velocity_integral_residuals(bag, PERIOD)
    for part, (error, allowed) in residuals.items():
        assert (error <= allowed).all(), (part, error.tolist(), allowed.tolist())
        assert (allowed < 1e-5).all(), (part, allowed.tolist())


def test_batch_bag_header_stamps_are_sim_time_from_zero(batch_bag):
    bag, data = batch_bag
    duration_ns = round(float(data.time[-1]) * 1e9)
    seen = {}
    for topic, msg in read_messages(bag):
        stamps = header_stamps(msg)
        if stamps:
            seen[topic] = (min(stamps + [seen.get(topic, (math.inf,))[0]]),
                           max(stamps + [seen.get(topic, (0, -math.inf))[1]]))
    for latched in ('/ompr/run_description', '/ompr/task_reference', '/ompr/path',
                    '/ompr/joint_reference'):
        assert seen[latched][0] == 0, (latched, seen[latched])
    for topic, (low, high) in seen.items():
        assert 0 <= low and high <= duration_ns, (topic, low, high, duration_ns)
