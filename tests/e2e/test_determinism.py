"""Determinism: the lock-step node graph (scripts/run_experiment.sh, every node its own
process) and the batch mode (the same cores in one loop) give the same tool trajectory,
to 1e-9 m, for every strategy and path of the paper, with the same seed and parameter
file: short versions (1 s of each path, the preset's speed) with measurement noise and a
random load disturbance switched on, so the seed matters. So does the graph with the
plant and the controller composed in one process (--compose). Also: the batch CLI writes
a bag that bag_tool reads like the graph's, with the same report.

The fourteen graph runs are independent: a module fixture starts them all in the background,
two at a time in two ROS domains (support.DomainPool), as soon as the module's first test
runs; each case waits for its own run only, and the batch tests run meanwhile."""

import json
import math
import os
import subprocess

import numpy as np
import pytest
import yaml

from support import REPO, DomainPool

pytestmark = pytest.mark.e2e

SCRIPT = REPO / 'scripts' / 'run_experiment.sh'
STRATEGIES = ('pid', 'ccc', 'ff_ccc')
PATHS = ('line', 'arc', 'spiral')
SEED = 3
DURATION = 1.0
# 1 s of each preset at its own speed, with qualified planner names
PLANNER = {
    'line': {'line.end_x': -0.35 + 0.035 * DURATION, 'duration': DURATION},
    'arc': {'arc.sweep': 2.0 * math.pi * DURATION / 20.0, 'duration': DURATION},
    'spiral': {'spiral.turns': 2.5 * DURATION / 40.0, 'duration': DURATION,
               'time_scaling': 'smooth', 'ramp_time': 0.25},
}
PLANT = {'position_noise_std': [2e-7, 2e-7, 2e-7, 1e-6, 1e-6],
         'disturbance_std': [2.0, 2.0, 2.0, 0.01, 0.01]}


@pytest.fixture(scope='module')
def params_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp('determinism_params')
    files = {}
    for path, planner in PLANNER.items():
        files[path] = folder / ('%s.yaml' % path)
        files[path].write_text(yaml.safe_dump({
            'trajectory_planner': {'ros__parameters': planner},
            'servo_plant': {'ros__parameters': PLANT}}))
    return files


def graph_run(path, strategy, params, out, domain, compose=False):
    return subprocess.run([str(SCRIPT), '--path', path, '--strategy', strategy, '--out',
                           str(out), '--seed', str(SEED), '--params', str(params), '--quiet']
                          + (['--compose'] if compose else []),
                          capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, ROS_DOMAIN_ID=str(domain)))


@pytest.fixture(scope='module', autouse=True)
def graph_runs(request, params_files, tmp_path_factory, ros_domain_id, second_domain_id):
    """{(path, strategy, compose): Future of (bag directory, CompletedProcess)} of the graph
    run of every case selected in this session (all ten, or those `-k` kept), started in
    the test order, two at a time."""
    selected = [(item.callspec.params['path'], item.callspec.params['strategy'],
                 item.callspec.params.get('compose', False))
                for item in request.session.items
                if item.module is request.module and hasattr(item, 'callspec')
                and 'path' in item.callspec.params]
    out = tmp_path_factory.mktemp('determinism_graph')
    pool = DomainPool([ros_domain_id, second_domain_id])

    def run(path, strategy, compose, domain):
        bag = out / ('%s_%s%s' % (path, strategy, '_composed' if compose else ''))
        return bag, graph_run(path, strategy, params_files[path], bag, domain, compose)
    runs = {case: pool.submit(run, *case) for case in selected}
    yield runs
    pool.close()


def batch_run(path, strategy, params, out):
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    return run_batch_parameters(batch_parameters(path, strategy, str(out), seed=SEED,
                                                 params=str(params)))


# (the batch tests first: they run while the first graph runs go on in the background)
def test_a_different_seed_gives_a_different_trajectory(params_files, tmp_path):
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    a = run_batch_parameters(batch_parameters('arc', 'pid', str(tmp_path / 'a'), seed=SEED,
                                              params=str(params_files['arc'])))
    b = run_batch_parameters(batch_parameters('arc', 'pid', str(tmp_path / 'b'),
                                              seed=SEED + 1, params=str(params_files['arc'])))
    assert np.abs(a.tool_position - b.tool_position).max() > 1e-9


def test_batch_cli_writes_a_bag_that_bag_tool_reads_like_the_graphs(params_files, tmp_path):
    out = tmp_path / 'arc_ff_ccc'
    result = subprocess.run(['ros2', 'run', 'ompr_experiments', 'batch', '--path', 'arc',
                             '--strategy', 'ff_ccc', '--out', str(out), '--seed', str(SEED),
                             '--params', str(params_files['arc'])],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.splitlines()[-1].startswith('arc ff_ccc: max contour error')
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    for topic in ('/joint_states', '/ompr/tool_pose', '/ompr/tool_twist'):
        assert counts[topic] == 1501, topic
    for topic in ('/ompr/servo_command', '/ompr/contour_error'):
        assert counts[topic] == 1500, topic
    for topic in ('/ompr/task_reference', '/ompr/joint_reference', '/ompr/path',
                  '/ompr/run_description'):
        assert counts[topic] == 1, topic
    # rosbags reads every message (channel QoS metadata = metadata.yaml)
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        read = sum(1 for _ in reader.messages())
    assert read == meta['message_count']
    report = subprocess.run(['ros2', 'run', 'ompr_experiments', 'bag_tool', 'report',
                             str(out), '--json'], capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr
    metrics = json.loads(report.stdout)
    results = json.loads((out / 'results.json').read_text())
    entry = results['runs'][0]
    assert entry['mode'] == 'batch'
    for key in ('max_contour_error_mm', 'rms_contour_error_mm', 'max_velocity_error_x_mm_s'):
        assert metrics[key] == pytest.approx(entry[key], rel=1e-12), key
    from ompr_experiments.bag_reader import read_run
    assert read_run(str(out)).run['mode'] == 'batch'


def test_batch_cli_rejects_a_bad_parameter_file_like_the_script(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('contour_controller:\n  ros__parameters:\n    strategi: pid\n')
    result = subprocess.run(['ros2', 'run', 'ompr_experiments', 'batch', '--path', 'arc',
                             '--strategy', 'pid', '--out', str(tmp_path / 'x'), '--params',
                             str(bad)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert str(bad) in result.stderr and 'strategi' in result.stderr
    assert 'unknown parameter' in result.stderr
    assert not (tmp_path / 'x').exists()


@pytest.mark.parametrize('strategy', STRATEGIES)
@pytest.mark.parametrize('path', PATHS)
def test_graph_and_batch_give_the_same_tool_trajectory(path, strategy, params_files,
                                                       graph_runs, tmp_path):
    bag, result = graph_runs[path, strategy, False].result(timeout=600)
    assert_graph_equals_batch(path, strategy, params_files, bag, result, tmp_path)


# the baselines of the strategy interface and the example package's strategy (found by
# name through its entry point) on the arc: graph = batch too (docs/strategies.md)
@pytest.mark.parametrize('strategy', ['vgcc', 'ecc', 'mpcc', 'example_pd'])
@pytest.mark.parametrize('path', ['arc'])
def test_interface_strategies_graph_and_batch_give_the_same_tool_trajectory(
        path, strategy, params_files, graph_runs, tmp_path):
    bag, result = graph_runs[path, strategy, False].result(timeout=600)
    assert_graph_equals_batch(path, strategy, params_files, bag, result, tmp_path)
    from ompr_experiments.bag_reader import read_run
    graph = read_run(str(bag))
    assert np.abs(graph.compensation).max() > 0.0          # the strategy's own command


@pytest.mark.parametrize('compose', [True])
@pytest.mark.parametrize('strategy', ['ff_ccc'])
@pytest.mark.parametrize('path', ['spiral'])
def test_composed_graph_and_batch_give_the_same_tool_trajectory(path, strategy, compose,
                                                                params_files, graph_runs,
                                                                tmp_path):
    bag, result = graph_runs[path, strategy, compose].result(timeout=600)
    assert_graph_equals_batch(path, strategy, params_files, bag, result, tmp_path)
    logs = bag / 'logs'
    assert not (logs / 'servo_plant.log').exists()
    log = (logs / 'plant_and_controller.log').read_text()
    assert '[servo_plant]: run complete' in log and '[contour_controller]: strategy' in log


def assert_graph_equals_batch(path, strategy, params_files, bag, result, tmp_path):
    batch = batch_run(path, strategy, params_files[path], tmp_path / 'batch')
    assert result.returncode == 0, result.stdout + result.stderr
    from ompr_experiments.bag_reader import read_run
    graph = read_run(str(bag))
    assert graph.run['seed'] == SEED and graph.run['strategy'] == strategy
    steps = int(round((graph.task.time[-1] + 0.5) / 1e-3))
    assert batch.tool_time.size == steps + 1
    # The recorder is off the critical path: under load it may miss a few samples (it
    # never holds the exchange up); compare at every state the bag holds.
    graph_k = np.rint(graph.tool_time / 1e-3).astype(int)
    assert graph_k.size >= 0.95 * (steps + 1) and graph_k[-1] == steps
    assert np.abs(graph.tool_time - batch.tool_time[graph_k]).max() < 1e-12     # k T both
    difference = np.abs(graph.tool_position - batch.tool_position[graph_k]).max()
    assert difference <= 1e-9, '%s/%s: max |graph - batch| = %.3g m' % (path, strategy,
                                                                        difference)
    # the measured states and the commands agree too (same numbers all the way)
    state_k = np.rint(graph.time / 1e-3).astype(int)
    assert np.abs(graph.position - batch.position[state_k]).max() <= 1e-9
    command_k = np.rint(graph.command_time / 1e-3).astype(int)
    used = command_k < steps          # (the controller also answers the final state)
    assert np.abs(graph.position_reference[used] -
                  batch.position_reference[command_k[used]]).max() <= 1e-9
