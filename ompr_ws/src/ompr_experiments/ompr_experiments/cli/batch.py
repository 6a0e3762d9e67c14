"""batch: one experiment run in batch mode (the graph's cores in one loop, no ROS graph).

    ros2 run ompr_experiments batch --path arc --strategy ff_ccc --out DIR
        [--duration S] [--rate HZ] [--seed N] [--params FILE] [--passes N] [--no-bag]
        [--profile NAME]

The options and parameter files are those of scripts/run_experiment.sh and are checked by
the same code (ompr_experiments.cli.prepare_run): a problem is reported naming the
option, file, key and reason, with exit status 2, before anything is simulated. Each node's
parameters are merged as `ros2 run ... --params-file run.yaml --params-file FILE` would
merge them (FILE's /** section, then the run's values, then FILE's node section), so
batch and graph see the same numbers, and core.batch gives the same tool trajectory as
the lock-step graph (tests/e2e/test_determinism.py).

Writes DIR as the graph does (a rosbag2 MCAP bag: metadata.yaml, DIR_0.mcap, mode 'batch'
in /ompr/run_description; core.batch_bag) and DIR/results.json (the bag_tool compare
document of this one run: core.metrics.run_metrics beside the paper's figures), and prints
the one-line report of `bag_tool report --brief`. Exit 1 when the run fails (e.g. a path
the robot cannot reach: the solver's error names sample, time, position and limit).
docs/batch.md has the Python API.
"""

import argparse
import json
import os
import sys
import time

import yaml


def node_parameters(run, user):
    """{node: merged parameters}: the user's /** section, the run's values, the user's
    node section (the precedence of the graph's two --params-file arguments)."""
    out = {}
    for node, values in run.items():
        merged = dict(user.get('**', {}))
        merged.update(values)
        merged.update(user.get(node, {}))
        out[node] = merged
    return out


def batch_parameters(path, strategy, out, *, duration=None, passes=None, rate=1000.0,
                     seed=0, params=None, profile=None):
    """The per-node parameters of a batch run given run_experiment.sh's options, checked
    by prepare_run exactly as for the graph (RunConfigError naming the problem)."""
    from ompr_experiments.cli.prepare_run import load_parameter_file, prepare
    options = argparse.Namespace(path=path, strategy=strategy, out=out, duration=duration,
                                 passes=passes, rate=rate, mode='lockstep', seed=seed,
                                 params=params, profile=profile)
    run, _, _ = prepare(options)
    user = load_parameter_file(params) if params else {}
    run.pop('recorder', None)
    return node_parameters(run, user)


def build_parser():
    parser = argparse.ArgumentParser(
        prog='batch', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
               '  ros2 run ompr_experiments batch --path arc --strategy ff_ccc --out /tmp/arc\n'
               '  ros2 run ompr_experiments batch --path line --strategy pid --out /tmp/l \\\n'
               '      --seed 3 --params my_gains_and_plant.yaml --no-bag\n'
               '  ros2 run ompr_experiments bag_tool report /tmp/arc   # as for a graph bag')
    parser.add_argument('--path', required=True, help='path preset, type or csv:FILE')
    parser.add_argument('--strategy', required=True, help='pid, ccc, ff_ccc, ...')
    parser.add_argument('--out', required=True, help='bag directory to create')
    parser.add_argument('--duration', type=float, help='s of reference (the preset\'s if unset)')
    parser.add_argument('--passes', type=int, help='passes of the same path (default 1)')
    parser.add_argument('--rate', type=float, default=1000.0, help='control rate, Hz')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--params', help='ROS 2 parameter file, as for run_experiment.sh')
    parser.add_argument('--profile', help='plant profile: ideal (default), prototype or a '
                                          '.yaml file, as for run_experiment.sh')
    parser.add_argument('--no-bag', action='store_true',
                        help='only results.json (no bag: for quick sweeps)')
    parser.add_argument('--quiet', action='store_true')
    return parser


def main(argv=None):
    from ompr_experiments.cli.bag_tool import strip_ros_args
    from ompr_experiments.cli.prepare_run import RunConfigError
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(strip_ros_args(argv))
    try:
        parameters = batch_parameters(args.path, args.strategy, args.out,
                                      duration=args.duration, passes=args.passes,
                                      rate=args.rate, seed=args.seed, params=args.params,
                                      profile=args.profile)
    except RunConfigError as error:
        print('batch: error: %s' % error, file=sys.stderr)
        return 2
    bag_dir = os.path.abspath(args.out)

    from ompr_kinematics.core.robot import ReachabilityError
    from ompr_experiments.core import batch, metrics, paper_results
    from ompr_experiments.paper import default_config_file
    started = time.monotonic()
    try:
        data, extras = batch.run_batch_parameters(parameters, full=True)
    except ReachabilityError as error:
        print('batch: error: the serial inverse solution rejected the path %s (nothing '
              'simulated): %s' % (args.path, error), file=sys.stderr)
        return 1
    except ValueError as error:
        print('batch: error: %s' % error, file=sys.stderr)
        return 1
    simulated = time.monotonic() - started
    os.makedirs(bag_dir, exist_ok=True)
    bag = None
    if not args.no_bag:
        from ompr_experiments.core.batch_bag import write_bag
        from ompr_experiments.nodes.recorder import versions_yaml
        write_bag(data, extras, bag_dir, parameters_yaml=yaml.safe_dump(
            {node: {'ros__parameters': values} for node, values in parameters.items()},
            sort_keys=False), versions_yaml=versions_yaml())
        bag = bag_dir
    entry = metrics.run_metrics(data, bag)
    entry['mode'] = 'batch'
    entry['wall_time_s'] = round(extras['wall_time_s'], 3)
    entry['sim_s_per_wall_s'] = round(data.run['sim_time_s'] / max(extras['wall_time_s'],
                                                                    1e-9), 2)
    try:
        paper = paper_results.load_paper_config(default_config_file())['paper']
    except paper_results.PaperConfigError:
        paper = {}
    document = paper_results.results([entry], paper)
    with open(os.path.join(bag_dir, 'results.json'), 'w', encoding='utf-8') as stream:
        json.dump(document, stream, indent=2)
    if not args.quiet:
        print('batch: %s / %s: %d steps (%.3f s sim) in %.2f s (%.1f sim s per wall s), '
              'bag and results.json in %s' % (
                  args.path, args.strategy, data.time.size - 1, data.run['sim_time_s'],
                  simulated, entry['sim_s_per_wall_s'], bag_dir))
    from ompr_experiments.cli.bag_analysis import brief_line
    print('%s %s: %s' % (entry['path'], entry['strategy'], brief_line(entry)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
