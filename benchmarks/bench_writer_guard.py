#!/usr/bin/env python3
"""What knowing each message's writer costs (ompr_kinematics.ros.writer_guard, issue 18).

One process, one context, the executor of the nodes (make_executor: EventsExecutor): a
publisher node writes a burst of `--messages` joint states (the plant's, 5 axes) into a
reliable keep-all reader history, then the executor is spun until every one has been
taken. The time of that spin divided by the burst is the per-message cost of taking and
handing over a message. Two readers, in alternating rounds (`--rounds`), each with a
callback that only counts:
  raw      rclpy's own raw subscription (create_subscription(..., raw=True)): the bytes
  guarded  writer_guard.GuardedSubscription: the bytes and the publisher GID
Figures (JSON lines): writer_guard_take_us (guarded, median over rounds),
raw_take_us (raw, median), writer_guard_cost_us (their difference) and
writer_guard_vs_raw (guarded / raw per round, median).

    python benchmarks/bench_writer_guard.py [--messages 3000] [--rounds 5]
"""

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_common  # noqa: E402

TOPIC = '/bench/joint_states'


def _message():
    from sensor_msgs.msg import JointState
    from ompr_kinematics.core.robot_model import AXIS_NAMES
    msg = JointState()
    msg.name = list(AXIS_NAMES)
    msg.position = [0.1 * i for i in range(5)]
    msg.velocity = [0.01 * i for i in range(5)]
    msg.effort = [1.0 * i for i in range(5)]
    return msg


def _one_round(kind, messages, context, index):
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from ompr_kinematics.ros.node_runner import make_executor
    from ompr_kinematics.ros.writer_guard import GuardedSubscription

    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=messages,
                     reliability=ReliabilityPolicy.RELIABLE)
    reader = rclpy.create_node('bench_guard_reader_%d_%s' % (index, kind), context=context)
    writer = rclpy.create_node('bench_guard_writer_%d_%s' % (index, kind), context=context)
    count = [0]

    def counted(*_):
        count[0] += 1

    if kind == 'raw':
        reader.create_subscription(JointState, TOPIC, counted, qos, raw=True)
    else:
        GuardedSubscription(reader, JointState, TOPIC, qos, counted)
    publisher = writer.create_publisher(JointState, TOPIC, qos)
    executor = make_executor(context=context)
    executor.add_node(reader)
    executor.add_node(writer)
    try:
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        msg = _message()
        publisher.publish(msg)                   # matched both ways: one message through
        while count[0] < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        if count[0] < 1:
            raise RuntimeError('%s reader never matched the writer' % kind)
        count[0] = 0
        for k in range(messages):
            msg.header.stamp.nanosec = k
            publisher.publish(msg)
        time.sleep(0.2)                          # every sample in the reader's history
        start = time.perf_counter()
        deadline = time.monotonic() + 60.0
        while count[0] < messages and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        elapsed = time.perf_counter() - start
        if count[0] < messages:
            raise RuntimeError('%s reader took %d of %d messages' % (kind, count[0], messages))
        return elapsed / messages * 1e6
    finally:
        executor.shutdown()
        reader.destroy_node()
        writer.destroy_node()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--messages', type=int, default=3000)
    parser.add_argument('--rounds', type=int, default=5)
    args = parser.parse_args(argv)
    import rclpy
    bench_common.loopback_environment()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        raw, guarded, ratios = [], [], []
        for r in range(args.rounds):
            order = ('raw', 'guarded') if r % 2 == 0 else ('guarded', 'raw')
            got = {kind: _one_round(kind, args.messages, context, r) for kind in order}
            raw.append(got['raw'])
            guarded.append(got['guarded'])
            ratios.append(got['guarded'] / got['raw'])
    finally:
        rclpy.shutdown(context=context)
    load = bench_common.load_average()
    common = dict(messages=args.messages, rounds=args.rounds, load_average=load)
    bench_common.emit('writer_guard_take_us', round(statistics.median(guarded), 2), 'us',
                      runs=[round(v, 2) for v in guarded], **common)
    bench_common.emit('raw_take_us', round(statistics.median(raw), 2), 'us',
                      runs=[round(v, 2) for v in raw], **common)
    bench_common.emit('writer_guard_cost_us',
                      round(statistics.median(guarded) - statistics.median(raw), 2), 'us',
                      definition='median guarded take - median raw take, per message')
    bench_common.emit('writer_guard_vs_raw', round(statistics.median(ratios), 3), 'ratio',
                      rounds=[round(v, 3) for v in ratios],
                      definition='per round: guarded / raw per-message take time; median')
    return 0


if __name__ == '__main__':
    sys.exit(main())
