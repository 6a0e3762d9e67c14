"""The checks run_experiment.sh and the batch mode make before anything starts
(ompr_experiments.cli.prepare_run, one copy for both): bad CSV waypoints, a duration that
is not a whole number of sample periods, a rate outside the nodes' range, an unwritable or
non-empty --out, options repeated differently in --params: exit 2 naming option, file,
key, value and rule, nothing written. The default timing of the paper's paths is the
experiment matrix's (the README's table), --time-scaling constant the eq. 57 velocity
step; --robot sets every node's robot file; --force removes only a previous run's
output. The batch CLI: the same checks, progress lines on a pipe, Ctrl-C exits 130 and
keeps nothing."""

import math
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from ompr_experiments.cli import batch, prepare_run
from ompr_experiments.cli.prepare_run import prepare, run_options
from ompr_kinematics.core.samples import control_period_ns


def _main(capsys, *args):
    code = prepare_run.main([str(a) for a in args])
    printed = capsys.readouterr()
    return code, printed.out, printed.err


def _csv(tmp_path, text):
    path = tmp_path / 'w.csv'
    path.write_text(text)
    return path


# --------------------------------------------------------------- CSV waypoint files
@pytest.mark.parametrize('text, row, rule', [
    ('0,0\n0.1,0.05\n0.2,0\n', None, 'has 3 waypoints, at least 4 are needed'),
    ('0,0\n0.1,nan\n0.2,0\n0.3,0.1\n', 'row 2', 'NaN or infinite'),
    ('0,0\n0.1,0.05\n0.2,abc\n0.3,0.1\n', 'row 3', 'not numbers'),
    ('0.1,abc\n0.1,0.05\n0.2,0\n0.3,0.1\n', 'row 1', 'not numbers'),   # not a header row
    ('0,0\n0.1,0.05\n0.1,0.05\n0.3,0.1\n', 'rows 2 and 3', 'coincide'),
])
def test_bad_csv_contents_exit_2_naming_file_row_rule_and_write_nothing(
        tmp_path, capsys, text, row, rule):
    waypoints = _csv(tmp_path, text)
    out = tmp_path / 'run'
    code, printed, err = _main(capsys, '--path', 'csv:%s' % waypoints, '--strategy', 'pid',
                               '--out', out)
    assert code == 2, err
    assert str(waypoints) in err and rule in err, err
    assert row is None or row in err, err
    assert printed == '' and not out.exists()


def test_a_header_row_of_names_is_still_allowed(tmp_path, capsys):
    waypoints = _csv(tmp_path, 'x, y\n0,-0.05\n0.05,0\n0,0.05\n-0.05,0\n0,-0.05\n')
    code, printed, err = _main(capsys, '--path', 'csv:%s' % waypoints, '--strategy', 'pid',
                               '--out', tmp_path / 'run')
    assert code == 0, err


def test_csv_path_without_a_file_name_says_so(tmp_path, capsys):
    code, _, err = _main(capsys, '--path', 'csv:', '--strategy', 'pid', '--out',
                         tmp_path / 'run')
    assert code == 2 and '--path csv: needs the waypoint file name' in err, err
    assert not (tmp_path / 'run').exists()


# --------------------------------------------------------------- duration, rate
@pytest.mark.parametrize('path, duration, period', [('arc', '2.01', '0.02'),
                                                    ('spiral', '10.02', '0.04')])
def test_duration_must_be_a_whole_number_of_sample_periods(tmp_path, capsys, path, duration,
                                                           period):
    code, _, err = _main(capsys, '--path', path, '--strategy', 'pid', '--out',
                         tmp_path / 'run', '--duration', duration)
    assert code == 2, err
    assert '--duration %s' % duration in err and 'whole multiple' in err and period in err
    assert not (tmp_path / 'run').exists()


@pytest.mark.parametrize('rate', ['25000', '1e7', '5'])
def test_rate_outside_the_plant_and_controller_range_is_refused(tmp_path, capsys, rate):
    code, _, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out',
                         tmp_path / 'run', '--rate', rate)
    assert code == 2 and '--rate' in err and '10..20000 Hz' in err, err
    assert not (tmp_path / 'run').exists()


# --------------------------------------------------------------- --out
@pytest.mark.parametrize('make_out', ['/proc/x', 'file', 'nonempty'])
def test_an_unusable_out_is_refused_before_anything_is_written(tmp_path, capsys, make_out):
    if make_out == 'file':
        (tmp_path / 'f').write_text('x')
        out = tmp_path / 'f' / 'run'
    elif make_out == 'nonempty':
        out = tmp_path / 'run'
        out.mkdir()
        (out / 'notes.txt').write_text('mine')
    else:
        out = make_out
    code, printed, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out', out)
    assert code == 2 and '--out' in err and 'Traceback' not in err, err
    assert printed == ''
    if make_out == 'nonempty':
        assert os.listdir(out) == ['notes.txt'] and '--force' in err


def _previous_run(out):
    (out / 'logs').mkdir(parents=True)
    (out / 'logs' / 'servo_plant.log').write_text('failed')
    (out / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    (out / ('%s_0.mcap' % out.name)).write_bytes(b'\x89MCAP0\r\n')


def test_force_removes_only_a_previous_runs_output(tmp_path, capsys):
    out = tmp_path / 'run'
    _previous_run(out)
    code, _, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out', out)
    assert code == 2 and '--force' in err
    code, printed, err = _main(capsys, '--path', 'arc', '--strategy', 'mpc', '--out', out,
                               '--force')                 # a refused run removes nothing
    assert code == 2 and sorted(os.listdir(out)) == ['logs', 'metadata.yaml', 'run_0.mcap']
    code, printed, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out', out,
                               '--force')
    assert code == 0, err
    assert 'removing the previous run in %s: logs, metadata.yaml, run_0.mcap' % out in err
    assert sorted(os.listdir(out)) == ['logs']
    assert sorted(os.listdir(out / 'logs')) == ['parameters.yaml', 'run.yaml']
    (out / 'mine.txt').write_text('keep me')
    code, _, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out', out,
                         '--force')
    assert code == 2 and 'mine.txt' in err and (out / 'mine.txt').exists()


# --------------------------------------------------------------- options vs --params
def _params(tmp_path, **sections):
    path = tmp_path / 'p.yaml'
    path.write_text(yaml.safe_dump({node: {'ros__parameters': values}
                                    for node, values in sections.items()}))
    return path


@pytest.mark.parametrize('section, key, value, option', [
    ('trajectory_planner', 'duration', 5.0, ['--duration', '2']),
    ('servo_plant', 'seed', 3, []),
    ('servo_plant', 'control_rate', 500.0, []),
    ('contour_controller', 'strategy', 'ccc', []),
    ('trajectory_planner', 'time_scaling', 'smooth', ['--time-scaling', 'constant']),
])
def test_an_option_set_differently_in_the_parameter_file_is_refused(
        tmp_path, capsys, section, key, value, option):
    params = _params(tmp_path, **{section: {key: value}})
    code, _, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out',
                         tmp_path / 'run', '--params', params, *option)
    assert code == 2, err
    assert '%s: %s.ros__parameters.%s' % (params, section, key) in err, err
    assert not (tmp_path / 'run').exists()


def test_robot_sets_every_nodes_robot_file(tmp_path, capsys):
    from ompr_kinematics.core.robot_model import default_robot_file
    robot = tmp_path / 'my_robot.yaml'
    robot.write_text(open(default_robot_file(), encoding='utf-8').read())
    code, printed, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out',
                               tmp_path / 'run', '--robot', robot)
    assert code == 0, err
    run = yaml.safe_load((tmp_path / 'run' / 'logs' / 'run.yaml').read_text())
    for node in ('serial_inverse_solver', 'servo_plant', 'contour_controller', 'recorder'):
        assert run[node]['ros__parameters']['robot_file'] == str(robot), node
    assert 'ROBOT_FILE=%s' % robot in printed
    other = _params(tmp_path, servo_plant={'robot_file': str(default_robot_file())})
    code, _, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out',
                         tmp_path / 'run2', '--robot', robot, '--params', other)
    assert code == 2 and '--robot' in err
    code, _, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out',
                         tmp_path / 'run3', '--robot', tmp_path / 'none.yaml')
    assert code == 2 and '--robot: robot file' in err and 'does not exist' in err


# --------------------------------------------------------------- timing
UNUSED_OUT = '/nonexistent-ompr-out/run'      # checked, never created by prepare()


def _reference(path, **options):
    return prepare(run_options(path, 'pid', UNUSED_OUT, **options))['plan'].samples


@pytest.mark.parametrize('path', ['line', 'arc', 'spiral'])
def test_the_paper_paths_default_to_the_matrix_timing_of_the_readme_table(path):
    """run_experiment.sh --path P samples exactly the reference run_paper_experiments.sh
    runs (the matrix's planner parameters), which starts and ends at rest."""
    from ompr_contour_ctrl.core.trajectories import plan_trajectory
    from ompr_experiments.paper import default_config_file, load_paper_config
    matrix = load_paper_config(default_config_file())['paths'][path]['planner']
    expected = plan_trajectory(path, **matrix).samples
    default = _reference(path)
    np.testing.assert_array_equal(default.position, expected.position)
    np.testing.assert_array_equal(default.velocity, expected.velocity)
    assert np.abs(default.velocity[0]).max() < 1e-12 and np.abs(default.velocity[-1]).max() < 1e-12


def test_time_scaling_constant_gives_eq_57s_velocity_step():
    v0 = np.linalg.norm(_reference('arc', time_scaling='constant').velocity[0])
    assert v0 == pytest.approx(2.0 * math.pi * 0.2 / 20.0, rel=1e-9)    # 62.8 mm/s at t = 0
    prepared = prepare(run_options('arc', 'pid', UNUSED_OUT, time_scaling='constant'))
    assert prepared['timing'].startswith('constant speed')


def test_the_default_ramp_fits_a_short_duration_and_other_paths_keep_their_timing():
    prepared = prepare(run_options('arc', 'pid', UNUSED_OUT, duration=1.0))
    assert prepared['run']['trajectory_planner']['ramp_time'] == 0.5
    assert prepared['timing'] == 'smooth start and stop, ramp 0.5 s (the paper matrix, ' \
        'paper_experiments.yaml)'
    assert prepare(run_options('ellipse', 'pid', UNUSED_OUT))['timing'].startswith(
        'constant speed')
    smooth = prepare(run_options('ellipse', 'pid', UNUSED_OUT, time_scaling='smooth'))
    assert smooth['plan'].spec.time_scaling == 'smooth'


# --------------------------------------------------------------- the batch CLI
def _batch(capsys, *args):
    code = batch.main([str(a) for a in args])
    printed = capsys.readouterr()
    return code, printed.out, printed.err


@pytest.mark.parametrize('args, named', [
    (['--rate', '25000', '--duration', '0.1'], '--rate 25000: outside 10..20000 Hz'),
    (['--duration', '0.13'], '--duration 0.13'),
    (['--path', 'csv:'], '--path csv: needs the waypoint file name'),
])
def test_batch_refuses_what_the_script_refuses_and_writes_nothing(tmp_path, capsys, args,
                                                                   named):
    argv = ['--path', 'arc', '--strategy', 'pid', '--out', tmp_path / 'b'] + args
    code, _, err = _batch(capsys, *argv)
    assert code == 2 and named in err, err
    assert not (tmp_path / 'b').exists()


def test_batch_refuses_a_run_larger_than_the_memory(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(batch, '_available_memory', lambda: 10 ** 6)
    code, _, err = _batch(capsys, '--path', 'arc', '--strategy', 'pid', '--out',
                          tmp_path / 'b', '--duration', '0.5')
    assert code == 2 and '1000 plant steps' in err and 'GB available' in err, err
    assert not (tmp_path / 'b').exists()


def test_batch_shows_progress_as_lines_on_a_pipe(tmp_path, capsys):
    code, printed, err = _batch(capsys, '--path', 'arc', '--strategy', 'pid', '--out',
                                tmp_path / 'b', '--duration', '0.5', '--no-bag')
    assert code == 0, err
    lines = [line for line in err.splitlines() if line.startswith('batch: ') and '%' in line]
    assert [line.split('%')[0].split()[-1] for line in lines] == \
        [str(10 * i) for i in range(1, 10)]
    assert '\r' not in err
    assert 'timing: smooth start and stop' in printed
    assert printed.splitlines()[-1].startswith('arc pid: max contour error')


def test_batch_ctrl_c_exits_130_without_traceback_and_keeps_nothing(tmp_path):
    out = tmp_path / 'b'
    process = subprocess.Popen([sys.executable, '-m', 'ompr_experiments.cli.batch', '--path',
                                'arc', '--strategy', 'pid', '--out', str(out), '--passes',
                                '3'], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    seen = []
    for line in process.stderr:
        seen.append(line)
        if '10 %' in line:
            process.send_signal(signal.SIGINT)
            break
    _, rest = process.communicate(timeout=120)
    err = ''.join(seen) + rest
    assert process.returncode == 130, err
    assert 'Traceback' not in err
    assert 'SIGINT while simulating' in err and 'nothing is kept' in err
    assert not out.exists()


@pytest.mark.parametrize('rate, period_ns', [(1000.0, 1_000_000), (2000, 500_000),
                                             (500.0, 2_000_000), (20000.0, 50_000)])
def test_control_period_of_a_rate(rate, period_ns):
    assert control_period_ns(rate) == period_ns and period_ns * rate == 1e9


@pytest.mark.parametrize('rate', [3000.0, 7.0, 0.0, -1000.0, float('nan')])
def test_a_rate_without_a_whole_nanosecond_period_is_refused(rate):
    with pytest.raises(ValueError, match='Hz'):
        control_period_ns(rate)


def test_prepare_run_and_the_controller_refuse_3000_hz(tmp_path, capsys, ros_context):
    """The run script and the node say the same, from the one check (core.samples)."""
    code, _, err = _main(capsys, '--path', 'arc', '--strategy', 'pid', '--out',
                         tmp_path / 'run', '--rate', '3000')
    assert code == 2 and '--rate 3000 Hz is not a whole number of nanoseconds' in err, err
    assert not (tmp_path / 'run').exists()
    from rclpy.parameter import Parameter
    from ompr_contour_ctrl.nodes.contour_controller import ContourControllerNode
    with pytest.raises(ValueError, match="parameter 'control_rate': 3000 Hz is not a whole"):
        ContourControllerNode(context=ros_context, parameter_overrides=[
            Parameter('control_rate', value=3000.0)])
