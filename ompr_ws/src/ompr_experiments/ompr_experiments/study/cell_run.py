"""One study cell, run where a Dask worker runs it: the batch loop or the node graph, then
the metrics and analyses the spec keeps, as one flat row.

`run_cell(task)` never raises for a cell that goes wrong (unreachable path, gains refused
by the controller's stability check, a node that exits non-zero, a NaN): the row then has
status 'failed' and the error, and the other cells go on. Graph cells run
scripts/run_experiment.sh in a ROS domain of the worker's own (ompr_experiments.ros_domain:
an exclusive lock file per domain id, shared with the test sessions and benchmarks, so
that none of them on one machine share a domain) on the loopback Fast DDS profile.
"""

import math
import os
import pathlib
import re
import shutil
import socket
import subprocess
import tempfile
import time

from .materialise import materialise

_worker = {}                     # per worker process: workdir, domain id, run cache


def workdir():
    """This process's scratch folder for the cells' files (removed at exit)."""
    if 'workdir' not in _worker:
        import atexit
        path = tempfile.mkdtemp(prefix='ompr_study_worker_')
        atexit.register(shutil.rmtree, path, True)
        _worker['workdir'] = path
    return _worker['workdir']


def worker_cache():
    """This process's core.run_cache.RunCache: the robot, gains, preset and matrix files,
    the plans and their inverse solutions loaded once for all the cells it runs."""
    if 'cache' not in _worker:
        from ompr_experiments.core.run_cache import RunCache
        _worker['cache'] = RunCache()
    return _worker['cache']


def worker_domain():
    """A ROS domain id this process holds (taken once, kept until the process exits;
    ompr_experiments.ros_domain, the lock files of the test sessions and benchmarks)."""
    if 'domain' not in _worker:
        from ompr_experiments.ros_domain import allocate_domain_id
        _worker['domain'] = allocate_domain_id(stride=13)
    return _worker['domain']


def repo_root():
    """The project's source tree (scripts/run_experiment.sh): $OMPR_REPO (scripts/env.sh
    sets it), else the tree this module lives in."""
    root = os.environ.get('OMPR_REPO')
    if root and os.path.isfile(os.path.join(root, 'scripts', 'run_experiment.sh')):
        return root
    here = pathlib.Path(__file__).resolve()
    for parent in here.parents:
        if (parent / 'scripts' / 'run_experiment.sh').is_file():
            return str(parent)
    raise RuntimeError('graph mode needs the project\'s scripts/run_experiment.sh: set '
                       'OMPR_REPO (source scripts/env.sh) on every worker')


def run_cell(task):
    """Run one cell. task: {'key', 'index', 'parameters', 'base', 'mode', 'analysis',
    'bag_dir' (None: no bag kept), 'compose'}. Returns the row: key, cell, status
    ('ok' | 'failed'), error, wall_time_s, worker, the run_metrics figures, per pass
    'pass<N>.<figure>', the analyses ('margin.*', 'ilc.*')."""
    started = time.monotonic()
    row = {'key': task['key'], 'cell': task['index'], 'status': 'ok', 'error': '',
           'worker': '%s:%d' % (socket.gethostname(), os.getpid())}
    try:
        row.update(_run(task))
    except Exception as error:          # the row says what went wrong; the study goes on
        row['status'] = 'failed'
        row['error'] = scratch_names(('%s: %s' % (type(error).__name__, error)).strip())[:2000]
    row['wall_time_s'] = round(time.monotonic() - started, 4)
    return row


_SCRATCH = re.compile(r'/\S*ompr_study_worker_\w+/(gains|robot|params)_\w+\.yaml')
_SCRATCH_TEXT = {'gains': "the cell's gains file (the base with its gains.* values)",
                 'robot': "the cell's robot file (the base with its robot.* values)",
                 'params': "the cell's parameters"}


def scratch_names(text):
    """An error text with the worker's scratch files named by what they hold."""
    return _SCRATCH.sub(lambda m: _SCRATCH_TEXT[m.group(1)], text)


def _run(task):
    out_dir = task.get('bag_dir') or os.path.join(workdir(), 'bag_%s' % task['key'])
    run, parameters, params_file, _, _ = materialise(task['parameters'], task['base'],
                                                      workdir(), out_dir, worker_cache())
    if task['mode'] == 'graph':
        data = _graph_run(run, params_file, out_dir, task.get('compose', False),
                          keep=bool(task.get('bag_dir')))
    else:
        data = _batch_run(run, parameters, out_dir if task.get('bag_dir') else None)
    from ompr_experiments.core.metrics import run_metrics
    metrics = run_metrics(data, task.get('bag_dir'), worker_cache())
    row = flat_metrics(metrics)
    if task.get('analysis'):
        row.update(analyses(task['analysis'], parameters, data, run))
    return row


def _batch_run(run, parameters, bag_dir):
    from ompr_experiments.core.batch import run_batch_parameters
    delay = run.get('command_delay', 0)
    if bag_dir is None:
        return run_batch_parameters(parameters, command_delay=delay, cache=worker_cache())
    data, extras = run_batch_parameters(parameters, full=True, command_delay=delay,
                                        cache=worker_cache())
    if bag_dir is not None:
        import yaml
        from ompr_experiments.core.batch_bag import write_bag
        from ompr_experiments.nodes.recorder import versions_yaml
        os.makedirs(bag_dir, exist_ok=True)
        write_bag(data, extras, bag_dir, parameters_yaml=yaml.safe_dump(
            {node: {'ros__parameters': v} for node, v in parameters.items()},
            sort_keys=False), versions_yaml=versions_yaml())
    return data


def _graph_run(run, params_file, bag_dir, compose, keep):
    """scripts/run_experiment.sh in this worker's ROS domain; RunData of its bag."""
    script = os.path.join(repo_root(), 'scripts', 'run_experiment.sh')
    command = [script, '--path', run['path'], '--strategy', run['strategy'], '--out', bag_dir,
               '--rate', repr(float(run['rate'])), '--seed', str(int(run['seed'])),
               '--params', params_file, '--quiet']
    if run.get('duration') is not None:
        command += ['--duration', repr(float(run['duration']))]
    if run.get('passes') is not None:
        command += ['--passes', str(int(run['passes']))]
    if compose:
        command.append('--compose')
    env = dict(os.environ, ROS_DOMAIN_ID=str(worker_domain()))
    shutil.rmtree(bag_dir, ignore_errors=True)
    proc = subprocess.run(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True)
    try:
        if proc.returncode != 0:
            raise RuntimeError('run_experiment.sh exited %d: %s' % (
                proc.returncode, ' | '.join(proc.stdout.strip().splitlines()[-6:])))
        from ompr_experiments.bag_reader import read_run
        return read_run(bag_dir)
    finally:
        if not keep:
            shutil.rmtree(bag_dir, ignore_errors=True)


def flat_metrics(metrics):
    """run_metrics' entry as flat columns: its figures, pass_count and
    'pass<N>.<figure>' for every pass of a multi-pass run."""
    row = {}
    for key, value in metrics.items():
        if key in ('path', 'strategy', 'bag'):
            continue
        if key == 'passes':
            for entry in value:
                for name, v in entry.items():
                    if name not in ('pass', 'start_s', 'end_s'):
                        row['pass%d.%s' % (entry['pass'], name)] = v
        elif isinstance(value, (int, float)):
            row[key] = value
    if metrics.get('bag'):
        row['bag'] = metrics['bag']
    for key, value in row.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise FloatingPointError('%s is %r: the run diverged' % (key, value))
    return row


def analyses(names, parameters, data, run):
    """The spec's analyses of the cell's gains along its reference: 'margins' (the
    linearised cross-coupled loop with the cell's command delay, stability.analyse_strategy
    at 5 samples: the worst gain margin, phase margin, spectral radius) and
    'ilc_convergence' (ilc.check_convergence: max sigma(Q (I - L G)))."""
    controller = parameters['contour_controller']
    model = worker_cache().robot(controller['robot_file'])
    config = worker_cache().controller_config(controller['gains_file'])
    strategy = controller['strategy']
    period = 1.0 / float(controller['control_rate'])
    delay = int(run.get('command_delay', 0))
    out = {}
    if 'margins' in names:
        out.update(margins(model, config, strategy, data.joints, period, delay))
    if 'ilc_convergence' in names and config.strategy(strategy).learning is not None:
        from ompr_contour_ctrl.core import ilc
        report = ilc.check_convergence(model, config, strategy, data.joints, period,
                                       delay=delay, raise_error=False)
        out['ilc.convergence'] = float(report.worst)
        out['ilc.bound'] = float(report.bound)
    return out


def margins(model, config, strategy, joints, period, delay=0, samples=5):
    """{'margin.stable', 'margin.spectral_radius', 'margin.gain_margin',
    'margin.phase_margin_deg'} of the linearised cross-coupled loop (stability.py: the
    gain margin is the smallest factor on the compensation gains that makes the sampled
    loop unstable, the phase margin that of its characteristic loci)."""
    from ompr_contour_ctrl.core.stability import analyse_strategy
    a = analyse_strategy(model, config, strategy, joints, period, samples=samples,
                         lyapunov_check=False, delay=delay)
    worst = a.worst
    out = {'margin.stable': bool(a.stable),
           'margin.spectral_radius': float(worst['spectral_radius']['value'])}
    if 'gain_margin_upper' in worst:
        out['margin.gain_margin'] = float(worst['gain_margin_upper']['value'])
    if 'loci_phase_margin' in worst:
        out['margin.phase_margin_deg'] = float(worst['loci_phase_margin']['value'])
    return out
