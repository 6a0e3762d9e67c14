"""study: sweeps, Monte Carlo and gain tuning from one spec file, on a Dask cluster.

    ros2 run ompr_experiments study run SPEC --out DIR [--workers N]
                                       [--scheduler tcp://HOST:8786] [--retry-failed]
    ros2 run ompr_experiments study report DIR [--out REPORT_DIR]
    ros2 run ompr_experiments study table DIR --rows KEYS --columns KEYS --value FIGURES
                                         [--scale X] [--digits N] [--join TEXT]
                                         [--where KEY=VALUE ...]
    ros2 run ompr_experiments study tune SPEC --out DIR [--trials N] [--workers N]
                                        [--scheduler ADDRESS] [--no-validate]
    ros2 run ompr_experiments study list

SPEC is a study file or the name of a shipped one (`study list`; quick_example for a first
try). Without --scheduler the cells run on an embedded Dask LocalCluster on this machine
(one worker process per core, 127.0.0.1 only). Rows stream into DIR/results.csv as cells
finish; running the same study on DIR again runs only what is missing (--retry-failed:
the failed cells too). Exit status: 0 every cell ok, 1 some cell failed (its row has the
error) or the study was interrupted (Ctrl-C keeps the finished rows), 2 a bad spec,
folder or option (nothing run). docs/studies.md has the spec format.
"""

import argparse
import os
import sys


def build_parser():
    parser = argparse.ArgumentParser(prog='study', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='run (or resume) a study')
    run.add_argument('spec', help='study file or shipped spec name')
    run.add_argument('--out', required=True, help='results folder (created or resumed)')
    _cluster_options(run)
    run.add_argument('--retry-failed', action='store_true',
                     help='run the cells that failed before again')
    report = sub.add_parser('report', help='tables, plots and a summary of a study folder')
    report.add_argument('dir', help='a folder written by study run')
    report.add_argument('--out', help='where the report goes (default DIR/report)')
    pivot = sub.add_parser('table', help='one figure per cell as a markdown table (the '
                           'tables of docs/robustness.md, docs/ilc.md, docs/assumptions.md)')
    pivot.add_argument('dir', help='a folder written by study run')
    pivot.add_argument('--rows', required=True, help='comma separated columns: one line '
                       'per value (e.g. case)')
    pivot.add_argument('--columns', required=True, help='comma separated columns: one '
                       'table column per value (e.g. path,strategy)')
    pivot.add_argument('--value', required=True, help='comma separated figures of a cell, '
                       'joined by " -> " (e.g. pass1.max_contour_error_mm,'
                       'pass4.max_contour_error_mm)')
    pivot.add_argument('--scale', type=float, default=1.0,
                       help='factor on the figures (1000: mm -> um)')
    pivot.add_argument('--digits', type=int, default=3, help='decimals (default 3)')
    pivot.add_argument('--join', default=' -> ', help='text between the figures of an '
                       'entry (default " -> ")')
    pivot.add_argument('--where', action='append', default=[], metavar='KEY=VALUE',
                       help='only the cells with this value, or one of V1|V2 '
                       '(repeatable)')
    tune = sub.add_parser('tune', help='tune gains with Optuna (TPE) on the cluster')
    tune.add_argument('spec', help='study file with a tune section')
    tune.add_argument('--out', required=True, help='results folder (created or resumed)')
    tune.add_argument('--trials', type=int, help='number of trials (default: the spec\'s)')
    tune.add_argument('--no-validate', action='store_true',
                      help='skip the validation runs of the spec\'s tune.validate')
    _cluster_options(tune)
    sub.add_parser('list', help='the shipped study specs')
    return parser


def _cluster_options(parser):
    parser.add_argument('--workers', type=int,
                        help='worker processes of the embedded cluster (default: cores)')
    parser.add_argument('--scheduler', help='address of a running Dask scheduler, e.g. '
                        'tcp://127.0.0.1:8786 (default: an embedded LocalCluster)')


def main(argv=None):
    from ompr_experiments.cli.bag_tool import strip_ros_args
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(strip_ros_args(argv))
    try:
        return COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print('study: interrupted', file=sys.stderr)
        return 130


def _run(args):
    from ompr_experiments.study.engine import run_study
    from ompr_experiments.study.spec import SpecError, load_spec
    from ompr_experiments.study.store import StoreError
    if args.workers is not None and args.workers < 1:
        print('study: error: --workers: must be >= 1, got %d' % args.workers, file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec)
        result = run_study(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                           retry_failed=args.retry_failed)
    except (SpecError, StoreError) as error:
        print('study: error: %s' % error, file=sys.stderr)
        return 2
    print('study %s: %d cells run (%d failed), %d already done; results in %s' % (
        spec.name, result.ran, result.failed, result.skipped,
        os.path.join(result.out, 'results.csv')))
    if result.interrupted:
        print('study: interrupted: the finished rows are kept; run the same command again '
              'to go on', file=sys.stderr)
        return 130
    return 1 if result.failed else 0


def _report(args):
    from ompr_experiments.study.report import ReportError, write_report
    try:
        summary = write_report(args.dir, args.out)
    except ReportError as error:
        print('study: error: %s' % error, file=sys.stderr)
        return 2
    print('study report: %s' % summary)
    return 0


def _table(args):
    from ompr_experiments.study.report import ReportError, table
    where = {}
    for item in args.where:
        key, sep, value = item.partition('=')
        if not sep:
            print('study: error: --where %s: give KEY=VALUE' % item, file=sys.stderr)
            return 2
        where[key] = value
    split = [[k.strip() for k in text.split(',') if k.strip()]
             for text in (args.rows, args.columns, args.value)]
    try:
        print(table(args.dir, *split, scale=args.scale, digits=args.digits, where=where,
                    join=args.join), end='')
    except ReportError as error:
        print('study: error: %s' % error, file=sys.stderr)
        return 2
    return 0


def _tune(args):
    from ompr_experiments.study.spec import SpecError, load_spec
    from ompr_experiments.study.store import StoreError
    from ompr_experiments.study.tune import TuneError, tune
    try:
        spec = load_spec(args.spec)
        if spec.tune is None:
            raise SpecError(spec.source, 'tune', 'study tune needs a tune section '
                            '(docs/studies.md)')
        if args.trials is not None and args.trials < 1:
            print('study: error: --trials: must be >= 1', file=sys.stderr)
            return 2
        result = tune(spec, args.out, trials=args.trials, workers=args.workers,
                      scheduler=args.scheduler, validate=not args.no_validate)
    except (SpecError, StoreError, TuneError) as error:
        print('study: error: %s' % error, file=sys.stderr)
        return 2
    print(result.summary())
    if result.interrupted:
        return 130
    return 0 if result.best is not None else 1


def _list(args):
    from ompr_experiments.study.spec import studies_dir
    import yaml
    folder = studies_dir()
    for path in sorted(folder.glob('*.yaml')):
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream) or {}
        text = ' '.join(str(data.get('description', '')).split())
        print('%-22s %s' % (path.stem, text[:100]))
    return 0


COMMANDS = {'run': _run, 'report': _report, 'table': _table, 'tune': _tune, 'list': _list}


if __name__ == '__main__':
    sys.exit(main())
