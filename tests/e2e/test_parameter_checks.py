"""A parameter file whose values break a node's table (wrong type, out of range, not one
of the choices) is refused before any node starts, naming file, node, key, value and the
rule, with exit 2 and nothing written to --out: by scripts/run_experiment.sh, by the batch
mode, and by a node started alone (ros2 run ... -p, no traceback). The catalog lists the
same tables."""

import subprocess

import pytest
import yaml

from support import ScriptRun

pytestmark = pytest.mark.e2e

BAD = {'servo_plant': {'mass_scale': 'heavy', 'inner_steps': -3},
       'contour_controller': {'wait_for_recorder': 1}}
EXPECTED = ["servo_plant.ros__parameters.mass_scale: 'heavy' is a string; must be a double "
            'in [0.1, 10]',
            'servo_plant.ros__parameters.inner_steps: -3 is out of range; must be an integer '
            'in [1, 200]',
            'contour_controller.ros__parameters.wait_for_recorder: 1 is an integer; must be a '
            'bool']


@pytest.fixture
def bad_params(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump({node: {'ros__parameters': values}
                                    for node, values in BAD.items()}))
    return path


def test_run_experiment_refuses_bad_values_before_any_node(tmp_path, bad_params):
    out = tmp_path / 'out'
    result = subprocess.run([str(ScriptRun.SCRIPT), '--path', 'arc', '--strategy', 'ff_ccc',
                             '--out', out, '--params', bad_params], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 2, result.stdout + result.stderr
    for text in EXPECTED:
        assert '%s: %s' % (bad_params, text) in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr
    assert not out.exists()                               # nothing written, no node ran
    assert 'recorder' not in result.stdout


def test_batch_refuses_bad_values_with_exit_2(tmp_path, bad_params):
    out = tmp_path / 'out'
    result = subprocess.run(['ros2', 'run', 'ompr_experiments', 'batch', '--path', 'arc',
                             '--strategy', 'ff_ccc', '--out', str(out), '--params',
                             str(bad_params)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'batch: error: %s: %s' % (bad_params, EXPECTED[1]) in result.stderr
    assert 'could not convert' not in result.stderr and not out.exists()


@pytest.mark.parametrize('package, node, assignment, expected', [
    ('ompr_sim_plant', 'servo_plant', 'mass_scale:=heavy',
     "parameter mass_scale of node servo_plant: 'heavy' is a string; must be a double"),
    ('ompr_contour_ctrl', 'contour_controller', 'strategy:=mpc',
     "parameter strategy of node contour_controller: 'mpc' is not one of pid"),
    ('ompr_kinematics', 'serial_inverse_solver', 'method:=newton',
     "parameter method of node serial_inverse_solver: 'newton' is not one of closed_form"),
])
def test_a_node_started_alone_names_a_bad_value(package, node, assignment, expected):
    result = subprocess.run(['ros2', 'run', package, node, '--ros-args', '-p', assignment],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert '%s: error: %s' % (node, expected) in result.stderr
    assert 'Traceback' not in result.stderr


def test_catalog_lists_paths_strategies_and_parameters(capsys):
    plant = subprocess.run(['ros2', 'run', 'ompr_experiments', 'catalog', 'parameters',
                            'servo_plant'], capture_output=True, text=True, timeout=120)
    assert plant.returncode == 0, plant.stderr
    rows = {line.split()[0]: line.split() for line in plant.stdout.splitlines()
            if line.startswith('  ') and not line.startswith('    ')}
    from ompr_sim_plant.nodes.servo_plant import PARAMETERS
    assert set(rows) - {'name'} == set(PARAMETERS.names)
    assert rows['mass_scale'][1:] == ['double', '1', '-', '[0.1,', '10]']
    assert rows['stale_command_limit'][1:4] == ['double', '0.02', 's']

    from ompr_experiments.cli import catalog     # what `python -m ...catalog` runs

    def listing(*args):
        assert catalog.main(list(args)) == 0
        return capsys.readouterr().out
    paths = listing('paths')
    assert 'arc.sweep' in paths and 'raster' in paths and 'csv:FILE' in paths
    assert all(name in listing('strategies') for name in ('pid', 'ccc', 'ff_ccc', 'ff_ccc_ilc'))
    everything = listing()
    for node in catalog.PACKAGES:
        assert '\n%s (ros2 run ' % node in everything, node
    with pytest.raises(SystemExit) as caught:
        catalog.main(['parameters', 'servo'])
    assert caught.value.code == 2 and "unknown node 'servo'" in capsys.readouterr().err
