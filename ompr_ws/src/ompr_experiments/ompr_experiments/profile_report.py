"""A plant profile's paper matrix beside the ideal profile's and the paper's figures.

    python -m ompr_experiments.profile_report --profile prototype --bags DIR/bags \\
        [--config FILE] [--quick] [--rate HZ] [--seed N] [--json F] [--markdown F]
    python -m ompr_experiments.profile_report --profile prototype --batch [...]

Reads the profile's runs from the bags of scripts/run_paper_experiments.sh --profile NAME
(`<path>_<strategy>/`), or simulates them in batch mode (`--batch`); the ideal profile's
runs are always simulated in batch mode with the same matrix, seed and rate (the graph
and the batch mode give the same tool trajectory: tests/e2e/test_determinism.py). Prints
core.profile_results.markdown: contour errors (true tool, and the paper's method) and the
velocity errors under each definition, beside the paper's.
"""

import argparse
import json
import os
import sys

from .core import profile_results
from .core.paper_results import PaperConfigError, load_paper_config
from .paper import default_config_file


def matrix_parameters(config, profile=None, quick=False, rate=1000.0, seed=0):
    """[(path, strategy, {node: parameters})] of the matrix with a profile (batch mode)."""
    from .cli.prepare_run import load_profile
    plant = load_profile(profile)[0].get('servo_plant', {}) if profile else {}
    out = []
    for path, spec in config['paths'].items():
        planner = dict(spec.get('planner', {}))
        if quick:
            planner.update(spec.get('quick', {}))
        for strategy in config['strategies']:
            out.append((path, strategy, {
                'trajectory_planner': dict(planner, path=path),
                'servo_plant': dict(plant, control_rate=float(rate), seed=int(seed)),
                'contour_controller': {'strategy': strategy, 'control_rate': float(rate)}}))
    return out


def batch_figures(config, profile=None, quick=False, rate=1000.0, seed=0, progress=None):
    """run_figures of the matrix simulated in batch mode with a profile."""
    from .core.batch import run_batch_parameters
    out = []
    for path, strategy, parameters in matrix_parameters(config, profile, quick, rate, seed):
        out.append(profile_results.run_figures(run_batch_parameters(parameters)))
        if progress:
            progress('%s %s' % (path, strategy))
    return out


def bag_figures(bags, config):
    """run_figures of the matrix's bags <bags>/<path>_<strategy>/."""
    from .bag_reader import read_run
    out = []
    for path in config['paths']:
        for strategy in config['strategies']:
            bag = os.path.join(bags, '%s_%s' % (path, strategy))
            if os.path.isdir(bag):
                out.append(profile_results.run_figures(read_run(bag)))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(prog='ompr_experiments.profile_report',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('--profile', required=True)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--bags', help='the profile run\'s bag folder')
    source.add_argument('--batch', action='store_true', help='simulate the profile too')
    parser.add_argument('--config', default=None)
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json')
    parser.add_argument('--markdown')
    args = parser.parse_args(argv)
    from .cli.prepare_run import RunConfigError, load_profile
    try:
        config = load_paper_config(args.config or default_config_file())
        load_profile(args.profile)
    except (PaperConfigError, RunConfigError) as error:
        print('profile_report: error: %s' % error, file=sys.stderr)
        return 2

    def say(text):
        print('profile_report: %s' % text, file=sys.stderr, flush=True)
    if args.batch:
        runs = batch_figures(config, args.profile, args.quick, args.rate, args.seed,
                             lambda run: say('%s: %s' % (args.profile, run)))
    else:
        runs = bag_figures(args.bags, config)
        if not runs:
            print('profile_report: error: no <path>_<strategy> bag in %s' % args.bags,
                  file=sys.stderr)
            return 1
    ideal = batch_figures(config, None, args.quick, args.rate, args.seed,
                          lambda run: say('ideal (batch): %s' % run))
    text = profile_results.markdown(args.profile, runs, ideal, config['paper'])
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump({'profile': args.profile, 'runs': runs, 'ideal': ideal,
                       'paper': config['paper']}, stream, indent=1)
    if args.markdown:
        with open(args.markdown, 'w', encoding='utf-8') as stream:
            stream.write(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
