"""Studies on a real Dask cluster (ompr_experiments.study, `ros2 run ompr_experiments study`).

- a 2 x 2 study on a LocalCluster of 2 worker processes gives 4 rows equal to run_batch's
  figures for the same cells (run here, in this process, without Dask); run again on its
  folder it runs nothing;
- a failing cell (gains the controller's stability check refuses) is a row with its error
  and the other cells complete;
- the same study through the CLI against a real `dask scheduler` and two `dask worker`
  processes started here on 127.0.0.1 gives the same rows (and every Dask socket is on
  127.0.0.1);
- a graph-mode cell (scripts/run_experiment.sh in the worker's own ROS domain) gives the
  tool trajectory of its batch-mode cell to 1e-9 m;
- SIGINT to a running `study run` keeps the finished rows; the next run does the rest.
Cells are short (1 s of reference) to keep the module near a minute."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest
import yaml

from support import non_loopback_addresses

pytestmark = pytest.mark.e2e

ARC_SWEEP = 2.0 * math.pi * 1.0 / 20.0     # 1 s of the paper's arc (20 s per turn)
PLANNER = {'time_scaling': 'smooth', 'ramp_time': 0.3}
FIXED = {'duration': 1.0, 'trajectory_planner.time_scaling': 'smooth',
         'trajectory_planner.ramp_time': 0.3, 'trajectory_planner.line.end_x': -0.315,
         'trajectory_planner.arc.sweep': ARC_SWEEP}
GRID = {'strategy': ['pid', 'ff_ccc'], 'path': ['line', 'arc']}
FIGURES = ('max_contour_error_mm', 'rms_contour_error_mm', 'max_contour_error_3d_mm',
           'max_velocity_error_x_mm_s', 'max_velocity_error_y_mm_s')


def write_spec(folder, name, **entries):
    data = {'study': name, 'fixed': dict(FIXED), 'axes': [{'grid': dict(GRID)}]}
    data.update(entries)
    path = os.path.join(str(folder), name + '.yaml')
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump(data, stream, sort_keys=False)
    return path


def arc_only(**values):
    """FIXED for a study of the arc alone (no line parameter: it would go unused)."""
    fixed = {k: v for k, v in FIXED.items() if 'line.' not in k}
    fixed.update(values, path='arc')
    return fixed


def path_parameters(path):
    own = {'line': {'line.end_x': -0.315}, 'arc': {'arc.sweep': ARC_SWEEP}}[path]
    return dict(PLANNER, duration=1.0, **own)


def rows_of(folder):
    from ompr_experiments.study.store import read_csv
    return {(r['strategy'], r['path']): r for r in read_csv(os.path.join(folder,
                                                                          'results.csv'))}


def study_command(*args):
    return [sys.executable, '-m', 'ompr_experiments.cli.study'] + [str(a) for a in args]


@pytest.fixture(scope='module')
def cluster():
    """A LocalCluster of 2 worker processes (the embedded cluster of `study run`)."""
    from ompr_experiments.study.engine import dask_client
    with dask_client(workers=2) as client:
        yield client


@pytest.fixture(scope='module')
def grid_study(cluster, tmp_path_factory):
    """The 2 x 2 study run once on the LocalCluster: (spec, folder, result)."""
    from ompr_experiments.study.engine import run_study
    from ompr_experiments.study.spec import load_spec
    folder = tmp_path_factory.mktemp('grid')
    spec = load_spec(write_spec(folder, 'grid'))
    result = run_study(spec, str(folder / 'out'), client=cluster)
    return spec, str(folder / 'out'), result


def test_a_2x2_study_on_two_workers_gives_run_batchs_figures(grid_study, cluster):
    from ompr_experiments.core.batch import run_batch
    from ompr_experiments.core.metrics import run_metrics
    _, out, result = grid_study
    assert (result.ran, result.failed, result.skipped, result.interrupted) == (4, 0, 0, False)
    rows = rows_of(out)
    assert sorted(rows) == sorted((s, p) for s in GRID['strategy'] for p in GRID['path'])
    assert len({r['worker'] for r in rows.values()}) == 2          # both workers ran cells
    for (strategy, path), row in rows.items():
        assert row['status'] == 'ok' and row['error'] is None
        expected = run_metrics(run_batch(path, strategy, path_parameters=path_parameters(path)))
        for figure in FIGURES:
            assert row[figure] == pytest.approx(expected[figure], rel=1e-12, abs=1e-15), \
                (strategy, path, figure)
    # every socket of the embedded cluster (this process: scheduler; nannies, workers)
    # is on 127.0.0.1
    pids = set(cluster.run(os.getpid).values())
    assert len(pids) == 2
    for process in [psutil.Process()] + psutil.Process().children(recursive=True):
        assert non_loopback_addresses(process.pid) == [], process.cmdline()


def test_running_the_study_again_runs_nothing(grid_study, cluster):
    from ompr_experiments.study.engine import run_study
    spec, out, _ = grid_study
    before = open(os.path.join(out, 'cells.jsonl')).read()
    again = run_study(spec, out, client=cluster)
    assert (again.ran, again.skipped, again.failed) == (0, 4, 0)
    assert open(os.path.join(out, 'cells.jsonl')).read() == before
    assert len(rows_of(out)) == 4


def test_the_report_gives_mean_p95_and_worst_per_strategy(grid_study):
    from ompr_experiments.study.report import write_report
    _, out, _ = grid_study
    summary = write_report(out)
    text = open(summary).read()
    rows = rows_of(out)
    for strategy in GRID['strategy']:
        values = np.array([rows[(strategy, p)]['max_contour_error_mm'] for p in GRID['path']])
        # numpy on the table's column: n, mean, p95 (linear), worst = max
        assert '| %s | 2 | %.4g | %.4g | %.4g |' % (
            strategy, values.mean(), np.percentile(values, 95), values.max()) in text
    assert '| path | strategy | n | mean | p95 | worst |' in text
    plots = [f for f in os.listdir(os.path.dirname(summary)) if f.endswith('.png')]
    assert 'max_contour_error_mm_box.png' in plots
    assert json.load(open(os.path.join(os.path.dirname(summary), 'summary.json')))


def test_a_failing_cell_is_a_row_with_its_error_and_the_others_complete(cluster, tmp_path):
    from ompr_experiments.study.engine import run_study
    from ompr_experiments.study.spec import load_spec
    from ompr_experiments.study.store import read_csv
    kp = 'gains.strategies.ff_ccc.cross_coupling_controller.kp'
    spec = load_spec(write_spec(tmp_path, 'failing', fixed=arc_only(strategy='ff_ccc'),
                                axes=[{'grid': {kp: [1.0, 400.0, 2.0]}}]))
    result = run_study(spec, str(tmp_path / 'out'), client=cluster)
    assert (result.ran, result.failed) == (3, 1)
    rows = {r[kp]: r for r in read_csv(str(tmp_path / 'out' / 'results.csv'))}
    assert rows[400.0]['status'] == 'failed'
    assert rows[400.0]['error'].startswith('StabilityError: strategy \'ff_ccc\' is unstable')
    assert 'ompr_study_worker_' not in rows[400.0]['error']
    assert rows[400.0]['max_contour_error_mm'] is None
    for value in (1.0, 2.0):
        assert rows[value]['status'] == 'ok' and rows[value]['max_contour_error_mm'] > 0
    # --retry-failed runs the failed cell again (and fails it again); the others stay
    again = run_study(spec, str(tmp_path / 'out'), client=cluster, retry_failed=True)
    assert (again.ran, again.failed, again.skipped) == (1, 1, 2)


def _wait_for_file(path, process, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not os.path.exists(path):
        assert process.poll() is None, 'the scheduler exited %s' % process.returncode
        assert time.monotonic() < deadline, 'no scheduler file after %g s' % timeout
        time.sleep(0.1)


def test_the_same_study_on_a_dask_scheduler_and_two_workers_gives_the_same_rows(
        grid_study, tmp_path):
    from distributed import Client
    _, local_out, _ = grid_study
    scheduler_file = str(tmp_path / 'scheduler.json')
    dask = os.path.join(os.path.dirname(sys.executable), 'dask')
    local = ['--host', '127.0.0.1', '--dashboard-address', '127.0.0.1:0']
    processes = [subprocess.Popen([dask, 'scheduler', '--port', '0', '--scheduler-file',
                                   scheduler_file] + local,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for_file(scheduler_file, processes[0])
        for _ in range(2):
            processes.append(subprocess.Popen(
                [dask, 'worker', '--scheduler-file', scheduler_file, '--nthreads', '1',
                 '--nworkers', '1', '--no-nanny'] + local,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = json.load(open(scheduler_file))['address']
        assert address.startswith('tcp://127.0.0.1:')
        with Client(address, timeout='30s') as client:
            client.wait_for_workers(2, timeout=120)
        spec = write_spec(tmp_path, 'grid')
        out = str(tmp_path / 'out')
        done = subprocess.run(study_command('run', spec, '--out', out, '--scheduler', address),
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        assert '4 cells run (0 failed)' in done.stdout
        assert 'study: 4/4 done, 0 failed' in done.stderr          # progress lines on a pipe
        for pid in (p.pid for p in processes):
            assert non_loopback_addresses(pid) == []
    finally:                     # the workers first: they say goodbye to the scheduler
        for process in processes[1:] + processes[:1]:
            process.terminate()
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:    # never leave a process behind
                process.kill()
                process.wait(timeout=30)
    remote, local = rows_of(out), rows_of(local_out)
    assert sorted(remote) == sorted(local)
    for cell, row in remote.items():
        assert row['key'] == local[cell]['key']
        for figure in FIGURES:
            assert row[figure] == local[cell][figure], (cell, figure)


def test_a_graph_mode_cell_equals_its_batch_mode_cell(cluster, tmp_path):
    """The node graph in a worker's own domain: the tool trajectory of the batch loop
    to 1e-9 m (noise and a random load disturbance on, so the seed matters)."""
    from ompr_experiments.bag_reader import read_run
    from ompr_experiments.core.batch import run_batch
    from ompr_experiments.study.engine import run_study
    from ompr_experiments.study.spec import load_spec
    from ompr_experiments.study.store import read_csv
    noise = {'servo_plant.position_noise_std': 1e-7, 'servo_plant.disturbance_std': 2.0}
    fixed = arc_only(strategy='ff_ccc', seed=3, **noise)
    spec = load_spec(write_spec(tmp_path, 'graph', mode='graph', keep_bags=True, fixed=fixed,
                                axes=[{'seeds': [3]}]))
    result = run_study(spec, str(tmp_path / 'out'), client=cluster)
    assert (result.ran, result.failed) == (1, 0), open(tmp_path / 'out' / 'cells.jsonl').read()
    row = read_csv(str(tmp_path / 'out' / 'results.csv'))[0]
    graph = read_run(row['bag'])
    assert graph.run['mode'] == 'lockstep'
    batch = run_batch('arc', 'ff_ccc', seed=3, path_parameters=path_parameters('arc'),
                      plant_options={'position_noise_std': [1e-7] * 5,
                                     'disturbance_std': [2.0] * 5})
    assert graph.tool_position.shape == batch.tool_position.shape
    assert np.max(np.abs(graph.tool_position - batch.tool_position)) < 1e-9
    from ompr_experiments.core.metrics import run_metrics
    assert row['max_contour_error_mm'] == pytest.approx(
        run_metrics(batch)['max_contour_error_mm'], abs=1e-6)      # 1e-9 m


def test_sigint_keeps_the_finished_rows_and_the_next_run_does_the_rest(tmp_path):
    spec = write_spec(tmp_path, 'interrupted', axes=[{'grid': dict(GRID)},
                                                     {'seeds': {'count': 3}}])
    out = str(tmp_path / 'out')
    process = subprocess.Popen(study_command('run', spec, '--out', out, '--workers', '1'),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rows = os.path.join(out, 'cells.jsonl')
    deadline = time.monotonic() + 120
    while not (os.path.exists(rows) and open(rows).read().count('\n') >= 1):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert 'interrupted' in stderr and 'Traceback' not in stderr
    kept = [json.loads(line) for line in open(rows)]
    assert 1 <= len(kept) < 12 and all(r['status'] == 'ok' for r in kept)
    from ompr_experiments.study.store import read_csv
    table = read_csv(os.path.join(out, 'results.csv'))
    assert sorted(r['key'] for r in table) == sorted(r['key'] for r in kept)
    done = subprocess.run(study_command('run', spec, '--out', out, '--workers', '1'),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert '%d cells run (0 failed), %d already done' % (12 - len(kept), len(kept)) \
        in done.stdout
    assert len(read_csv(os.path.join(out, 'results.csv'))) == 12


KP = 'gains.strategies.ff_ccc.cross_coupling_controller.kp'
KI = 'gains.strategies.ff_ccc.cross_coupling_controller.ki'


def test_tune_finds_gains_that_a_run_with_its_params_file_confirms(cluster, tmp_path):
    """3 TPE trials (the defaults first) on 2 cells; the best gains written as a --params
    file give, run on their own through the batch CLI's checks and run_batch, the trial's
    value; the validation study compares default and tuned gains on another cell."""
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    from ompr_experiments.core.metrics import run_metrics
    from ompr_experiments.study.spec import load_spec
    from ompr_experiments.study.store import read_csv
    from ompr_experiments.study.tune import tune
    fixed = {k: v for k, v in FIXED.items() if k != 'duration'}
    fixed.update(strategy='ff_ccc', duration=1.0)
    spec = load_spec(write_spec(tmp_path, 'tuning', fixed=fixed,
                                axes=[{'grid': {'path': ['line', 'arc']}}],
                                tune={'trials': 3, 'seed': 2, 'parallel': 2,
                                      'parameters': {KP: {'log_uniform': [0.5, 8.0]},
                                                     KI: {'log_uniform': [2.0, 100.0]}},
                                      'validate': {'mode': 'batch', 'fixed': arc_only(
                                          strategy='ff_ccc', seed=1)}}))
    out = str(tmp_path / 'out')
    result = tune(spec, out, client=cluster)
    trials = read_csv(os.path.join(out, 'trials.csv'))
    assert len(trials) == 3 and trials[0]['defaults'] is True
    assert (trials[0][KP], trials[0][KI]) == (2.0, 20.0)        # controller_gains.yaml
    feasible = [t for t in trials if t['feasible']]
    best = min(feasible, key=lambda t: t['value'])
    assert result.best_value == best['value'] and result.best == {KP: best[KP], KI: best[KI]}
    assert os.path.getsize(os.path.join(out, 'history.png')) > 1000
    # the --params file on its own: the same worst figure over the two cells
    worst = 0.0
    for path in ('line', 'arc'):
        params = batch_parameters(path, 'ff_ccc', str(tmp_path / ('check_' + path)),
                                  duration=1.0, params=os.path.join(out, 'best_params.yaml'))
        planner = {k.split('.', 1)[1]: v for k, v in FIXED.items()
                   if k.startswith('trajectory_planner.') and
                   (k.count('.') == 1 or k.split('.')[1] == path)}
        params['trajectory_planner'].update(planner)
        worst = max(worst, run_metrics(run_batch_parameters(params))['max_contour_error_mm'])
    assert worst == pytest.approx(result.best_value, rel=1e-12)
    rows = read_csv(os.path.join(out, 'validation', 'results.csv'))
    assert sorted(r['gains'] for r in rows) == ['default', 'tuned']
    assert 'tuned / default' in open(os.path.join(out, 'summary.md')).read()


def test_tune_counts_trials_the_stability_check_refuses_as_failed_not_a_crash(
        cluster, tmp_path):
    from ompr_experiments.study.spec import load_spec
    from ompr_experiments.study.store import read_csv
    from ompr_experiments.study.tune import tune
    spec = load_spec(write_spec(tmp_path, 'unstable', fixed=arc_only(strategy='ff_ccc'),
                                axes=[{'seeds': [0]}],
                                tune={'trials': 2, 'parameters': {
                                    KP: {'uniform': [300.0, 500.0]}}}))
    result = tune(spec, str(tmp_path / 'out'), client=cluster)
    trials = read_csv(str(tmp_path / 'out' / 'trials.csv'))
    assert [t['state'] for t in trials] == ['FAIL', 'FAIL']
    assert all(t['error'].startswith('StabilityError') for t in trials)
    assert result.best is None and not os.path.exists(tmp_path / 'out' / 'best_params.yaml')
