"""--profile through the node graph and the batch mode: the prototype profile's plant
(elastic transmission, command latency, encoder counts, mismatch) reaches the servo_plant
node, and the graph gives the batch mode's tool trajectory; a bad profile stops the run
with exit 2 before any node starts."""

import math
import os
import subprocess

import numpy as np
import pytest
import yaml

from support import REPO

pytestmark = pytest.mark.e2e

SCRIPT = REPO / 'scripts' / 'run_experiment.sh'
ARC = {'arc.sweep': 2.0 * math.pi / 20.0, 'duration': 1.0, 'time_scaling': 'smooth',
       'ramp_time': 0.25}


@pytest.fixture(scope='module')
def params(tmp_path_factory):
    path = tmp_path_factory.mktemp('profile_params') / 'arc.yaml'
    path.write_text(yaml.safe_dump({'trajectory_planner': {'ros__parameters': ARC}}))
    return path


def test_prototype_graph_run_equals_the_batch_mode(params, tmp_path, ros_domain_id):
    from ompr_experiments.bag_reader import read_run
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    bag = tmp_path / 'arc_ff_ccc'
    result = subprocess.run([str(SCRIPT), '--path', 'arc', '--strategy', 'ff_ccc', '--out',
                             str(bag), '--params', str(params), '--profile', 'prototype',
                             '--quiet'], capture_output=True, text=True, timeout=600,
                            env=dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id)))
    assert result.returncode == 0, result.stdout + result.stderr
    graph = read_run(str(bag))
    run = yaml.safe_load((bag / 'logs' / 'run.yaml').read_text())
    assert run['servo_plant']['ros__parameters']['command_latency'] == 1     # the profile
    batch = run_batch_parameters(batch_parameters('arc', 'ff_ccc', str(tmp_path / 'b'),
                                                  params=str(params), profile='prototype'))
    ideal = run_batch_parameters(batch_parameters('arc', 'ff_ccc', str(tmp_path / 'c'),
                                                  params=str(params)))
    steps = np.round(graph.tool_time / 1e-3).astype(int)
    assert np.abs(graph.tool_position - batch.tool_position[steps]).max() < 1e-9
    assert np.abs(batch.tool_position - ideal.tool_position).max() > 1e-6   # not ideal


def test_an_unknown_profile_stops_the_run_before_any_node(params, tmp_path):
    for command in ([str(SCRIPT), '--path', 'arc', '--strategy', 'pid'],
                    ['ros2', 'run', 'ompr_experiments', 'batch', '--path', 'arc',
                     '--strategy', 'pid']):
        result = subprocess.run(command + ['--out', str(tmp_path / 'x'), '--params',
                                           str(params), '--profile', 'prototyp'],
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 2, result.stdout + result.stderr
        assert "unknown profile 'prototyp' (known: ideal, prototype" in result.stderr
        assert not (tmp_path / 'x').exists()
