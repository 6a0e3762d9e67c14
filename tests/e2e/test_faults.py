"""Faults of the node graph, each through scripts/run_experiment.sh (every node its own
`ros2 run` process group) and short:

- the controller killed mid-run (SIGKILL of its process group): the plant misses the
  commands, brakes to rest, publishes the fault and exits 1; the script names the node
  and exits 1; the bag is readable up to the fault and ends at rest;
- the recorder killed: the run is flagged failed naming the recorder; `bag_tool repair`
  recovers the partial bag;
- a bad parameter file: exit 2 naming file, key and reason, before any node starts;
- an unreachable path: the solver rejects it before any motion, the script names it;
- (a rogue node on the graph's topics: tests/e2e/test_hostile_input.py);
- two runs at once on different ROS_DOMAIN_IDs do not see each other.

The controller-killed and the recorder-killed runs are independent: one module fixture
runs both at once, each in a ROS domain of its own, a thread per run killing its node.
"""

import math
import subprocess
import time

import numpy as np
import pytest
import yaml

from support import DomainPool
from support import ScriptRun as Run

pytestmark = pytest.mark.e2e

SCRIPT = Run.SCRIPT
PERIOD_NS = 1_000_000


def write_params(path, planner=None, **nodes):
    sections = {'trajectory_planner': {'ros__parameters': dict(planner or {})}}
    for node, values in nodes.items():
        sections[node] = {'ros__parameters': values}
    path.write_text(yaml.safe_dump(sections))
    return path


def short_arc(duration):
    return {'arc.sweep': 2.0 * math.pi * duration / 20.0, 'duration': duration}


def bag_tool(*args, timeout=120):
    return subprocess.run(['ros2', 'run', 'ompr_experiments', 'bag_tool', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def counts(bag):
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in meta['topics_with_message_count']}


def faults(bag):
    from ompr_experiments.bag_reader import read_messages
    return [m for _, m in read_messages(str(bag), ['/ompr/fault'])['/ompr/fault']]


# --------------------------------------------------------------------------- killed nodes
def _killed_run(tmp, node, strategy, planner, nodes, pause, domain):
    """A run whose `node` is killed once the plant reached 30 % (and `pause` s more):
    (reached 30 %, the run's output if it did not, exit code, stdout, stderr, bag)."""
    tmp.mkdir()
    params = write_params(tmp / 'p.yaml', planner, **nodes)
    bag = tmp / 'bag'
    run = Run(tmp, '--path', 'arc', '--strategy', strategy, '--out', bag, '--params', params,
              domain=domain, stop_after_test=False)
    try:
        reached = run.wait_for('servo_plant', '(30 %)')
        if not reached:
            return False, run.finish(), None, None, None, bag
        time.sleep(pause)
        run.kill_node(node)
        return (True, None) + run.finish() + (bag,)
    finally:
        if run.process.poll() is None:
            run.process.terminate()
            run.process.communicate(timeout=60)


@pytest.fixture(scope='module')
def killed_runs(tmp_path_factory, ros_domain_id, second_domain_id):
    tmp = tmp_path_factory.mktemp('killed')
    pool = DomainPool([ros_domain_id, second_domain_id])
    runs = {
        'contour_controller': pool.submit(
            _killed_run, tmp / 'controller', 'contour_controller', 'ff_ccc', short_arc(3.0),
            {'servo_plant': {'command_timeout': 1.0}}, 0.0),
        'recorder': pool.submit(_killed_run, tmp / 'recorder', 'recorder', 'pid',
                                short_arc(4.0), {}, 0.3),
    }
    yield runs
    pool.close()


def test_controller_killed_mid_run_plant_brakes_script_names_it_bag_readable(killed_runs):
    reached, output, code, out, err, bag = killed_runs['contour_controller'].result(600)
    assert reached, output
    assert code == 1, out + err
    assert 'node contour_controller was killed by SIGKILL (exit status' in err
    plant_log = (bag / 'logs' / 'servo_plant.log').read_text()
    assert 'command_timeout' in plant_log and 'braked to rest at step' in plant_log
    assert 'run stopped' in plant_log
    # the bag is complete (the recorder was stopped cleanly) and ends with the braked state
    report = bag_tool('report', bag, '--json')
    assert report.returncode == 0, report.stderr
    from ompr_experiments.bag_reader import read_run
    data = read_run(str(bag))
    assert data.time[-1] < 3.4                          # stopped before the end of the run
    assert np.abs(data.velocity[-1]).max() < 1e-5        # at rest
    stop = [f for f in faults(bag) if f.code == 'command_timeout']
    assert stop and stop[0].node == 'servo_plant' and stop[0].severity == stop[0].SEVERITY_STOP


# --------------------------------------------------------------------------- recorder
def test_recorder_killed_run_flagged_failed_partial_bag_repairable(killed_runs):
    reached, output, code, out, err, bag = killed_runs['recorder'].result(600)
    assert reached, output
    assert code == 1, out + err
    assert 'node recorder was killed by SIGKILL (exit status' in err
    assert bag_tool('report', bag).returncode != 0 or not (bag / 'metadata.yaml').exists() \
        or counts(bag).get('/joint_states', 0) < 4500
    repaired = bag_tool('repair', bag)
    assert repaired.returncode == 0, repaired.stdout + repaired.stderr
    recovered = counts(bag)
    assert recovered.get('/joint_states', 0) > 0
    info = bag_tool('info', bag)
    assert info.returncode == 0 and '/joint_states' in info.stdout
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        n = sum(1 for _ in reader.messages())
    assert n == sum(recovered.values())
    report = bag_tool('report', bag, '--json')
    assert report.returncode == 0, report.stderr


# --------------------------------------------------------------------------- bad files
@pytest.mark.parametrize('node, key, value, reason', [
    ('servo_plant', 'sead', 3, 'unknown parameter'),
    ('contour_controller', 'gains_file', '/nonexistent/gains.yaml', 'does not exist'),
    ('trajectory_planner', 'arc.sweep', float('nan'), 'must be finite'),
    ('trajectory_planner', 'arc.radius', 50.0, 'above the maximum'),
])
def test_bad_parameter_file_exit_2_naming_file_key_reason_before_any_node(
        tmp_path, node, key, value, reason):
    params = write_params(tmp_path / 'bad.yaml', **{node: {key: value}}) \
        if node != 'trajectory_planner' else write_params(tmp_path / 'bad.yaml', {key: value})
    bag = tmp_path / 'bag'
    result = subprocess.run([str(SCRIPT), '--path', 'arc', '--strategy', 'pid', '--out', bag,
                             '--params', params], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert str(params) in result.stderr
    assert key in result.stderr or str(value) in result.stderr, result.stderr
    assert reason in result.stderr, result.stderr
    assert not bag.exists()                         # no node ran: no bag, no motion


def test_unknown_parameter_is_rejected_by_the_node_itself(tmp_path):
    """Started directly (no run script in front), the plant refuses a typo: exit 2."""
    from support import installed_executable
    result = subprocess.run([str(installed_executable('ompr_sim_plant', 'servo_plant')),
                             '--ros-args', '-p', 'sead:=3'], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    assert "unknown parameter 'sead' for node servo_plant" in result.stderr


# --------------------------------------------------------------------------- unreachable
def test_unreachable_path_rejected_before_motion(tmp_path):
    params = write_params(tmp_path / 'far.yaml', {'line.start_x': -3.0, 'line.end_x': 3.0,
                                                   'duration': 2.0})
    bag = tmp_path / 'bag'
    result = subprocess.run([str(SCRIPT), '--path', 'line', '--strategy', 'pid', '--out', bag,
                             '--params', params, '--quiet'], capture_output=True, text=True,
                            timeout=180)
    assert result.returncode != 0
    assert 'serial_inverse_solver' in result.stderr
    log = (bag / 'logs' / 'serial_inverse_solver.log').read_text()
    assert 'unreachable_reference' in log or 'rejected' in log
    assert counts(bag).get('/joint_states', 0) == 0          # the plant never moved
    assert counts(bag).get('/ompr/servo_command', 0) == 0
    assert any(f.code == 'unreachable_reference' for f in faults(bag))
    # the batch mode rejects it the same way
    batch = subprocess.run(['ros2', 'run', 'ompr_experiments', 'batch', '--path', 'line',
                            '--strategy', 'pid', '--out', tmp_path / 'batch', '--params',
                            params], capture_output=True, text=True, timeout=180)
    assert batch.returncode == 1 and 'rejected the path line' in batch.stderr


# --------------------------------------------------------------------------- two domains
def test_two_runs_on_different_domains_do_not_interfere(tmp_path, ros_domain_id,
                                                        fresh_domain_id):
    runs = {}
    for name, domain, duration, seed in (('a', ros_domain_id, 1.0, 1),
                                         ('b', fresh_domain_id, 1.5, 2)):
        folder = tmp_path / name
        folder.mkdir()
        params = write_params(folder / 'p.yaml', short_arc(duration))
        runs[name] = (Run(folder, '--path', 'arc', '--strategy', 'pid', '--out',
                          folder / 'bag', '--params', params, '--seed', seed, domain=domain),
                      folder / 'bag', duration, seed)
    for name, (run, bag, duration, seed) in runs.items():
        code, out, err = run.finish()
        assert code == 0, name + out + err
        steps = int(round((duration + 0.5) * 1000))
        # (the recorder may miss a few samples under load, never the run's own end; a
        # state republished while the plant waits is answered again with the same command)
        from ompr_experiments.bag_reader import read_messages
        msgs = read_messages(str(bag), ['/joint_states', '/ompr/run_description',
                                        '/ompr/servo_command'])
        answered = {m.step_index for _, m in msgs['/ompr/servo_command']}
        assert 0.95 * steps <= len(answered) and max(answered) <= steps, (name, len(answered))
        description = msgs['/ompr/run_description']
        assert len(description) == 1 and description[0][1].seed == seed
        stamps = {m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
                  for _, m in msgs['/joint_states']}
        assert max(stamps) == steps * PERIOD_NS          # only its own run's states
        assert 0.95 * steps <= len(stamps) <= steps + 1
        assert all(s % PERIOD_NS == 0 for s in stamps)
