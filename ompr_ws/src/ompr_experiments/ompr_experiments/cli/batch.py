"""batch: one experiment run in batch mode (the graph's cores in one loop, no ROS graph).

    ros2 run ompr_experiments batch --path arc --strategy ff_ccc --out DIR
        [--duration S] [--passes N] [--time-scaling smooth|constant] [--rate HZ] [--seed N]
        [--robot FILE] [--params FILE] [--profile NAME] [--force] [--no-bag] [--quiet]

The options and parameter files are those of scripts/run_experiment.sh and are checked by
the same code (ompr_experiments.cli.prepare_run.prepare): a problem (an option, a
parameter file's key, a CSV waypoint file, a duration that is not a whole number of
sample periods, a rate outside 10..20000 Hz, an --out that cannot be written) is reported
naming the option, file, key, value and rule, with exit status 2, before anything is
simulated and without writing to DIR. The timing is run_experiment.sh's: line, arc and
spiral start and stop smoothly as in the paper's matrix (the README's table) unless
--time-scaling constant. Each node's parameters are merged as `ros2 run ... --params-file
run.yaml --params-file FILE` would merge them (FILE's /** section, then the run's values,
then FILE's node section), so batch and graph see the same numbers, and core.batch gives
the same tool trajectory as the lock-step graph (tests/e2e/test_determinism.py).

Writes DIR as the graph does (a rosbag2 MCAP bag: metadata.yaml, DIR_0.mcap, mode 'batch'
in /ompr/run_description; core.batch_bag) and DIR/results.json (the bag_tool compare
document of this one run: core.metrics.run_metrics beside the paper's figures), and prints
the one-line report of `bag_tool report --brief` last. Progress goes to stderr: redrawn on
a terminal, a line every 10 % on a pipe or in CI. Ctrl-C (SIGINT) or SIGTERM stops the
run: nothing is kept (the bag is written only once the simulation is complete; a bag
being written is removed, and so is DIR when this run created it), exit 130 or 143. Exit
1 when the run fails (e.g. a path the robot cannot reach: the solver's error names
sample, time, position and limit). docs/batch.md has the Python API.
"""

import argparse
import json
import os
import shutil
import signal
import sys
import time

import yaml


def prepare_batch(path, strategy, out, cache=None, **options):
    """(per-node parameters, prepare_run.prepare's result) of a batch run given
    run_experiment.sh's options (prepare_run.run_options names), checked by prepare_run
    exactly as for the graph (RunConfigError naming the problem); mode is lockstep.
    cache: a core.run_cache.RunCache for prepare's loading."""
    from ompr_experiments.cli.prepare_run import node_parameters, prepare, run_options
    prepared = prepare(run_options(path, strategy, out, mode='lockstep', **options), cache)
    user = prepared['user']
    # (the per-node parameter type and range check of the merged values goes here)
    run = dict(prepared['run'])
    run.pop('recorder', None)
    return node_parameters(run, user), prepared


def batch_parameters(path, strategy, out, *, duration=None, passes=None, rate=1000.0,
                     seed=0, params=None, robot=None, time_scaling=None, profile=None,
                     cache=None):
    """The per-node parameters of a batch run given run_experiment.sh's options, checked
    by prepare_run exactly as for the graph (RunConfigError naming the problem)."""
    parameters, _ = prepare_batch(path, strategy, out, cache, duration=duration, passes=passes,
                                  rate=rate, seed=seed, params=params, robot=robot,
                                  time_scaling=time_scaling, profile=profile)
    return parameters


def build_parser():
    parser = argparse.ArgumentParser(
        prog='batch', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
               '  ros2 run ompr_experiments batch --path arc --strategy ff_ccc --out /tmp/arc\n'
               '  ros2 run ompr_experiments batch --path line --strategy pid --out /tmp/l \\\n'
               '      --seed 3 --params my_gains_and_plant.yaml --no-bag\n'
               '  ros2 run ompr_experiments bag_tool report /tmp/arc   # as for a graph bag')
    parser.add_argument('--path', required=True, help='path preset, type or csv:FILE')
    parser.add_argument('--strategy', required=True, help='pid, ccc, ff_ccc, ff_ccc_ilc')
    parser.add_argument('--out', required=True,
                        help='bag directory to create (new or empty; see --force)')
    parser.add_argument('--duration', type=float,
                        help="s of one pass, a whole multiple of the path's sample period "
                             "(20 ms for line and arc, 40 ms for spiral; default: the "
                             "preset's)")
    parser.add_argument('--passes', type=int, help='passes of the same path (default 1)')
    parser.add_argument('--time-scaling', dest='time_scaling', choices=('smooth', 'constant'),
                        help='default: line, arc and spiral start and stop smoothly as in the '
                             "paper's matrix and the README's table (ramp 1 s, at most half "
                             'the duration), the other paths as their preset (constant '
                             "speed); constant: eq. 57's constant speed (a velocity step at "
                             'the start)')
    parser.add_argument('--rate', type=float, default=1000.0,
                        help='control rate, Hz (10..20000, 1e9 / rate whole; default 1000)')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--robot', help='robot description YAML for every node')
    parser.add_argument('--params', help='ROS 2 parameter file, as for run_experiment.sh')
    parser.add_argument('--profile', help='plant profile: ideal (default), prototype or a '
                                          '.yaml file, as for run_experiment.sh')
    parser.add_argument('--force', action='store_true',
                        help="reuse --out when it holds a previous run's output (its bag, "
                             'logs/ and results.json are removed first)')
    parser.add_argument('--no-bag', action='store_true',
                        help='only results.json (no bag: for quick sweeps)')
    parser.add_argument('--quiet', action='store_true', help='only the report line')
    return parser


# Memory the loop holds per plant step (its state and output rows, RunData, the bag's
# extras): measured 1.5 kB (arc, ff_ccc, 4 passes: 80500 steps, 117 MB above 2500 steps).
BYTES_PER_STEP = 1600


def _steps(prepared, parameters, rate):
    """Plant steps of the run (the servo_plant node's rule, core.batch.run_steps)."""
    from ompr_experiments.core.batch import run_steps
    from ompr_kinematics.core.samples import control_period_ns
    settle = float(parameters['servo_plant'].get('settle_time', 0.5))
    return run_steps(prepared['plan'].samples.duration, settle, control_period_ns(rate) * 1e-9)


def _available_memory():
    """Bytes of MemAvailable (/proc/meminfo), None where unknown."""
    try:
        with open('/proc/meminfo', encoding='ascii') as stream:
            for line in stream:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _check_memory(steps, args):
    """RunConfigError when the run's arrays would not fit in the available memory."""
    from ompr_experiments.cli.prepare_run import RunConfigError
    available = _available_memory()
    need = steps * BYTES_PER_STEP
    if available is not None and need > available:
        raise RunConfigError(
            '%d plant steps (--duration, --passes, --rate %g Hz and the settle time) need '
            'about %.1f GB in the batch mode, more than the %.1f GB available: shorten the '
            'run, or run it through the graph (scripts/run_experiment.sh streams to the bag)'
            % (steps, args.rate, need / 1e9, available / 1e9))


class _Progress:
    """Progress of the loop: redrawn on a terminal, a line per 10 % on a pipe or in CI."""

    def __init__(self, steps, quiet, stream=None):
        self.steps, self.quiet, self.stream = steps, quiet, stream or sys.stderr
        self.tty = self.stream.isatty()
        self.started = time.monotonic()
        self.fraction = 0.0

    def __call__(self, fraction):
        self.fraction = fraction
        if self.quiet:
            return
        text = 'batch: %3.0f %% (%d/%d steps, %.1f s)' % (
            100.0 * fraction, round(fraction * self.steps), self.steps,
            time.monotonic() - self.started)
        self.stream.write('\r' + text if self.tty else text + '\n')
        self.stream.flush()

    def end(self):
        if self.tty and not self.quiet and self.fraction:
            self.stream.write('\n')
            self.stream.flush()


class _Terminated(Exception):
    """SIGTERM, turned into an exception so that the run stops as on Ctrl-C."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def _clear(bag_dir, created):
    """Remove what this run wrote: the directories it created, else the contents of the
    (empty at the start) output directory."""
    from ompr_experiments.cli.run_output import remove_created
    if created:
        remove_created(created)
        return
    for entry in os.listdir(bag_dir):
        path = os.path.join(bag_dir, entry)
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path, ignore_errors=True)
        else:
            os.remove(path)


def main(argv=None):
    from ompr_experiments.cli.bag_tool import strip_ros_args
    from ompr_experiments.cli.prepare_run import RunConfigError
    from ompr_experiments.cli.run_output import OutputError, create_output
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(strip_ros_args(argv))
    from ompr_experiments.core.markers import options_from_parameters
    try:
        parameters, prepared = prepare_batch(
            args.path, args.strategy, args.out, duration=args.duration, passes=args.passes,
            rate=args.rate, seed=args.seed, params=args.params, robot=args.robot,
            time_scaling=args.time_scaling, force=args.force, profile=args.profile)
        steps = _steps(prepared, parameters, args.rate)
        _check_memory(steps, args)
        if prepared['removals'] and not args.quiet:
            print('batch: --force: removing the previous run in %s: %s'
                  % (prepared['out'], ', '.join(prepared['removals'])), file=sys.stderr)
        markers = options_from_parameters(parameters.get('marker_publisher', {}))
        created = create_output(prepared['out'], prepared['removals'], logs=False)
    except (RunConfigError, OutputError, ValueError) as error:
        print('batch: error: %s' % error, file=sys.stderr)
        return 2
    bag_dir = prepared['out']
    if not args.quiet:
        print('batch: %s / %s -> %s; timing: %s' % (args.path, args.strategy, bag_dir,
                                                    prepared['timing']), flush=True)
    signal.signal(signal.SIGTERM, _on_sigterm)
    stage = 'simulating'
    progress = None
    try:
        progress = _Progress(steps, args.quiet)
        result = _simulate(args, parameters, progress)
        if isinstance(result, int):
            _clear(bag_dir, created)
            return result
        stage = 'writing the bag'
        _write(args, bag_dir, parameters, *result, markers=markers)
    except (KeyboardInterrupt, _Terminated) as stop:
        if progress is not None:
            progress.end()
        _clear(bag_dir, created)
        signame = 'SIGTERM' if isinstance(stop, _Terminated) else 'SIGINT'
        print('batch: %s while %s%s: stopped; nothing is kept (%s %s)' % (
            signame, stage, ' (%.0f %% done)' % (100 * progress.fraction)
            if progress is not None and stage == 'simulating' else '', bag_dir,
            'removed' if created else 'left empty'), file=sys.stderr)
        return 143 if isinstance(stop, _Terminated) else 130
    return 0


def _simulate(args, parameters, progress):
    """(RunData, extras, simulated wall s), or an exit status when the run failed."""
    from ompr_kinematics.core.robot import ReachabilityError
    from ompr_experiments.core import batch
    started = time.monotonic()
    try:
        data, extras = batch.run_batch_parameters(parameters, full=True, progress=progress)
    except ReachabilityError as error:
        print('batch: error: the serial inverse solution rejected the path %s (nothing '
              'simulated): %s' % (args.path, error), file=sys.stderr)
        return 1
    except ValueError as error:
        print('batch: error: %s' % error, file=sys.stderr)
        return 1
    finally:
        progress.end()
    return data, extras, time.monotonic() - started


def _write(args, bag_dir, parameters, data, extras, simulated, markers=None):
    """The bag (unless --no-bag), results.json and the report lines."""
    from ompr_experiments.core import metrics, paper_results
    from ompr_experiments.paper import default_config_file
    bag = None
    if not args.no_bag:
        from ompr_experiments.core.batch_bag import write_bag
        from ompr_experiments.nodes.recorder import versions_yaml
        write_bag(data, extras, bag_dir, parameters_yaml=yaml.safe_dump(
            {node: {'ros__parameters': values} for node, values in parameters.items()},
            sort_keys=False), versions_yaml=versions_yaml(), markers=markers)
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
              '%s in %s' % (
                  args.path, args.strategy, data.time.size - 1, data.run['sim_time_s'],
                  simulated, entry['sim_s_per_wall_s'],
                  'results.json' if args.no_bag else 'bag and results.json', bag_dir))
    from ompr_experiments.cli.bag_analysis import brief_line
    print('%s %s: %s' % (entry['path'], entry['strategy'], brief_line(entry)))


if __name__ == '__main__':
    sys.exit(main())
