"""Real-time mode with every node its own process (scripts/run_experiment.sh --mode
realtime): right answers, or a named failure with a non-zero exit.

- a short arc in real time gives the lock-step run's contour error (within 2x; the batch
  mode is the lock-step graph, tests/e2e/test_determinism.py); the plant starts its wall
  clock only after the readiness handshake (state 0 answered), so no period is without
  a command, and `bag_tool report` shows the deadline figures;
- the same run with the controller process stopped (SIGSTOP) for a moment mid-run: the
  plant has to hold, stops the run with the Fault realtime_hold and exits 1, and the
  script says so and exits 1.

Pass criterion on a loaded 2-core CI machine. A real-time answer equals the lock-step one
only while commands come in time; a controller that stalls for a few periods changes it
(measured in the core, the short arc below: a 16 ms stall multiplies ff_ccc's 1.4 um by 9-20
and pid's 26 um by 1.0-1.3; at 500 Hz ten 1-period-late commands in a hundred move pid by
< 10 %). So: pid, 500 Hz, a 1.5 s reference, the plant's default stale_command_limit
(0.02 s: a longer stall is a hold, a named failure) and deadline_miss_limit 0.5 (late
commands allowed). Every attempt must be right (exit 0, within 2x) or fail named
(realtime_hold / deadline_misses, exit 1); a loaded machine may stall for longer than
0.02 s, so up to ATTEMPTS runs, of which one must complete.
"""

import json
import math
import signal
import subprocess

import pytest
import yaml

from support import DomainPool, ScriptRun

pytestmark = pytest.mark.e2e

RATE = 500
STRATEGY = 'pid'
ATTEMPTS = 3
NAMED_STOPS = ('realtime_hold', 'deadline_misses')
PLANNER = {'arc.sweep': 2.0 * math.pi * 1.5 / 20.0, 'duration': 1.5,
           'time_scaling': 'smooth', 'ramp_time': 0.5}
PLANT = {'deadline_miss_limit': 0.5}
FINAL_STEP = int((1.5 + 0.5) * RATE)           # reference + the plant's settle time


@pytest.fixture(scope='module')
def params(tmp_path_factory):
    path = tmp_path_factory.mktemp('realtime') / 'rt.yaml'
    path.write_text(yaml.safe_dump({'trajectory_planner': {'ros__parameters': PLANNER},
                                    'servo_plant': {'ros__parameters': PLANT}}))
    return path


def _report(bag):
    result = subprocess.run(['ros2', 'run', 'ompr_experiments', 'bag_tool', 'report',
                             str(bag), '--json'], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def _start(tmp, params, domain):
    tmp.mkdir(parents=True)
    return ScriptRun(tmp, '--path', 'arc', '--strategy', STRATEGY, '--rate', RATE,
                     '--mode', 'realtime', '--params', params, '--out', tmp / 'bag',
                     domain=domain)


def _end(run):
    if run.process.poll() is None:
        run.process.terminate()
        run.process.communicate(timeout=60)


def _named_stop(err):
    return next((code for code in NAMED_STOPS if '%s: ' % code in err), None)


def _realtime_runs(tmp, params, domain):
    """Attempts until one completes: [(exit code, stdout, stderr, bag), ...]."""
    attempts = []
    for attempt in range(ATTEMPTS):
        run = _start(tmp / str(attempt), params, domain)
        try:
            attempts.append(run.finish(timeout=300) + (tmp / str(attempt) / 'bag',))
        finally:
            _end(run)
        if attempts[-1][0] == 0 or not _named_stop(attempts[-1][2]):
            break                      # complete, or a failure the test reports
    return attempts


def _stopped_controller_run(tmp, params, domain):
    """The run with the controller SIGSTOPped once the plant is 10 % into the run, until
    the plant has stopped; SIGCONT then (the script stops it as usual). Again if the run
    stopped by itself (named) before: (processes stopped, code, stdout, stderr, bag)."""
    for attempt in range(ATTEMPTS):
        run = _start(tmp / str(attempt), params, domain)
        stopped = []
        try:
            if run.wait_for('servo_plant', '(10 %)', timeout=180):
                stopped = [p for p in run.node_processes('contour_controller')
                           if p.cmdline()[1:2] and
                           p.cmdline()[1].endswith('/contour_controller')]
                for process in stopped:
                    process.send_signal(signal.SIGSTOP)
                run.wait_for('servo_plant', 'run stopped', timeout=60)
            for process in stopped:
                process.send_signal(signal.SIGCONT)
            result = (len(stopped),) + run.finish(timeout=300) + (tmp / str(attempt) / 'bag',)
        finally:
            for process in stopped:
                try:
                    process.send_signal(signal.SIGCONT)
                except Exception:
                    pass
            _end(run)
        if stopped or not _named_stop(result[3]):
            return result
    return result


@pytest.fixture(scope='module')
def runs(tmp_path_factory, params, ros_domain_id, second_domain_id):
    """Both graph runs at once, each in a domain of its own, and the lock-step reference."""
    tmp = tmp_path_factory.mktemp('runs')
    pool = DomainPool([ros_domain_id, second_domain_id])
    try:
        futures = {'realtime': pool.submit(_realtime_runs, tmp / 'rt', params),
                   'stopped': pool.submit(_stopped_controller_run, tmp / 'stopped', params)}
        lockstep = subprocess.run(
            ['ros2', 'run', 'ompr_experiments', 'batch', '--path', 'arc', '--strategy',
             STRATEGY, '--rate', str(RATE), '--params', str(params), '--out',
             str(tmp / 'lockstep'), '--no-bag', '--quiet'],
            capture_output=True, text=True, timeout=300)
        assert lockstep.returncode == 0, lockstep.stderr
        results = {name: future.result(timeout=1800) for name, future in futures.items()}
    finally:
        pool.close()
    results['lockstep'] = json.loads((tmp / 'lockstep' / 'results.json').read_text())
    return results


def test_realtime_run_gives_the_lockstep_contour_error(runs):
    lockstep = runs['lockstep']['runs'][0]['max_contour_error_mm']
    attempts = runs['realtime']
    for code, out, err, bag in attempts:
        if code != 0:                   # a named stop, exit 1, and the report says why
            assert code == 1 and _named_stop(err), out + err
            assert _report(bag)['realtime']['stopped_by'] == _named_stop(err)
            continue
        plant_log = (bag / 'logs' / 'servo_plant.log').read_text()
        assert 'real time started: state 0 answered' in plant_log
        report = _report(bag)
        assert 0 < report['max_contour_error_mm'] <= 2.0 * lockstep, (report, lockstep)
        deadlines = report['realtime']
        # the handshake: the wall clock starts once the controller answered, so no period
        # is without a command; no hold; the figures of /diagnostics are in the report
        assert deadlines['missing'] == 0 and deadlines['held'] == 0
        assert deadlines['deadline_misses'] == deadlines['late'] <= \
            deadlines['deadline_misses_allowed'] == FINAL_STEP // 2
        assert deadlines['step'] == deadlines['final_step'] == FINAL_STEP
        assert deadlines['stopped_by'] is None and deadlines['stale'] == 0
        assert 'real time: late %d' % deadlines['late'] in out   # the script's last lines
    assert attempts[-1][0] == 0, 'no real-time run of %d completed' % len(attempts)


def test_controller_stopped_mid_run_stops_the_run_named(runs):
    stopped, code, out, err, bag = runs['stopped']
    assert stopped == 1, out + err
    assert code == 1, out + err
    # the script names the node, its status and (its last log lines) the reason
    assert 'node servo_plant exited with status 1' in err
    assert 'realtime_hold: the plant had to hold at step' in err
    deadlines = _report(bag)['realtime']
    assert deadlines['stopped_by'] == 'realtime_hold' and deadlines['held'] == 1
    assert deadlines['stale'] == 1 and deadlines['worst_late_steps'] > 0.02 * RATE
