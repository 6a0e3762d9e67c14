#!/usr/bin/env python3
"""Benchmark of the recorder node: sustained rate, memory over a long run, CPU.

Starts the installed `recorder` executable as its own process and publishes from this
process the three per-step topics of the lock-step graph (/joint_states,
/ompr/servo_command, /ompr/contour_error: realistic messages) at `--rate` Hz each for
`--duration` seconds, paced on the wall clock. The recorder's RSS (psutil) is sampled
every second; after the run the publisher waits until the recorder acknowledged every
sample, stops the recorder with SIGINT and reads the bag's metadata.yaml.

Prints one JSON object per capture mode: messages published / recorded / lost, the
sustained recording rate, the recorder's RSS at the start (after `--warmup` s) and at the
end of the run, its maximum and growth, the recorder's CPU use, the bag size.
With `--burst S` it also measures how fast the recorder keeps up when the publisher sends
as fast as it can for S seconds.

Usage: benchmarks/bench_recorder.py [--duration 60] [--rate 1000] [--capture thread|executor|both]
       [--chunk-size BYTES] [--warmup 2] [--burst 0] [--keep DIR]
(Source scripts/env.sh first; the run uses the loopback Fast DDS profile and, unless
ROS_DOMAIN_ID is set, a domain of its own.)
"""

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOPICS = ('/joint_states', '/ompr/servo_command', '/ompr/contour_error')


def _environment():
    env = dict(os.environ)
    if env.get('OMPR_ALLOW_NETWORK') != '1':
        profile = os.path.join(REPO, 'config', 'fastdds_loopback.xml')
        env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', profile)
        env.setdefault('FASTDDS_DEFAULT_PROFILES_FILE', profile)
    if 'ROS_DOMAIN_ID' not in os.environ or os.environ['ROS_DOMAIN_ID'] == '77':
        env['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100 if os.getpid() % 100 != 76 else 2)
    os.environ.update(env)
    return env


def _recorder_command(bag_dir, capture, chunk_size):
    executable = os.path.join(REPO, 'ompr_ws', 'install', 'ompr_experiments', 'lib',
                              'ompr_experiments', 'recorder')
    command = [executable] if os.path.exists(executable) else \
        [sys.executable, '-m', 'ompr_experiments.nodes.recorder']
    return command + ['--ros-args', '-p', 'output:=%s' % bag_dir,
                      '-p', 'topics:=[%s]' % ','.join(TOPICS), '-p', 'capture:=%s' % capture,
                      '-p', 'chunk_size:=%d' % chunk_size, '-p', 'snapshot_period:=1.0']


def _messages():
    from ompr_msgs.msg import ContourError, ServoCommand
    from sensor_msgs.msg import JointState
    joint = JointState()
    joint.name = ['ups1', 'ups2', 'ups3', 'head_psi', 'head_phi']
    joint.position = [0.6, 0.61, 0.62, 0.1, 0.2]
    joint.velocity = [0.01] * 5
    joint.effort = [1500.0, 1600.0, 1700.0, 1.0, 2.0]
    command = ServoCommand()
    command.position_reference[:] = [0.6, 0.61, 0.62, 0.1, 0.2]
    command.torque_feedforward[:] = [1500.0, 1600.0, 1700.0, 1.0, 2.0]
    error = ContourError()
    error.estimator = 'osculating_circle'
    error.error_frenet[:] = [1e-6, 2e-6, 3e-6]
    error.curvature_radius = 0.2
    return ((JointState, joint), (ServoCommand, command), (ContourError, error))


def _recorder_ready(publishers, bag_dir):
    from ompr_experiments.core import bag_metadata as bm
    if min(p.get_subscription_count() for p in publishers) < 1:
        return False
    try:
        with open(os.path.join(bag_dir, bm.SNAPSHOT_FILENAME), encoding='utf-8') as stream:
            snapshot = bm.BagMetadata.from_yaml(stream.read())
    except (OSError, bm.MetadataError):
        return False
    return set(TOPICS) <= {t.name for t in snapshot.topics}


def run(capture, duration, rate, chunk_size, warmup, burst=False, keep=None):
    import psutil
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from ompr_experiments.core import bag_metadata as bm

    workdir = tempfile.mkdtemp(prefix='bench_recorder_')
    bag_dir = os.path.join(workdir, 'bench_%s' % capture)
    recorder = subprocess.Popen(_recorder_command(bag_dir, capture, chunk_size),
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_recorder_publisher', context=context)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    messages = _messages()
    publishers = [node.create_publisher(cls, topic, qos)
                  for topic, (cls, _) in zip(TOPICS, messages)]
    result = {'benchmark': 'recorder', 'capture': capture, 'mode': 'burst' if burst else 'paced',
              'topics': len(TOPICS)}
    try:
        process = psutil.Process(recorder.pid)
        # Publish only once both sides matched: our publishers see the recorder's readers,
        # and the recorder saw our publishers (it lists their topics in its metadata
        # snapshot); samples sent before the reader matches the writer are not delivered.
        deadline = time.monotonic() + 60
        while not _recorder_ready(publishers, bag_dir):
            if time.monotonic() > deadline or recorder.poll() is not None:
                raise RuntimeError('recorder did not subscribe: %s' % (
                    recorder.stdout.read() if recorder.poll() is not None else 'timeout'))
            time.sleep(0.01)
        cpu_start = process.cpu_times()
        samples = []
        published = 0
        start = time.monotonic()
        next_sample = start
        tick = 0
        period = 1.0 / rate
        while True:
            now = time.monotonic()
            if now >= next_sample:
                samples.append((now - start, process.memory_info().rss))
                next_sample += 1.0
            if now - start >= duration:
                break
            if not burst:
                target = start + tick * period
                if now < target:
                    if target - now > 0.0005:
                        time.sleep(target - now - 0.0003)
                    continue
            for publisher, (_, message) in zip(publishers, messages):
                publisher.publish(message)
            published += len(publishers)
            tick += 1
        elapsed = time.monotonic() - start
        acked = all(p.wait_for_all_acked(Duration(seconds=60)) for p in publishers)
        samples.append((time.monotonic() - start, process.memory_info().rss))
        cpu_end = process.cpu_times()
        recorder.send_signal(signal.SIGINT)    # SIGTERM: exit 143
        output, _ = recorder.communicate(timeout=120)
        with open(os.path.join(bag_dir, bm.SNAPSHOT_FILENAME), encoding='utf-8') as stream:
            metadata = bm.BagMetadata.from_yaml(stream.read())
        recorded = sum(t.message_count for t in metadata.topics if t.name in TOPICS)
        start_rss = [rss for t, rss in samples if t >= warmup] or [samples[-1][1]]
        cpu = (cpu_end.user + cpu_end.system) - (cpu_start.user + cpu_start.system)
        result.update({
            'rate_hz_per_topic': None if burst else rate,
            'duration_s': round(elapsed, 3),
            'published': published, 'recorded': recorded, 'lost': published - recorded,
            'all_acked': acked,
            'published_per_s': round(published / elapsed, 1),
            'messages_per_s': round(recorded / elapsed, 1),
            'rss_mb_start': round(start_rss[0] / 2 ** 20, 2),
            'rss_mb_end': round(samples[-1][1] / 2 ** 20, 2),
            'rss_mb_max': round(max(rss for _, rss in samples) / 2 ** 20, 2),
            'rss_growth_mb': round((samples[-1][1] - start_rss[0]) / 2 ** 20, 2),
            # RSS at ~10 points of the run: [s, MB]
            'rss_mb_profile': [[round(t, 1), round(rss / 2 ** 20, 2)] for t, rss in
                               samples[::max(1, len(samples) // 10)]] +
            [[round(samples[-1][0], 1), round(samples[-1][1] / 2 ** 20, 2)]],
            'recorder_cpu_percent': round(100.0 * cpu / elapsed, 1),
            'cpu_us_per_message': round(1e6 * cpu / max(recorded, 1), 2),
            'bag_mb': round(metadata.bag_size / 2 ** 20, 2) if metadata.bag_size else round(
                sum(os.path.getsize(os.path.join(bag_dir, f)) for f in os.listdir(bag_dir))
                / 2 ** 20, 2),
            'chunk_size': chunk_size,
            'recorder_exit_code': recorder.returncode,
        })
        if recorder.returncode != 0:
            result['recorder_output'] = output[-2000:]
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()
        node.destroy_node()
        context.try_shutdown()
        if keep:
            os.makedirs(keep, exist_ok=True)
            target = os.path.join(keep, os.path.basename(bag_dir) + ('_burst' if burst else ''))
            if os.path.exists(target):
                shutil.rmtree(target)
            shutil.move(bag_dir, target)
        shutil.rmtree(workdir, ignore_errors=True)
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=60.0, help='s of paced publishing')
    parser.add_argument('--rate', type=float, default=1000.0, help='Hz per topic')
    parser.add_argument('--capture', choices=('thread', 'executor', 'both'), default='thread')
    parser.add_argument('--chunk-size', type=int, default=1024 * 1024)
    parser.add_argument('--warmup', type=float, default=2.0,
                        help='s after which the start RSS is taken')
    parser.add_argument('--burst', type=float, default=0.0,
                        help='s of as-fast-as-possible publishing (0: skip)')
    parser.add_argument('--keep', help='move the bags to this directory')
    options = parser.parse_args(argv)
    _environment()
    modes = ('thread', 'executor') if options.capture == 'both' else (options.capture,)
    for capture in modes:
        result = run(capture, options.duration, options.rate, options.chunk_size,
                     options.warmup, keep=options.keep)
        result.update({'python': platform.python_version(), 'machine': platform.machine(),
                       'cpus': os.cpu_count()})
        print(json.dumps(result), flush=True)
        if options.burst > 0:
            result = run(capture, options.burst, options.rate, options.chunk_size,
                         min(options.warmup, options.burst / 2), burst=True, keep=options.keep)
            print(json.dumps(result), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
