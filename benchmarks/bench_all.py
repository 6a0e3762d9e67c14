#!/usr/bin/env python3
"""The benchmark of issue 7 (benchmarks/run.sh): one JSON line per figure on stdout.

Every figure is measured in this run, next to its reference:
  machine                 cpus, load average at the start, python, rclpy executor, and
                          python_loop_s: a pure-Python CPU speed reference
  pingpong_hz             bare rclpy cross-process ping-pong (bench_pingpong.py:
                          SingleThreadedExecutor.spin on both sides, ServoCommand
                          messages), measured before, between and after the --rounds graph
                          runs below (median)
  lockstep_steps_hz       the lock-step graph with the recorder at 1 kHz control
                          (scripts/run_experiment.sh, arc, ff_ccc; bench_lockstep.py),
                          every node its own process
  lockstep_vs_pingpong    per round: the graph run's rate / the mean of the ping-pongs
                          right before and after it; the median over the rounds (goal >= 1.0)
  lockstep_composed_steps_hz, lockstep_composed_vs_pingpong
                          the same with the plant and the controller composed in one
                          process (run_experiment.sh --compose), in the same rounds
  batch_rtf, controller_step_us, plant_step_us
                          bench_hotpath.py (the batch loop on the paper's whole arc;
                          goal batch_rtf >= 20)
  recorder_rss_mb         the recorder node's RSS at the start (after --rss-warmup s) and at
                          the end of a graph run of --rss-sim s simulated (default 600 s =
                          10 minutes), sampled every second (graph, not batch)
  controller_step_us (per strategy), mpcc_solve_us, mpcc_sustainable_hz, mpcc_realtime
                          bench_strategies.py: every registered strategy's compute time per
                          period, and the MPCC in the real-time graph at 1 kHz
  realtime_soak           1 kHz real-time mode for --soak s (default 60): deadline misses
                          (late + missing commands, overruns, stale holds) and the command
                          latency p50 / p99 / max from the plant's summary
  writer_guard_take_us, raw_take_us, writer_guard_cost_us, writer_guard_vs_raw
                          bench_writer_guard.py: a message taken with its writer's GID
                          (the guarded inputs of every node) against rclpy's raw take
  study_cells_per_s, study_overhead, study_monte_carlo_s
                          bench_study.py: the studies on an embedded Dask LocalCluster
                          (cells per second at 1 and 2 workers, a cell against the bare
                          run_batch, a --study-mc-cells Monte Carlo of the quick arc)
Options: --quick (short versions of everything, for a smoke run), --skip NAME,...
Everything runs on the loopback profile in a ROS domain of its own.
"""

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import yaml

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_common  # noqa: E402
import bench_lockstep  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def _pingpong(duration):
    out = subprocess.run([sys.executable, os.path.join(HERE, 'bench_pingpong.py'),
                          '--duration', str(duration), '--domain',
                          os.environ['ROS_DOMAIN_ID']], capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _python_loop_s():
    """CPU speed reference: best of 3 of `sum(range(10**7))` in s. Wall-clock figures of
    two runs compare only at similar values (a VM whose host steals its CPU shows it)."""
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        sum(range(10 ** 7))
        best = min(best, time.perf_counter() - start)
    return round(best, 3)


def _arc_params(folder, sim_seconds, name, plant=None):
    """A parameter file: the paper's arc (R 200 mm, 20 s per turn) for sim_seconds - 0.5 s
    of reference (+ the plant's 0.5 s settle time); `plant`: servo_plant parameters."""
    duration = sim_seconds - 0.5
    path = os.path.join(folder, name)
    params = {'trajectory_planner': {'ros__parameters': {
        'arc.sweep': 2.0 * math.pi * duration / 20.0, 'duration': float(duration)}}}
    if plant:
        params['servo_plant'] = {'ros__parameters': dict(plant)}
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump(params, stream)
    return path


DEPLOYMENTS = {
    # figure prefix: (run_experiment.sh --compose, what runs in which process)
    'lockstep': (False, 'every node its own process (run_experiment.sh)'),
    'lockstep_composed': (True, 'servo_plant and contour_controller composed in one '
                          'process, the recorder and the others apart (--compose)'),
}


def lockstep(work, seconds, pingpong_seconds, rounds):
    """`rounds` rounds, each a graph run of every deployment between two ping-pongs
    (p0 g1 c1 p1 c2 g2 p2 ..., the order alternating): the machine's speed drifts over
    minutes (a VM's stolen time), so every graph run is compared with the ping-pongs right
    around it and the figures are the medians over the rounds."""
    import statistics
    params = _arc_params(work, seconds, 'lockstep.yaml')
    pingpongs = [_pingpong(pingpong_seconds)]
    runs = {name: [] for name in DEPLOYMENTS}
    ratios = {name: [] for name in DEPLOYMENTS}
    for index in range(rounds):
        order = list(DEPLOYMENTS) if index % 2 == 0 else list(reversed(DEPLOYMENTS))
        for name in order:
            runs[name].append(bench_lockstep.run_graph(
                'arc', 'ff_ccc', None, os.path.join(work, '%s%d' % (name, index)),
                params=params, compose=DEPLOYMENTS[name][0]))
        pingpongs.append(_pingpong(pingpong_seconds))
        reference = 0.5 * (pingpongs[-2]['value'] + pingpongs[-1]['value'])
        for name in DEPLOYMENTS:
            ratios[name].append(runs[name][-1]['steps_hz'] / reference)
    values = [p['value'] for p in pingpongs]
    bench_common.emit('pingpong_hz', round(statistics.median(values), 1), 'round_trips/s',
                      runs=values, executor='SingleThreadedExecutor.spin',
                      message='ompr_msgs/ServoCommand', processes=2,
                      rtt_ms_p50=statistics.median(p['rtt_ms_p50'] for p in pingpongs),
                      load_average=bench_common.load_average())
    for name, (_, deployment) in DEPLOYMENTS.items():
        median_run = sorted(runs[name], key=lambda r: r['steps_hz'])[len(runs[name]) // 2]
        bench_common.emit('%s_steps_hz' % name, round(median_run['steps_hz'], 1), 'steps/s',
                          runs=[round(r['steps_hz'], 1) for r in runs[name]], path='arc',
                          strategy='ff_ccc', control_rate_hz=1000, recorder=True,
                          deployment=deployment,
                          steps=median_run['steps'], wall_s=median_run['wall_s'],
                          sim_s_per_wall_s=round(median_run['rtf'], 3),
                          recorded_every_step=all(r['recorded_all'] for r in runs[name]),
                          recorder_lost=[r['recorder_lost'] for r in runs[name]],
                          recorder_lost_topics=[r['recorder_lost_topics'] for r in runs[name]
                                                if r['recorder_lost']],
                          recorded_joint_states=median_run['counts'].get('/joint_states'),
                          executor=os.environ.get('OMPR_EXECUTOR', 'events'),
                          load_average=bench_common.load_average())
        bench_common.emit('%s_vs_pingpong' % name, round(statistics.median(ratios[name]), 3),
                          'ratio', goal=1.0, rounds=[round(x, 3) for x in ratios[name]],
                          definition='per round: %s_steps_hz / mean of the ping-pongs '
                          'before and after that round; value: the median over the rounds'
                          % name)


def hotpath(repeat):
    out = subprocess.run([sys.executable, os.path.join(HERE, 'bench_hotpath.py'), '--repeat',
                          str(repeat)], capture_output=True, text=True, timeout=1800,
                         check=True)
    for line in out.stdout.splitlines():
        try:
            figure = json.loads(line)
        except ValueError:
            continue
        if figure.get('figure') in ('batch_rtf', 'controller_step_us', 'plant_step_us',
                                    'closed_loop_step_us'):
            figure['source'] = 'bench_hotpath.py'
            print(json.dumps(figure), flush=True)


def _pass_through(script, options, timeout):
    """Run benchmarks/`script` with `options` and print its JSON lines, each with its
    source."""
    out = subprocess.run([sys.executable, os.path.join(HERE, script)] + options,
                         capture_output=True, text=True, timeout=timeout, check=True)
    for line in out.stdout.splitlines():
        try:
            figure = json.loads(line)
        except ValueError:
            continue
        figure['source'] = script
        print(json.dumps(figure), flush=True)


def writer_guard(quick):
    _pass_through('bench_writer_guard.py', ['--rounds', '1' if quick else '5'], 900)


def study(cells, mc_cells, repeat):
    _pass_through('bench_study.py', ['--cells', str(cells), '--mc-cells', str(mc_cells),
                                     '--repeat', str(repeat)], 3600)


def strategies(quick):
    """bench_strategies.py's figures (every strategy's controller_step_us, the MPCC in
    real-time mode), passed through."""
    _pass_through('bench_strategies.py',
                  ['--steps', '1000', '--realtime-s', '5'] if quick else [], 1800)


def _find_node(root_pid, node):
    import psutil
    try:
        children = psutil.Process(root_pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return None
    for child in children:
        try:
            cmd = child.cmdline()
        except psutil.NoSuchProcess:
            continue
        if cmd and 'python' in os.path.basename(cmd[0]) and \
                any(part.endswith('/' + node) for part in cmd):
            return child
    return None


def recorder_rss(work, sim_seconds, warmup):
    """A graph run of sim_seconds simulated, the recorder's RSS sampled every second."""
    params = _arc_params(work, sim_seconds, 'rss.yaml')
    out = os.path.join(work, 'rss')
    command = [str(bench_common.REPO / 'scripts' / 'run_experiment.sh'), '--path', 'arc',
               '--strategy', 'ff_ccc', '--out', out, '--params', params, '--quiet']
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    samples = []
    recorder = None
    started = None
    while process.poll() is None:
        if recorder is None:
            recorder = _find_node(process.pid, 'recorder')
            started = time.monotonic()
        else:
            try:
                samples.append((time.monotonic() - started, recorder.memory_info().rss))
            except Exception:
                pass
        time.sleep(1.0)
    stdout, stderr = process.communicate()
    if process.returncode != 0:
        raise RuntimeError('rss run failed: %s %s' % (stdout[-1000:], stderr[-1000:]))
    log = open(os.path.join(out, 'logs', 'servo_plant.log'), encoding='utf-8').read()
    match = bench_lockstep.SUMMARY.search(log)
    start = [rss for t, rss in samples if t >= warmup] or [samples[-1][1]]
    mb = 2.0 ** 20
    meta = yaml.safe_load(open(os.path.join(out, 'metadata.yaml'), encoding='utf-8'))
    info = meta['rosbag2_bagfile_information']
    bench_common.emit('recorder_rss_mb', {'start': round(start[0] / mb, 1),
                                          'end': round(samples[-1][1] / mb, 1)}, 'MB',
                      max=round(max(r for _, r in samples) / mb, 1),
                      growth=round((samples[-1][1] - start[0]) / mb, 1),
                      start_after_s=warmup, samples=len(samples), mode='graph (lockstep)',
                      sim_s=float(match.group(2)) if match else None,
                      wall_s=float(match.group(3)) if match else None,
                      bag_messages=info['message_count'],
                      profile=[[round(t), round(r / mb, 1)]
                               for t, r in samples[::max(1, len(samples) // 10)]],
                      load_average=bench_common.load_average())


SOAK = re.compile(r'late (\d+), missing (\d+), stale (\d+), held (\d+), overruns (\d+); '
                  r'command latency mean ([\d.]+) ms, p50 ([\d.]+) ms, p99 ([\d.]+) ms, '
                  r'max ([\d.]+) ms')


def realtime_soak(work, seconds):
    # The soak counts the deadline misses of the whole run: the plant must neither stop on
    # their share nor on a hold (its defaults stop a real-time run on either).
    params = _arc_params(work, seconds, 'soak.yaml', plant={'deadline_miss_limit': 1.0,
                                                             'stale_command_limit': 60.0})
    out = os.path.join(work, 'soak')
    r = bench_lockstep.run_graph('arc', 'ff_ccc', None, out, params=params, mode='realtime')
    match = SOAK.search(r['log'])
    if not match:
        raise RuntimeError('no real-time summary in the plant log: %s' % r['log'][-1500:])
    late, missing, stale, held, overruns = (int(match.group(i)) for i in range(1, 6))
    mean, p50, p99, peak = (float(match.group(i)) for i in range(6, 10))
    bench_common.emit('realtime_soak', {'deadline_misses': late + missing + overruns,
                                        'latency_ms_p50': p50, 'latency_ms_p99': p99,
                                        'latency_ms_max': peak}, '', control_rate_hz=1000,
                      steps=r['steps'], wall_s=r['wall_s'], late=late, missing=missing,
                      stale=stale, held=held, overruns=overruns, latency_ms_mean=mean,
                      recorder=True, definition='deadline miss = a step whose newest valid '
                      'command is older than the step (late) or absent (missing), or a '
                      'plant step that took longer than the period (overrun); latency = '
                      'state k published -> command k received, for the last <=100k steps',
                      load_average=bench_common.load_average())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--skip', default='', help='comma separated: lockstep, hotpath, '
                        'strategies, guard, rss, soak, study')
    parser.add_argument('--lockstep-s', type=float, default=10.5)
    parser.add_argument('--pingpong-s', type=float, default=5.0)
    parser.add_argument('--rounds', type=int, default=5, help='rounds of the lock-step '
                        'figures: a graph run of each deployment between two ping-pongs')
    parser.add_argument('--rss-sim', type=float, default=600.0)
    parser.add_argument('--rss-warmup', type=float, default=10.0)
    parser.add_argument('--soak', type=float, default=60.0)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--study-cells', type=int, default=16)
    parser.add_argument('--study-mc-cells', type=int, default=1000)
    args = parser.parse_args(argv)
    if args.quick:
        args.lockstep_s, args.pingpong_s, args.rss_sim, args.soak, args.repeat = \
            5.5, 3.0, 30.0, 10.0, 1
        args.rounds = 1
        args.rss_warmup = 3.0
        args.study_cells, args.study_mc_cells = 8, 100
    skip = set(filter(None, args.skip.split(',')))
    domain = bench_common.loopback_environment()
    import platform
    bench_common.emit('machine', platform.machine(), '', cpus=os.cpu_count(),
                      python_loop_s=_python_loop_s(),
                      python=platform.python_version(),
                      executor=os.environ.get('OMPR_EXECUTOR', 'events'),
                      ros_domain_id=domain, load_average=bench_common.load_average(),
                      quick=args.quick)
    work = tempfile.mkdtemp(prefix='ompr_bench_')
    try:
        if 'lockstep' not in skip:
            lockstep(work, args.lockstep_s, args.pingpong_s, args.rounds)
        if 'hotpath' not in skip:
            hotpath(args.repeat)
        if 'strategies' not in skip:
            strategies(args.quick)
        if 'guard' not in skip:
            writer_guard(args.quick)
        if 'soak' not in skip:
            realtime_soak(work, args.soak)
        if 'rss' not in skip:
            recorder_rss(work, args.rss_sim, args.rss_warmup)
        if 'study' not in skip:
            study(args.study_cells, args.study_mc_cells, args.repeat)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    bench_common.emit('done', True, '', load_average=bench_common.load_average())
    return 0


if __name__ == '__main__':
    sys.exit(main())
