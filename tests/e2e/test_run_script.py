"""scripts/run_experiment.sh as a new user meets it: --help exits 0 and says which timing
is in force; usage errors are the script's own; bad CSV files, durations, rates, --out
and --robot are refused before any node starts (exit 2, named, no traceback, nothing
written); --list runs the catalog; SIGTERM stops the graph and exits 143 leaving a bag
that bag_tool marks incomplete, whose --out --force then reuses (progress as lines on a
pipe, the node logs in --out/logs while the run goes); SIGINT during start-up stops
every node and exits 130."""

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from support import RUN_EXPERIMENT, ScriptRun

pytestmark = pytest.mark.e2e


def script(*args, timeout=300, env=None):
    return subprocess.run([str(RUN_EXPERIMENT), *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_help_exits_0_and_says_which_timing_is_in_force():
    result = script('--help')
    assert result.returncode == 0, result.stderr
    text = result.stdout
    assert text.startswith('Run one contour control experiment')
    for option in ('--time-scaling smooth|constant', '--robot FILE', '--force', '--list',
                   '--duration S', 'whole multiple of the path\'s sample', '10..20000 Hz'):
        assert option in text, option
    assert 'Timing in force by default: line, arc and spiral start and stop' in text
    assert 'config/paper_experiments.yaml' in text


@pytest.mark.parametrize('args, message', [
    (['--path'], '--path needs a value'),
    (['--path', 'arc', '--strategy', 'pid', '--out', 'x', '--duration', 'abc'],
     "--duration: 'abc' is not a positive number of seconds"),
    (['--path', 'arc', '--strategy', 'pid', '--out', 'x', '--seed', '-1'],
     "--seed: '-1' is not a whole number"),
    (['--path', 'arc', '--bogus'], 'unknown option --bogus'),
])
def test_usage_errors_get_the_scripts_own_usage(args, message):
    result = script(*args)
    assert result.returncode == 2
    assert 'run_experiment: error: %s' % message in result.stderr, result.stderr
    assert 'usage: scripts/run_experiment.sh --path PATH --strategy STRATEGY --out DIR' \
        in result.stderr
    for internal in ('parameter null', '--write', 'prepare_run', 'Traceback'):
        assert internal not in result.stderr


@pytest.mark.parametrize('case', ['csv_3_rows', 'csv_empty_name', 'duration', 'rate',
                                  'out_proc', 'robot'])
def test_checks_fail_before_any_node_starts_naming_what_is_wrong(tmp_path, case):
    out = tmp_path / 'run'
    waypoints = tmp_path / 'three.csv'
    waypoints.write_text('0,0\n0.1,0.05\n0.2,0\n')
    args, named = {
        'csv_3_rows': (['--path', 'csv:%s' % waypoints],
                       "--path: csv file '%s' has 3 waypoints, at least 4 are needed" % waypoints),
        'csv_empty_name': (['--path', 'csv:'], '--path csv: needs the waypoint file name'),
        'duration': (['--path', 'arc', '--duration', '2.01'],
                     '--duration 2.01: duration 2.01 s must be a positive whole multiple of '
                     'sample_period 0.02 s'),
        'rate': (['--path', 'arc', '--rate', '25000'], '--rate 25000: outside 10..20000 Hz'),
        'out_proc': (['--path', 'arc'], '--out: cannot create /proc/x'),
        'robot': (['--path', 'arc', '--robot', tmp_path / 'none.yaml'],
                  '--robot: robot file %s does not exist' % (tmp_path / 'none.yaml')),
    }[case]
    work = tmp_path / 'tmp'
    work.mkdir()
    result = script(*args, '--strategy', 'pid', '--out', '/proc/x' if case == 'out_proc'
                    else out, env=dict(os.environ, TMPDIR=str(work)))
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'run_experiment: error: %s' % named in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr and 'Exception' not in result.stderr
    assert not out.exists() and os.listdir(work) == []      # nothing written, no temp run


def test_list_runs_the_catalog_with_its_arguments():
    direct = subprocess.run([sys.executable, '-m', 'ompr_experiments.cli.catalog', 'paths'],
                            capture_output=True, text=True, timeout=120)
    listed = script('--list', 'paths')
    assert (listed.returncode, listed.stdout) == (direct.returncode, direct.stdout)


def _no_process_of(out):
    """True when no process has the run's --out in its command line (its nodes)."""
    for process in psutil.process_iter(['cmdline']):
        try:
            if any(str(out) in part for part in process.info['cmdline'] or ()):
                return False
        except psutil.Error:
            continue
    return True


def test_sigterm_exits_143_the_bag_is_marked_incomplete_and_force_reuses_out(
        tmp_path, ros_domain_id):
    out = tmp_path / 'arc'
    run = ScriptRun(tmp_path, '--path', 'arc', '--strategy', 'pid', '--out', out,
                    domain=ros_domain_id, quiet=False)
    # the node logs are in --out/logs while the run goes
    assert run.wait_for('servo_plant', '(20 %)'), run.finish()
    run.process.send_signal(signal.SIGTERM)
    code, stdout, stderr = run.finish(timeout=120)
    assert code == 143, stdout + stderr
    assert 'run_experiment: SIGTERM: stopping the graph' in stderr
    assert 'the bag in %s holds the run up to the signal (incomplete)' % out in stderr
    assert 'Traceback' not in stderr and _no_process_of(out)
    report = subprocess.run(['ros2', 'run', 'ompr_experiments', 'bag_tool', 'report',
                             str(out), '--brief'], capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr
    assert 'bag_tool report: warning: incomplete run: the plant states end at' in report.stderr

    refused = script('--path', 'arc', '--strategy', 'pid', '--out', out)
    assert refused.returncode == 2 and '--force' in refused.stderr
    again = script('--path', 'arc', '--strategy', 'pid', '--out', out, '--duration', '4',
                   '--force', env=dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id)))
    assert again.returncode == 0, again.stdout + again.stderr
    assert 'removing the previous run in %s: arc_0.mcap, logs, metadata.yaml' % out \
        in again.stderr
    lines = again.stdout.splitlines()
    assert lines[1] == '  timing: smooth start and stop, ramp 1 s (the paper matrix, ' \
        'paper_experiments.yaml)'
    assert any(line.startswith('  step ') and '%)' in line for line in lines), again.stdout
    assert '\r' not in again.stdout                          # lines on a pipe, no redraws
    assert lines[-1].startswith('arc pid: max contour error') and lines[-1].endswith('4.5 s')
    report = subprocess.run(['ros2', 'run', 'ompr_experiments', 'bag_tool', 'report',
                             str(out), '--brief'], capture_output=True, text=True, timeout=120)
    assert report.returncode == 0 and 'warning' not in report.stderr, report.stderr


def test_sigint_during_start_up_stops_every_node_and_exits_130(tmp_path, ros_domain_id):
    out = tmp_path / 'arc'
    run = ScriptRun(tmp_path, '--path', 'arc', '--strategy', 'pid', '--out', out,
                    domain=ros_domain_id)
    deadline = time.monotonic() + 120
    while not (out / 'logs' / 'servo_plant.log').exists() and time.monotonic() < deadline \
            and run.process.poll() is None:
        time.sleep(0.02)
    assert run.log('recorder'), 'the run did not start its nodes'
    run.process.send_signal(signal.SIGINT)
    code, _, stderr = run.finish(timeout=60)
    assert code == 130, stderr
    assert 'run_experiment: SIGINT: stopping the graph' in stderr
    assert 'Killed' not in stderr and _no_process_of(out)
