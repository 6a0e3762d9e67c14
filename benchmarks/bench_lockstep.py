#!/usr/bin/env python3
"""The lock-step node graph's exchange rate, with the recorder, at 1 kHz control.

Runs scripts/run_experiment.sh (every node its own `ros2 run` process, the recorder
recording every topic) on a path for `--duration` s of reference and reads the plant's
summary line: lockstep_steps_hz = plant steps / wall s from state 0 to the final state
(the start-up of the processes is not counted). Checks that the bag holds every step
(/joint_states and /ompr/servo_command message counts >= steps: the recorder kept up).

    benchmarks/bench_lockstep.py [--path arc] [--strategy ff_ccc] [--duration 10]
                                 [--executor events|single] [--compose] [--keep DIR]

Prints one JSON line (figure lockstep_steps_hz). Loopback profile, a domain of its own.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

import yaml

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_common  # noqa: E402

SUMMARY = re.compile(r'run complete: (\d+) steps \(([\d.]+) s sim\) in ([\d.]+) s wall')


def run_graph(path, strategy, duration, out_dir, params=None, executor=None, rate=1000,
              mode='lockstep', timeout=1800, extra_env=None, compose=False):
    """One run_experiment.sh run (--compose: plant and controller in one process); returns
    a dict of its figures (raises on failure)."""
    env = dict(os.environ)
    if executor:
        env['OMPR_EXECUTOR'] = executor
    env.update(extra_env or {})
    command = [str(bench_common.REPO / 'scripts' / 'run_experiment.sh'), '--path', path,
               '--strategy', strategy, '--out', out_dir, '--rate', str(rate), '--mode', mode,
               '--quiet']
    if duration is not None:
        command += ['--duration', str(duration)]
    if params:
        command += ['--params', params]
    if compose:
        command.append('--compose')
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env)
    if result.returncode != 0:
        raise RuntimeError('run_experiment.sh failed (%d): %s%s' % (
            result.returncode, result.stdout[-2000:], result.stderr[-2000:]))
    log = open(os.path.join(out_dir, 'logs', 'plant_and_controller.log' if compose else
                            'servo_plant.log'), encoding='utf-8').read()
    match = SUMMARY.search(log)
    if not match:
        raise RuntimeError('no summary in the plant log: %s' % log[-2000:])
    steps, sim, wall = int(match.group(1)), float(match.group(2)), float(match.group(3))
    meta = yaml.safe_load(open(os.path.join(out_dir, 'metadata.yaml'), encoding='utf-8'))
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['rosbag2_bagfile_information']['topics_with_message_count']}
    recorder_log = os.path.join(out_dir, 'logs', 'recorder.log')
    lost = re.search(r'the bag lacks (\d+) message\(s\) the middleware lost \(([^)]*)\)',
                     open(recorder_log, encoding='utf-8').read()) \
        if os.path.exists(recorder_log) else None
    return {'steps': steps, 'sim_s': sim, 'wall_s': wall, 'steps_hz': steps / wall,
            'recorder_lost': int(lost.group(1)) if lost else 0,
            'recorder_lost_topics': lost.group(2) if lost else '',
            'rtf': sim / wall, 'log': log, 'counts': counts,
            'recorded_all': counts.get('/joint_states', 0) >= steps + 1 and
            counts.get('/ompr/servo_command', 0) >= steps}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--path', default='arc')
    parser.add_argument('--strategy', default='ff_ccc')
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--executor', choices=('events', 'single'))
    parser.add_argument('--compose', action='store_true',
                        help='plant and controller composed in one process')
    parser.add_argument('--keep', help='keep the bag in this directory')
    parser.add_argument('--domain', type=int)
    args = parser.parse_args(argv)
    bench_common.loopback_environment(args.domain)
    work = tempfile.mkdtemp(prefix='bench_lockstep_')
    try:
        out = os.path.join(work, 'run')
        r = run_graph(args.path, args.strategy, args.duration, out, executor=args.executor,
                      compose=args.compose)
        bench_common.emit('lockstep_composed_steps_hz' if args.compose else
                          'lockstep_steps_hz', round(r['steps_hz'], 1), 'steps/s',
                          path=args.path, strategy=args.strategy, control_rate_hz=1000,
                          recorder=True, steps=r['steps'], wall_s=r['wall_s'],
                          sim_s_per_wall_s=round(r['rtf'], 3),
                          recorded_every_step=r['recorded_all'],
                          recorder_lost=r['recorder_lost'],
                          executor=args.executor or os.environ.get('OMPR_EXECUTOR', 'events'),
                          load_average=bench_common.load_average())
        if args.keep:
            shutil.copytree(out, args.keep)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
