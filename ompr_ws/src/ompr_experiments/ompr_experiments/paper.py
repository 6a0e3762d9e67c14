"""The paper's experiment matrix (config/paper_experiments.yaml): the run plan of
scripts/run_paper_experiments.sh and the results table beside the paper's figures.

    python -m ompr_experiments.paper plan --config FILE --params-dir DIR [--quick]

prints one line per run, "<path> <strategy> <params file>", after writing each path's
ROS parameter file (the planner's overrides of the matrix) into DIR.
"""

import argparse
import os
import pathlib
import sys

import yaml

from ompr_kinematics.core.package_files import package_config_file

from .core.paper_results import PaperConfigError, load_paper_config  # noqa: F401


def default_config_file():
    """config/paper_experiments.yaml of the installed package, else of the source tree."""
    return str(package_config_file('ompr_experiments', 'paper_experiments.yaml',
                                   pathlib.Path(__file__).resolve().parents[1]))


def plan_strategies(spec, config):
    """The strategies of a run plan: None (the matrix's own), 'all' (every registered
    strategy but the learning one, which needs passes) or 'a,b,c' (each must be
    registered; ValueError naming the unknown one)."""
    from ompr_contour_ctrl.core.strategies import strategy_names
    if spec is None:
        return list(config['strategies'])
    known = strategy_names()
    if spec == 'all':
        return [s for s in known if s != 'ff_ccc_ilc']
    names = [s for s in spec.split(',') if s]
    for name in names:
        if name not in known:
            raise ValueError('--strategies: unknown strategy %r (known: %s)'
                             % (name, ', '.join(known)))
    return names


def write_plan(config, params_dir, quick=False, strategies=None):
    """Write one parameter file per path; return [(path, strategy, params file)] for the
    matrix's strategies or `strategies` (a list)."""
    strategies = list(config['strategies']) if strategies is None else strategies
    os.makedirs(params_dir, exist_ok=True)
    runs = []
    for path, spec in config['paths'].items():
        planner = dict(spec.get('planner', {}))
        if quick:
            planner.update(spec.get('quick', {}))
        params_file = os.path.abspath(os.path.join(params_dir, '%s%s.yaml'
                                                   % (path, '_quick' if quick else '')))
        with open(params_file, 'w', encoding='utf-8') as stream:
            yaml.safe_dump({'trajectory_planner': {'ros__parameters': planner}}, stream,
                           sort_keys=False)
        runs.extend((path, strategy, params_file) for strategy in strategies)
    return runs


def main(argv=None):
    parser = argparse.ArgumentParser(prog='ompr_experiments.paper')
    commands = parser.add_subparsers(dest='command', required=True)
    plan = commands.add_parser('plan', help='write the run plan of the experiment matrix')
    plan.add_argument('--config', default=None)
    plan.add_argument('--params-dir', required=True)
    plan.add_argument('--quick', action='store_true')
    plan.add_argument('--strategies', help="'all' or a comma-separated list (default: the "
                      "matrix's)")
    args = parser.parse_args(argv)
    try:
        config = load_paper_config(args.config or default_config_file())
        strategies = plan_strategies(args.strategies, config)
    except (PaperConfigError, ValueError) as error:
        print('paper: error: %s' % error, file=sys.stderr)
        return 2
    for path, strategy, params_file in write_plan(config, args.params_dir, args.quick,
                                                  strategies):
        print(path, strategy, params_file)
    return 0


if __name__ == '__main__':
    sys.exit(main())
