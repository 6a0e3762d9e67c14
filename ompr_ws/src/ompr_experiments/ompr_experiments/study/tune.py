"""`study tune SPEC --out DIR`: gain tuning with Optuna's TPE sampler on the Dask cluster.

The client asks Optuna for a trial (ask/tell), expands the spec's cells with the trial's
values (tune.parameters), runs them on the cluster like `study run` (the same cell keys,
rows in DIR/cells.jsonl, so a resumed tuning reuses finished cells) and tells Optuna the
trial's value: the worst (largest) objective figure over its cells, e.g. the max contour
error over a set of paths and a Monte Carlo set of plant mismatches. Each cell also
computes the linearised loop's margins (analysis margins); the constraint is the worst
gain margin >= tune.min_gain_margin (Trial.set_constraint, which TPE models: an
infeasible trial keeps its value but is never the best). A cell the controller's own
start-up check refuses (stability.check_gains: StabilityError) makes its trial FAIL
(infeasible), and the tuning goes on. Trial 0 is the base gains (the defaults) when they
lie in the ranges.

DIR gets: optuna.db (the Optuna study, SQLite: resumable), trials.csv (one row per trial:
state, value, worst gain margin, feasible, parameters, error), history.png (the
optimisation history), best_gains.yaml / best_params.yaml (a `--params` file for
run_experiment.sh, batch and study specs) and summary.md; with tune.validate,
DIR/validation/ (a study of the default and tuned gains on other cells, e.g. through the
node graph) and its table in summary.md.
"""

import copy
import math
import os
import sys

import yaml

from .cells import check_cells, expand, project_version
from .engine import Progress, _client, lost_row, run_study, task_of
from .materialise import base_files, set_dotted
from .spec import Axis, StudySpec
from .store import ResultStore, write_csv


class TuneError(ValueError):
    pass


class TuneResult:
    def __init__(self, out, best, best_value, default_value, counted, interrupted,
                 validation=None):
        self.out, self.best, self.best_value = out, best, best_value
        self.default_value, self.counted, self.interrupted = default_value, counted, interrupted
        self.validation = validation

    def summary(self):
        if self.best is None:
            return 'study tune: no feasible trial in %d; trials in %s' % (
                self.counted, os.path.join(self.out, 'trials.csv'))
        text = 'study tune: best of %d trials %.6g (defaults %s): %s; --params %s' % (
            self.counted, self.best_value,
            '%.6g' % self.default_value if self.default_value is not None else 'not run',
            ', '.join('%s=%.6g' % (k, v) if isinstance(v, float) else '%s=%s' % (k, v)
                      for k, v in self.best.items()),
            os.path.join(self.out, 'best_params.yaml'))
        if self.interrupted:
            text += ' (interrupted: run the same command again to go on)'
        return text


def _get_dotted(data, key):
    node = data
    for part in key.split('.'):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def defaults(spec):
    """{address: the base value} of the tuned gains.* / robot.* addresses (None if a value
    is not found in the base files)."""
    robot, gains = base_files(spec.base, spec.fixed.get('robot_file'))
    files = {}
    out = {}
    for address in spec.tune['parameters']:
        head, _, key = address.partition('.')
        if head not in ('gains', 'robot'):
            out[address] = None
            continue
        if head not in files:
            with open(gains if head == 'gains' else robot, encoding='utf-8') as stream:
                files[head] = yaml.safe_load(stream)
        out[address] = _get_dotted(files[head], key)
    return out


def _in_range(value, distribution):
    name, args = distribution
    if value is None:
        return False
    if name == 'choice':
        return value in args
    return isinstance(value, (int, float)) and args[0] <= value <= args[1]


def suggest(trial, address, distribution):
    name, args = distribution
    if name == 'choice':
        return trial.suggest_categorical(address, args)
    return trial.suggest_float(address, args[0], args[1], log=name == 'log_uniform')


class _Trials:
    """The trials in flight: their cells' futures and rows."""

    def __init__(self, spec, store, dask, ac, objective, min_margin):
        self.spec, self.store, self.dask, self.ac = spec, store, dask, ac
        self.objective, self.min_margin = objective, min_margin
        self.running = {}           # trial number -> {'trial', 'params', 'keys', 'rows'}
        self.by_future = {}         # future key -> (trial number, task)

    def start(self, study):
        from .cell_run import run_cell
        trial = study.ask()
        params = {a: suggest(trial, a, d) for a, d in self.spec.tune['parameters'].items()}
        cells = expand(self.spec, extra=params)
        for cell in cells:                     # the table says which trial and values
            cell.values = dict(trial=trial.number, **params, **cell.values)
        self.store.cells.extend(cells)
        entry = {'trial': trial, 'params': params, 'keys': {c.key for c in cells}, 'rows': {}}
        self.running[trial.number] = entry
        done = self.store.done()
        for cell in cells:
            if cell.key in done:
                entry['rows'][cell.key] = self.store.rows[cell.key]
                continue
            task = task_of(self.spec, cell, self.store.out)
            future = self.dask.submit(run_cell, task, pure=False,
                                      key='ompr-tune-%d-%s-%d' % (trial.number, cell.key,
                                                                  os.getpid()))
            self.by_future[future.key] = (trial.number, task)
            self.ac.add(future)
        return trial.number

    def finished(self, number):
        entry = self.running[number]
        return len(entry['rows']) == len(entry['keys'])

    def record(self, future):
        number, task = self.by_future.pop(future.key)
        try:
            row = future.result()
        except Exception as error:
            row = lost_row(task, error)
        self.store.add(row)
        self.running[number]['rows'][row['key']] = row
        return number, row

    def tell(self, study, number):
        """Tell Optuna the trial's outcome; returns (value or None, feasible)."""
        import optuna
        entry = self.running.pop(number)
        trial, rows = entry['trial'], list(entry['rows'].values())
        failed = [r for r in rows if r.get('status') != 'ok']
        trial.set_user_attr('cells', len(rows))
        trial.set_user_attr('counted', True)
        if failed:
            error = failed[0].get('error', '')
            trial.set_user_attr('error', error[:500])
            trial.set_user_attr('feasible', False)
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            return None, False
        value = max(float(r[self.objective]) for r in rows)
        margin = min(float(r.get('margin.gain_margin', math.inf)) for r in rows)
        feasible = margin >= self.min_margin
        trial.set_user_attr('min_gain_margin', margin if math.isfinite(margin) else 'inf')
        trial.set_user_attr('feasible', feasible)
        # TPE's constraint (feasible when <= 0): the missing gain margin
        trial.set_constraint('gain_margin', self.min_margin - margin
                             if math.isfinite(margin) else -1.0)
        study.tell(trial, value)
        return value, feasible


def tune(spec, out, *, trials=None, workers=None, scheduler=None, client=None,
         validate=True, progress_stream=None):
    """Run (or resume) the tuning of `spec` (with a tune section) into `out`."""
    import optuna
    t = spec.tune
    spec = copy.copy(spec)
    spec.analysis = tuple(sorted(set(spec.analysis) | {'margins'}))
    total = int(trials or t['trials'])
    check_cells(spec, expand(spec, extra=_probe(t)))
    if t['validate']:                          # its cells too, before anything runs
        probe = validation_spec(spec, _probe(t))
        check_cells(probe, expand(probe))
    store = ResultStore(out, spec, [], project_version())
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = 'sqlite:///%s' % os.path.join(store.out, 'optuna.db')
    # a resumed tuning seeds its sampler past the trials it has (not the same draws again)
    before = len(optuna.load_study(study_name=spec.name, storage=storage).trials) \
        if spec.name in optuna.study.get_all_study_names(storage) else 0
    sampler = optuna.samplers.TPESampler(seed=t['seed'] + before, constant_liar=True)
    study = optuna.create_study(study_name=spec.name, direction='minimize', sampler=sampler,
                                storage=storage, load_if_exists=True)
    _fail_interrupted(study)
    base = defaults(spec)
    if not study.trials and all(_in_range(base[a], d) for a, d in t['parameters'].items()):
        study.enqueue_trial(base, user_attrs={'defaults': True})
    counted = sum(1 for tr in study.trials if tr.user_attrs.get('counted'))
    progress = Progress(max(total - counted, 0), counted, progress_stream, label='tune')
    interrupted = False
    try:
        if counted < total:
            with _client(client, workers, scheduler) as dask:
                interrupted = _loop(study, spec, store, dask, total - counted, progress,
                                    t['parallel'] or max(1, len(dask.scheduler_info()
                                                                ['workers'])))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        progress.close()
        store.close()
    result = _outputs(study, spec, store.out, interrupted)
    if validate and t['validate'] and result.best is not None and not interrupted:
        result.validation = _validate(spec, store.out, result.best, client, workers,
                                      scheduler, progress_stream)
        _write_summary(study, spec, store.out, result)
    return result


def _probe(t):
    """A trial point for the checks before anything runs: each range's low end."""
    return {a: args[0] for a, (name, args) in t['parameters'].items()}


def _fail_interrupted(study):
    """Trials left RUNNING by an interrupted tuning: FAIL, not counted (asked again)."""
    import optuna
    for trial in study.trials:
        if trial.state == optuna.trial.TrialState.RUNNING:
            study.tell(trial.number, state=optuna.trial.TrialState.FAIL)


def _loop(study, spec, store, dask, budget, progress, parallel):
    """Keep `parallel` trials in flight until `budget` trials are told; True if
    interrupted."""
    from distributed import as_completed
    ac = as_completed()
    trials = _Trials(spec, store, dask, ac, spec.tune['objective'],
                     spec.tune['min_gain_margin'])
    asked = told = 0
    try:
        while asked < min(parallel, budget):
            number = trials.start(study)
            asked += 1
            if trials.finished(number):              # every cell was done before
                trials.tell(study, number)
                told += 1
                progress.update(True)
        while told < budget:
            if not trials.running:
                number = trials.start(study)
                asked += 1
                continue
            future = next(ac)
            number, _ = trials.record(future)
            if trials.finished(number):
                _, feasible = trials.tell(study, number)
                told += 1
                progress.update(feasible)
                while asked < budget and len(trials.running) < parallel:
                    number = trials.start(study)
                    asked += 1
                    if trials.finished(number):
                        trials.tell(study, number)
                        told += 1
                        progress.update(True)
    except KeyboardInterrupt:
        dask.cancel(list(ac.futures), force=True)
        _fail_interrupted(study)
        return True
    return False


def best_trial(study):
    """The feasible trial of least value (None if there is none)."""
    import optuna
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE and
            t.user_attrs.get('feasible')]
    return min(done, key=lambda t: t.value) if done else None


def _outputs(study, spec, out, interrupted):
    import optuna
    rows = []
    for t in study.trials:
        if not t.user_attrs.get('counted'):
            continue
        row = {'trial': t.number, 'state': t.state.name, 'value': t.value,
               'min_gain_margin': t.user_attrs.get('min_gain_margin'),
               'feasible': t.user_attrs.get('feasible'),
               'defaults': bool(t.user_attrs.get('defaults')),
               'cells': t.user_attrs.get('cells')}
        row.update(t.params)
        row['error'] = t.user_attrs.get('error', '')
        rows.append(row)
    write_csv(os.path.join(out, 'trials.csv'), rows)
    history_plot(rows, spec, os.path.join(out, 'history.png'))
    best = best_trial(study)
    default = [t for t in study.trials if t.user_attrs.get('defaults') and
               t.state == optuna.trial.TrialState.COMPLETE]
    result = TuneResult(out, dict(best.params) if best else None,
                        best.value if best else None,
                        default[0].value if default else None, len(rows), interrupted)
    if best is not None:
        write_best(spec, best.params, out)
    _write_summary(study, spec, out, result)
    return result


def write_best(spec, params, out):
    """best_gains.yaml (and best_robot.yaml) with the tuned values over the base files,
    and best_params.yaml: the spec's base parameters, the tuned node parameters and the
    files, for --params."""
    robot, gains = base_files(spec.base, spec.fixed.get('robot_file'))
    user = copy.deepcopy(spec.base)
    for head, base_file, node_key in (('gains', gains, 'gains_file'),
                                      ('robot', robot, 'robot_file')):
        overrides = {a.partition('.')[2]: v for a, v in params.items()
                     if a.partition('.')[0] == head}
        if not overrides:
            continue
        with open(base_file, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
        for key, value in sorted(overrides.items()):
            set_dotted(data, key, value)
        path = os.path.join(out, 'best_%s.yaml' % head)
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write('# %s tuned by `study tune %s` (base: %s)\n'
                         % (head, spec.name, base_file))
            yaml.safe_dump(data, stream, sort_keys=False)
        nodes = ['contour_controller'] if head == 'gains' else [
            'servo_plant', 'contour_controller', 'serial_inverse_solver']
        for node in nodes:
            user.setdefault(node, {})[node_key] = path
    for address, value in params.items():
        head, _, name = address.partition('.')
        if head not in ('gains', 'robot'):
            user.setdefault(head, {})[name] = value
    with open(os.path.join(out, 'best_params.yaml'), 'w', encoding='utf-8') as stream:
        stream.write('# The gains tuned by `study tune %s`: run_experiment.sh / batch '
                     '--params FILE\n' % spec.name)
        yaml.safe_dump({('/**' if n == '**' else n): {'ros__parameters': v}
                        for n, v in user.items()}, stream, sort_keys=False)


def history_plot(rows, spec, path):
    """The optimisation history: each trial's value (infeasible ones hollow, failed ones
    as crosses at the top), the best feasible value so far."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.0, 3.8), constrained_layout=True)
    done = [r for r in rows if r['state'] == 'COMPLETE']
    ok = [r for r in done if r['feasible']]
    bad = [r for r in done if not r['feasible']]
    if ok:
        ax.plot([r['trial'] for r in ok], [r['value'] for r in ok], 'o', color='#2ca02c',
                ms=4, label='feasible')
        best, xs, ys = math.inf, [], []
        for r in sorted(ok, key=lambda r: r['trial']):
            best = min(best, r['value'])
            xs.append(r['trial'])
            ys.append(best)
        ax.step(xs, ys, where='post', color='k', lw=1.2, label='best so far')
    if bad:
        ax.plot([r['trial'] for r in bad], [r['value'] for r in bad], 'o', mfc='none',
                color='#d62728', ms=4, label='gain margin < %g' % spec.tune['min_gain_margin'])
    failed = [r for r in rows if r['state'] == 'FAIL']
    if failed and (ok or bad):
        top = max(r['value'] for r in ok + bad)
        ax.plot([r['trial'] for r in failed], [top] * len(failed), 'x', color='#7f7f7f',
                label='refused by the stability check')
    for r in rows:
        if r.get('defaults') and r['state'] == 'COMPLETE':
            ax.axhline(r['value'], color='#1f77b4', ls='--', lw=1, label='defaults')
    ax.set_yscale('log')
    ax.set_xlabel('trial')
    ax.set_ylabel('worst %s' % spec.tune['objective'])
    ax.set_title('study tune %s: TPE, %d trials' % (spec.name, len(rows)))
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def validation_spec(spec, best):
    """The study of tune.validate: its cells with the default and with the `best` values
    (a cases axis `gains`: default, tuned)."""
    v = spec.tune['validate']
    gains_axis = Axis(kind='cases', where='tune.validate', name='gains',
                      values={'default': {}, 'tuned': dict(best)})
    return StudySpec(name=spec.name + '-validation', source=spec.source,
                     text=spec.text, description='validation of %s' % spec.name,
                     mode=v['mode'], base=spec.base, base_file=spec.base_file,
                     fixed=dict(v['fixed']), axes=[gains_axis] + list(v['axes']),
                     metrics=spec.metrics, analysis=('margins',), graph=spec.graph)


def _validate(spec, out, best, client, workers, scheduler, progress_stream):
    """The default and the tuned values on the validation cells (its own study in
    DIR/validation); returns its StudyResult."""
    v = spec.tune['validate']
    check = validation_spec(spec, best)
    print('tune: validating the default and the tuned values (%s mode)' % v['mode'],
          file=progress_stream or sys.stderr)
    return run_study(check, os.path.join(out, 'validation'), client=client, workers=workers,
                     scheduler=scheduler, progress_stream=progress_stream)


def _write_summary(study, spec, out, result):
    t = spec.tune
    lines = ['# study tune %s' % spec.name, '',
             'Objective: the worst `%s` over the %d cells of each trial; constraint: worst '
             'gain margin >= %g (a trial whose gains the controller\'s stability check '
             'refuses fails). TPE (Optuna), seed %d.' % (
                 t['objective'], len(expand(spec, extra=_probe(t))), t['min_gain_margin'],
                 t['seed']), '']
    if result.best is None:
        lines.append('No feasible trial.')
    else:
        lines += ['| | value | ' + ' | '.join(result.best) + ' |',
                  '|---|---|' + '---|' * len(result.best)]
        base = defaults(spec)
        lines.append('| defaults | %s | %s |' % (
            '%.6g' % result.default_value if result.default_value is not None else '-',
            ' | '.join('%s' % base.get(a) for a in result.best)))
        lines.append('| tuned | %.6g | %s |' % (result.best_value, ' | '.join(
            '%.6g' % v if isinstance(v, float) else str(v) for v in result.best.values())))
        lines += ['', 'Best gains: `best_params.yaml` (--params), trials: `trials.csv`, '
                  'history: `history.png`.', '', '![history](history.png)', '']
    if result.validation is not None:
        lines += validation_table(result.validation.out, t['objective'])
    with open(os.path.join(out, 'summary.md'), 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(lines) + '\n')


def validation_table(folder, objective):
    """Markdown lines: per validation cell (the values of the validation axes) the
    default and the tuned figure and their ratio."""
    import json
    from .store import read_csv
    rows = read_csv(os.path.join(folder, 'results.csv'))
    with open(os.path.join(folder, 'study.json'), encoding='utf-8') as stream:
        axes = json.load(stream)['axes'][1:]           # the first: the gains cases
    columns = [c for a in axes for c in a['columns']]
    pairs = {}
    for r in rows:
        key = tuple((c, r.get(c)) for c in columns if r.get(c) is not None)
        pairs.setdefault(key, {})[r.get('gains')] = r
    lines = ['## Validation (`%s`)' % folder, '',
             '| cell | default %s | tuned | tuned / default |' % objective,
             '|---|---|---|---|']
    for key, pair in pairs.items():
        d, t = pair.get('default', {}), pair.get('tuned', {})
        dv, tv = d.get(objective), t.get(objective)
        both = isinstance(dv, float) and isinstance(tv, float) and dv > 0
        lines.append('| %s | %s | %s | %s |' % (
            ', '.join('%s=%s' % kv for kv in key) or '-',
            '%.6g' % dv if isinstance(dv, float) else d.get('error') or '-',
            '%.6g' % tv if isinstance(tv, float) else t.get('error') or '-',
            '%.3f' % (tv / dv) if both else '-'))
    return lines + ['']


__all__ = ['tune', 'TuneError', 'TuneResult', 'validation_spec', 'best_trial']
