"""End to end: a short arc through scripts/run_experiment.sh, every node its own process
started with `ros2 run`; the bag opens with `rosbags` and with `mcap` + `mcap_ros2`,
topic counts equal metadata.yaml, every message decodes, and pid > ff_ccc in the report."""

import json
import os
import subprocess

import pytest
import yaml

from support import REPO, DomainPool

pytestmark = pytest.mark.e2e

SCRIPT = REPO / 'scripts' / 'run_experiment.sh'
NODES = ('recorder', 'trajectory_planner', 'serial_inverse_solver', 'servo_plant',
         'contour_controller', 'marker_publisher')


def run_script(*args, timeout=600, domain=None):
    env = dict(os.environ)
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
    return subprocess.run([str(SCRIPT), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture(scope='module')
def short_arc_params(tmp_path_factory):
    path = tmp_path_factory.mktemp('params') / 'short_arc.yaml'
    path.write_text(yaml.safe_dump({'trajectory_planner': {'ros__parameters': {
        'arc.sweep': 0.6283185307179586, 'duration': 2.0, 'time_scaling': 'smooth',
        'ramp_time': 0.5}}}))
    return path


@pytest.fixture(scope='module')
def bags(tmp_path_factory, short_arc_params, ros_domain_id, second_domain_id):
    """The two runs at once, each in a domain of its own (independent graphs)."""
    out = tmp_path_factory.mktemp('runs')
    pool = DomainPool([ros_domain_id, second_domain_id])
    try:
        futures = {strategy: pool.submit(run_script, '--path', 'arc', '--strategy', strategy,
                                         '--out', out / ('arc_' + strategy), '--params',
                                         short_arc_params)
                   for strategy in ('pid', 'ff_ccc')}
        results = {}
        for strategy, future in futures.items():
            result = future.result(timeout=900)
            assert result.returncode == 0, result.stdout + result.stderr
            results[strategy] = (out / ('arc_' + strategy), result)
    finally:
        pool.close()
    return results


def _metadata(bag):
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def test_every_node_ran_as_its_own_ros2_run_process(bags):
    bag, result = bags['pid']
    assert 'arc pid: max contour error' in result.stdout.splitlines()[-1]
    for node in NODES:
        log = (bag / 'logs' / (node + '.log')).read_text()
        assert '[%s]' % node in log, node               # the node logged under its name
    run = yaml.safe_load((bag / 'logs' / 'run.yaml').read_text())
    assert set(run) == set(NODES)
    plant_log = (bag / 'logs' / 'servo_plant.log').read_text()
    assert 'run complete' in plant_log and 'rejected 0' in plant_log


def test_bag_opens_with_rosbags_and_counts_match_metadata(bags):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    bag, _ = bags['ff_ccc']
    meta = _metadata(bag)
    expected = {t['topic_metadata']['name']: t['message_count']
                for t in meta['topics_with_message_count']}
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts = {}
    with AnyReader([bag], default_typestore=typestore) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)            # every message decodes
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts == {k: v for k, v in expected.items() if v}
    assert expected['/joint_states'] >= 2500 and expected['/ompr/servo_command'] >= 2500
    assert meta['message_count'] == sum(expected.values())


def test_bag_decodes_with_mcap_ros2(bags):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag, _ = bags['ff_ccc']
    expected = {t['topic_metadata']['name']: t['message_count']
                for t in _metadata(bag)['topics_with_message_count']}
    counts = {}
    with open(bag / (bag.name + '_0.mcap'), 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        for _, channel, _, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == '/ompr/run_description':
                assert decoded.strategy == 'ff_ccc' and decoded.path == 'arc'
    assert counts == {k: v for k, v in expected.items() if v}


def test_report_from_the_bag_ranks_pid_above_ff_ccc(bags):
    metrics = {}
    for strategy, (bag, _) in bags.items():
        result = subprocess.run(['ros2', 'run', 'ompr_experiments', 'bag_tool', 'report',
                                 str(bag), '--json'], capture_output=True, text=True,
                                timeout=120)
        assert result.returncode == 0, result.stderr
        metrics[strategy] = json.loads(result.stdout)
    assert metrics['pid']['strategy'] == 'pid' and metrics['pid']['path'] == 'arc'
    assert metrics['ff_ccc']['max_contour_error_mm'] < \
        0.5 * metrics['pid']['max_contour_error_mm']
    assert metrics['pid']['duration_s'] == pytest.approx(2.5, abs=0.01)


def test_bad_options_fail_before_any_node_starts(tmp_path):
    result = run_script('--path', 'arc', '--strategy', 'mpc', '--out', tmp_path / 'x')
    assert result.returncode == 2
    assert "--strategy: unknown strategy 'mpc'" in result.stderr
    assert not (tmp_path / 'x').exists()
    bad = tmp_path / 'bad.yaml'
    bad.write_text('contour_controller:\n  ros__parameters:\n    gains_file: /nonexistent.yaml\n')
    result = run_script('--path', 'arc', '--strategy', 'pid', '--out', tmp_path / 'y',
                        '--params', bad)
    assert result.returncode == 2
    assert '/nonexistent.yaml' in result.stderr and 'does not exist' in result.stderr
    assert not (tmp_path / 'y').exists()


# -- the recorded data checked from outside (issue 19: recorded_checks reads with rosbags)

def test_graph_bag_velocities_integrate_to_the_recorded_positions(bags):
    """/joint_states velocities and /ompr/tool_twist are means over the period (P19): their
    trapezoid integral by header stamp equals the recorded change of position."""
    from recorded_checks import velocity_integral_residuals
    for strategy, (bag, _) in bags.items():
        for part, (error, allowed) in velocity_integral_residuals(bag, 1e-3).items():
            assert (error <= allowed).all(), (strategy, part, error.tolist(),
                                              allowed.tolist())
            assert (allowed < 1e-5).all(), (strategy, part, allowed.tolist())


def test_graph_bag_header_stamps_are_sim_time_from_zero(bags):
    """One time base for every header stamp: the plant's simulated clock (what /clock
    says), 0 for the latched messages that exist before the run (docs/bags.md)."""
    from recorded_checks import header_stamps, read_messages
    bag, _ = bags['pid']
    messages = read_messages(bag)
    duration = max(header_stamps(msg)[0] for topic, msg in messages
                   if topic == '/joint_states')
    assert duration == 2_500_000_000                # 2 s of reference + 0.5 s settle
    latched = {'/ompr/run_description', '/ompr/task_reference', '/ompr/path',
               '/ompr/joint_reference'}
    for topic, msg in messages:
        stamps = header_stamps(msg)
        if topic in latched:
            assert stamps[0] == 0, (topic, stamps[0])
        assert all(0 <= s <= duration for s in stamps), (topic, min(stamps), max(stamps))
    assert latched <= {topic for topic, _ in messages}
