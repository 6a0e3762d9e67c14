#!/usr/bin/env python3
"""Bare rclpy cross-process ping-pong: the reference ceiling of a lock-step exchange.

Two processes: this one (ping) and a child (pong). Ping publishes an ompr_msgs/ServoCommand
(the lock-step graph's command message, so the same size and type support) on
/bench/ping; pong answers each with the same message type on /bench/pong; ping sends the
next ping from its pong callback. Both sides spin a plain `SingleThreadedExecutor.spin()`
(with `--executor events`: rclpy.experimental.EventsExecutor on both sides instead), QoS
as the graph's streams (reliable, volatile, keep last 100). After `--warmup` s the round
trips of `--duration` s are counted: pingpong_hz = round trips per wall second.

    benchmarks/bench_pingpong.py [--duration 10] [--warmup 1] [--executor single|events]

Prints one JSON line (figure pingpong_hz, plus the round-trip median). Uses the loopback
profile and a ROS domain of its own unless ROS_DOMAIN_ID is given with --domain.
"""

import argparse
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_common  # noqa: E402

PING, PONG = '/bench/ping', '/bench/pong'


class Done(Exception):
    """Raised out of the ping callback to end spin()."""


def _qos():
    from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
    return QoSProfile(depth=1000, history=QoSHistoryPolicy.KEEP_LAST,
                      reliability=QoSReliabilityPolicy.RELIABLE,
                      durability=QoSDurabilityPolicy.VOLATILE)


def _executor(kind, context):
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def pong(kind):
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from ompr_msgs.msg import ServoCommand
    rclpy.init()
    node = rclpy.create_node('bench_pong')
    publisher = node.create_publisher(ServoCommand, PONG, _qos())
    node.create_subscription(ServoCommand, PING, publisher.publish, _qos())
    executor = _executor(kind, None)
    executor.add_node(node)
    print('ready', flush=True)
    try:
        if kind == 'events':        # its spin() ignores SIGTERM: spin_once in a loop
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def ping(kind, duration, warmup, timeout=60.0):
    import rclpy
    from ompr_msgs.msg import ServoCommand
    child = subprocess.Popen([sys.executable, os.path.abspath(__file__), '--role', 'pong',
                              '--executor', kind], stdout=subprocess.PIPE, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('bench_ping', context=context)
        publisher = node.create_publisher(ServoCommand, PING, _qos())
        message = ServoCommand()
        message.position_reference[:] = [0.6, 0.61, 0.62, 0.1, 0.2]
        message.torque_feedforward[:] = [1500.0, 1600.0, 1700.0, 1.0, 2.0]
        state = {'n': 0, 'start': None, 'begin': None, 'stamps': []}
        end = [None]

        def on_pong(msg):
            now = time.perf_counter()
            if state['begin'] is None:
                state['begin'] = now
            elif state['start'] is None and now - state['begin'] >= warmup:
                state['start'] = now
                end[0] = now + duration
            elif state['start'] is not None:
                state['n'] += 1
                state['stamps'].append(now)
                if now >= end[0]:
                    state['done'] = True
                    if kind != 'events':     # an exception out of its callback is lost
                        raise Done()
                    return
            message.step_index += 1
            publisher.publish(message)

        node.create_subscription(ServoCommand, PONG, on_pong, _qos())
        executor = _executor(kind, context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout
        # both directions matched before the first ping (a ping sent earlier is lost)
        while publisher.get_subscription_count() < 1 or node.count_publishers(PONG) < 1:
            if time.monotonic() > deadline or child.poll() is not None:
                raise RuntimeError('pong did not come up')
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)        # let the reverse match settle (pong's reader of our ping)
        publisher.publish(message)
        try:
            if kind == 'events':
                while not state.get('done') and time.monotonic() < deadline + duration:
                    executor.spin_once(timeout_sec=0.1)
            else:
                executor.spin()
        except Done:
            pass
        elapsed = state['stamps'][-1] - state['start']
        import numpy as np
        rtt = np.diff(np.array([state['start']] + state['stamps'])) * 1e3
        return {'round_trips': state['n'], 'elapsed_s': round(elapsed, 3),
                'hz': state['n'] / elapsed, 'rtt_ms_p50': round(float(np.median(rtt)), 4),
                'rtt_ms_p99': round(float(np.percentile(rtt, 99)), 4)}
    finally:
        child.terminate()
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
        context.try_shutdown()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=('ping', 'pong'), default='ping')
    parser.add_argument('--executor', choices=('single', 'events'), default='single')
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--warmup', type=float, default=1.0)
    parser.add_argument('--domain', type=int, help='ROS domain id (default: one of its own)')
    args = parser.parse_args(argv)
    if args.role == 'pong':
        return pong(args.executor)
    bench_common.loopback_environment(args.domain)
    result = ping(args.executor, args.duration, args.warmup)
    figure = 'pingpong_hz' if args.executor == 'single' else 'pingpong_events_hz'
    bench_common.emit(figure, round(result['hz'], 1), 'round_trips/s',
                      executor='SingleThreadedExecutor.spin' if args.executor == 'single'
                      else 'EventsExecutor.spin', message='ompr_msgs/ServoCommand',
                      processes=2, duration_s=result['elapsed_s'],
                      round_trips=result['round_trips'], rtt_ms_p50=result['rtt_ms_p50'],
                      rtt_ms_p99=result['rtt_ms_p99'], load_average=bench_common.load_average())
    return 0


if __name__ == '__main__':
    sys.exit(main())
