"""recorder: record the node graph's topics into a rosbag2 MCAP bag (ROS 2 Jazzy layout).

    ros2 run ompr_experiments recorder --ros-args -p output:=bags/arc_pid \\
        -p strategy:=pid -p path:=arc -p seed:=1 -p robot_file:=config/robot.yaml

Records raw serialized messages (no decode / encode) of every topic of
docs/architecture.md (parameter `topics`), with the receive and send timestamps of the
middleware (rosbag2's rule: receive time from the node clock when use_sim_time is set),
into the bag directory `output` (refused when it holds anything but logs/). The run
description (ompr_msgs/RunDescription: strategy, path, robot file and its text, gains,
seed, parameters, versions) is published latched on /ompr/run_description and stored in
the bag, its main fields also in metadata.yaml's custom_data.

Off the critical path: the recorder's subscriptions are not serviced by the executor. A
capture thread waits on them with a wait set of its own and takes every available
message as raw bytes into a queue, in batches every `capture_period` s (one wake-up per
batch, not per message; the reader histories hold 1000 messages); a writer thread
appends the queue to the MCAP chunk and writes a chunk (about `chunk_size` bytes) to the
file when full and every `snapshot_period` seconds, together with a metadata.yaml
snapshot (bounded memory; after SIGKILL every written chunk is recoverable with
`bag_tool repair`). With `capture:=executor` ordinary subscription callbacks fill the
queue instead.

SIGINT / SIGTERM: keeps taking messages until none came for 50 ms (at most
`drain_timeout`), closes the bag (summary, metadata.yaml) and exits 0 (SIGINT) or 143
(SIGTERM).
"""

import collections
import contextlib
import os
import signal
import sys
import threading
import time

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.core import schema as schema_mod
from ompr_experiments.core.bag_writer import BagWriter, BagWriterError, RUN_DESCRIPTION_TYPE
from ompr_experiments.core.recorded_topics import GRAPH_TOPICS_BY_NAME, RUN_DESCRIPTION_TOPIC
# The pure parts (core.recording) and the streams (recorder_streams); the names callers
# import from this module are re-exported.
from ompr_experiments.core.recording import (DESCRIPTION_FIELDS, RecorderError, close_summary,
                                             default_output, description_fields,
                                             lower_priority, read_run_texts, run_custom_data,
                                             select_topics, versions_yaml)
from ompr_experiments.recorder_streams import (discovered_stream, graph_stream,
                                               offered_profile, open_raw_subscription,
                                               take_available, teardown_stream)
from ompr_experiments.recorder_parameters import NODE_NAME, PARAMETER_NAMES, PARAMETERS
from ompr_kinematics.ros.parameter_table import ParameterValueError, declare_table
from ompr_kinematics.ros import startup
from ompr_kinematics.ros.node_runner import UnknownParameterError, check_parameters, make_executor
from ompr_kinematics.ros.qos import LATCHED

__all__ = ['NODE_NAME', 'PARAMETERS', 'PARAMETER_NAMES', 'Recorder', 'RecorderError',
           'lower_priority', 'main', 'offered_profile', 'versions_yaml']

EXIT_INVALID_PARAMETER = 2
EXIT_FAILURE = 1
_DISCOVERY_PERIOD = 0.1     # s, graph checks (also bounds the reaction time to signals)
_WRITER_PERIOD = 0.02       # s, how often the writer thread drains the queue
_CAPTURE_WAIT_NS = 200_000_000
_QUIET = 0.05               # s without a message that ends the drain
_LOST_POLL = 0.5            # s between polls of the middleware's message-lost status
_LOST_WARN_PERIOD = 5.0     # s between two warnings about lost messages


class Recorder(Node):
    """Records the graph's topics into a rosbag2 MCAP bag directory (see module docstring).

    Raises RecorderError (after logging it) for invalid parameters or a refused output.
    Call `close()` (or `destroy_node()`) to finish the bag.
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._closed = False
        self._bag = None
        self._lock = threading.Lock()          # graph queries and topic registration
        self._queue = collections.deque()
        self._streams = []
        self._pending_topics = []
        self._received = 0
        self._dropped = 0
        self._lost = 0
        self._lost_warned = -_LOST_WARN_PERIOD
        self.failed = False
        self.error = None
        self.final_metadata = None
        self._capture_thread = None
        self._writer_thread = None
        self._wake = None
        self._threads_stop = threading.Event()
        self._capture_stop = False
        self._capture_generation = 0
        try:
            self._configure()
        except (RecorderError, BagWriterError, schema_mod.SchemaError, ParameterException,
                NameValidationException, UnknownParameterError, ParameterValueError) as error:
            self.get_logger().error(str(error))
            self._teardown_streams()
            if self._bag is not None:
                self._bag.close()
            super().destroy_node()
            raise RecorderError(str(error)) from None

    # ----------------------------------------------------------------- setup
    def _configure(self):
        values = self._read_parameters()
        self.bag_dir = os.path.abspath(values['output'] or default_output())
        run_id = values['run_id'] or os.path.basename(self.bag_dir)
        texts = read_run_texts(values['robot_file'], values['gains_file'],
                               values['parameters_file'], values['parameters_yaml'])
        # streams first (type checks), then the bag (which creates the directory)
        description_topic = self.resolve_topic_name(RUN_DESCRIPTION_TOPIC)
        for name, _ in select_topics(values['topics'], self.resolve_topic_name,
                                     description_topic):
            known = GRAPH_TOPICS_BY_NAME.get(name)
            if known is None:
                self._pending_topics.append(name)
                continue
            self._streams.append(graph_stream(name, known))
        self._bag = BagWriter(self.bag_dir, custom_data=run_custom_data(run_id, values),
                              chunk_size=values['chunk_size'])
        self._publish_run_description(description_fields(run_id, values, texts),
                                      description_topic)
        for stream in self._streams:
            self._subscribe(stream)
        self._start_threads()
        recorded = len(self._streams) + 1
        message = 'recording %d topics to %s' % (recorded, self.bag_dir)
        if self._pending_topics:
            message += ' (%d more when a publisher appears: %s)' % (
                len(self._pending_topics), ', '.join(self._pending_topics))
        self.get_logger().info(message)

    def _read_parameters(self):
        """Declare the table; the values, the threads' settings kept on the node."""
        values = declare_table(self, PARAMETERS)
        for name in ('snapshot_period', 'drain_timeout', 'capture', 'capture_period', 'nice',
                     'max_queue'):
            setattr(self, name, values[name])
        topics = values['topics']
        if isinstance(topics, str) or not all(isinstance(t, str) and t for t in topics):
            raise RecorderError('parameter topics must be a non-empty list of topic names')
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        check_parameters(self)
        return values

    def _publish_run_description(self, fields, description_topic):
        """Publish the run description latched, and store it in the bag."""
        from ompr_msgs.msg import RunDescription
        description = RunDescription()
        # header stamp 0: the run's sim time at its start (every header stamp of a bag is on
        # the plant's clock, docs/bags.md); the wall-clock start is in the bag's custom_data
        for field, value in fields.items():
            setattr(description, field, value)
        self.run_description = description
        self._description_publisher = self.create_publisher(RunDescription,
                                                            RUN_DESCRIPTION_TOPIC, LATCHED)
        self._description_publisher.publish(description)
        offers, type_hash = self._graph_offers(description_topic, RUN_DESCRIPTION_TYPE)
        # Stored through the bag's own CDR encoder rather than rclpy's serialize_message,
        # whose buffer carries uninitialised padding and, for some types, trailing bytes
        # that strict readers (rosbags) reject; the bytes decode to the published message.
        self._bag.write_run_description(
            {'header': {'stamp': {'sec': description.header.stamp.sec,
                                  'nanosec': description.header.stamp.nanosec},
                        'frame_id': description.header.frame_id},
             **{field: getattr(description, field) for field in DESCRIPTION_FIELDS}},
            log_time=self._receive_time(0),
            offered_qos_profiles=offers or [bm.QosProfile(history='unknown', depth=0,
                                                          durability='transient_local')],
            type_description_hash=type_hash, topic=description_topic)

    def _start_threads(self):
        """The writer thread, the capture thread (capture: thread), the discovery timer."""
        self._writer_thread = threading.Thread(target=self._writer_loop, name='recorder-writer',
                                               daemon=True)
        self._writer_thread.start()
        if self.capture == 'thread':
            from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
            self._wake = _rclpy.GuardCondition(self.context.handle)
            self._capture_thread = threading.Thread(target=self._capture_loop,
                                                    name='recorder-capture', daemon=True)
            self._capture_thread.start()
        # A steady clock: with use_sim_time the node clock stops with the plant's /clock.
        self._discovery_timer = self.create_timer(
            _DISCOVERY_PERIOD, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.context.on_shutdown(self._on_context_shutdown)

    def _subscribe(self, stream):
        if self.capture == 'thread':
            open_raw_subscription(self, stream)
        else:
            stream.subscription = self.create_subscription(
                stream.msg_class, stream.name, self._make_callback(stream), stream.request,
                raw=True, event_callbacks=SubscriptionEventCallbacks(
                    message_lost=lambda info, stream=stream: self._on_lost(
                        stream, info.total_count_change)))

    def _make_callback(self, stream):
        def callback(data, info):
            self._enqueue(stream, data, info)
        return callback

    def _on_lost(self, stream, count):
        """The middleware reports `count` more messages of `stream` lost to the recorder (a
        reliable writer dropped them from its history before they were delivered: the
        recorder's process or its socket buffer fell behind). They are not in the bag."""
        if count <= 0:
            return
        stream.lost += count
        self._lost += count
        now = time.monotonic()
        if now - self._lost_warned >= _LOST_WARN_PERIOD:
            self._lost_warned = now
            self.get_logger().warning(
                'lost %d message(s) in the middleware so far (%s): they never reached the '
                'recorder and are not in the bag; the machine is too loaded or the socket '
                'buffers too small (docs/bags.md)' % (self._lost, ', '.join(
                    '%s %d' % (s.name, s.lost) for s in self._streams if s.lost)))

    def _poll_lost(self, streams):
        for stream in streams:
            event = stream.lost_event
            if event is None:
                continue
            with event:
                status = event.take_event()
            if status is not None:
                self._on_lost(stream, int(status.total_count_change))

    def _receive_time(self, middleware_time):
        """rosbag2's rule: node clock with use_sim_time, else the middleware's time."""
        if self.use_sim_time:
            return self.get_clock().now().nanoseconds
        return middleware_time or time.time_ns()

    def _enqueue(self, stream, data, info):
        received = self._receive_time(info.get('received_timestamp'))
        sent = info.get('source_timestamp') or received
        sequence = info.get('publication_sequence_number')
        if len(self._queue) >= self.max_queue:
            self._dropped += 1
            return
        stream.received += 1
        self._received += 1
        self._queue.append((stream, data, received, sent, sequence))

    # ----------------------------------------------------------------- graph
    def _graph_offers(self, topic, type_name):
        """(offered QoS of every publisher, type hash) of a topic from the ROS graph."""
        with self._lock:
            try:
                infos = self.get_publishers_info_by_topic(topic)
            except Exception:       # context shutting down
                infos = []
        offers = [offered_profile(info.qos_profile) for info in infos
                  if schema_mod.normalize_type_name(info.topic_type) == type_name]
        type_hash = ''
        for info in infos:
            text = str(info.topic_type_hash)
            if text.startswith('RIHS'):
                type_hash = text
                break
        return offers, type_hash or schema_mod.type_hash(type_name)

    def _register(self, stream):
        """Register a stream's topic in the bag with the offers of its publishers."""
        if stream.registered:
            return
        offers, type_hash = self._graph_offers(stream.name, stream.type)
        self._bag.add_topic(stream.name, stream.type,
                            offers or ([stream.expected_offer] if stream.expected_offer else []),
                            type_hash)
        stream.registered = True

    def _register_published_topics(self):
        """Put topics that have publishers in the bag even before their first message
        (rosbag2 lists a discovered topic with 0 messages too)."""
        for stream in list(self._streams):
            if stream.registered:
                continue
            with self._lock:
                try:
                    has_publisher = bool(self.count_publishers(stream.name))
                except Exception:
                    has_publisher = False
            if has_publisher:
                self._register(stream)

    def _discover(self):
        """Timer: register topics whose publishers appeared; subscribe to pending topics."""
        if self._closed:
            return
        self._register_published_topics()
        for name in list(self._pending_topics):
            with self._lock:
                try:
                    infos = self.get_publishers_info_by_topic(name)
                except Exception:
                    infos = []
            if not infos:
                continue
            try:
                stream = discovered_stream(name, infos)
                self._subscribe(stream)
            except (RecorderError, schema_mod.SchemaError) as error:
                self.get_logger().error('cannot record %s: %s' % (name, error))
                self._pending_topics.remove(name)
                continue
            self._pending_topics.remove(name)
            self._register(stream)
            self._streams.append(stream)
            if self._capture_thread is not None:
                self._capture_generation += 1
                self._wake.trigger_guard_condition()
            self.get_logger().info('recording %s (%s) too' % (name, stream.type))

    # ----------------------------------------------------------------- threads
    def _capture_loop(self):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        period = float(self.capture_period)
        try:
            while not self._capture_stop:
                generation = self._capture_generation
                streams = [s for s in self._streams if s.handle is not None]
                with contextlib.ExitStack() as stack:
                    for stream in streams:
                        stack.enter_context(stream.handle)
                    stack.enter_context(self._wake)
                    stack.enter_context(self.context.handle)
                    wait_set = _rclpy.WaitSet(len(streams), 1, 0, 0, 0, 0, self.context.handle)
                    by_pointer = {s.pointer: s for s in streams}
                    for stream in streams:
                        if stream.lost_event is not None:
                            stack.enter_context(stream.lost_event)
                    next_lost_poll = time.monotonic() + _LOST_POLL
                    while not self._capture_stop and generation == self._capture_generation:
                        wait_set.clear_entities()
                        for stream in streams:
                            wait_set.add_subscription(stream.handle)
                        wait_set.add_guard_condition(self._wake)
                        wait_set.wait(_CAPTURE_WAIT_NS)
                        for pointer in wait_set.get_ready_entities('subscription'):
                            stream = by_pointer.get(pointer)
                            if stream is None:
                                continue
                            take_available(stream, self._enqueue)
                        if time.monotonic() >= next_lost_poll:
                            self._poll_lost(streams)
                            next_lost_poll = time.monotonic() + _LOST_POLL
                        if period > 0.0:
                            # batches: a message waits at most `period` in the history
                            time.sleep(period)
        except Exception as error:      # context shut down under us, or an rcl failure
            if not self._capture_stop and self.context.ok():
                self._fail('capture thread stopped: %r' % (error,))

    def _writer_loop(self):
        period = float(self.snapshot_period)
        next_snapshot = time.monotonic() + period if period > 0 else None
        try:
            while True:
                stopping = self._threads_stop.wait(_WRITER_PERIOD)
                self._drain_queue()
                if next_snapshot is not None and time.monotonic() >= next_snapshot:
                    self._bag.write_metadata_snapshot()
                    next_snapshot = time.monotonic() + period
                if stopping and not self._queue:
                    break
        except Exception as error:
            self._fail('writing %s failed: %r' % (self.bag_dir, error))

    def _drain_queue(self):
        queue = self._queue
        write = self._bag.write
        while queue:
            stream, data, received, sent, sequence = queue.popleft()
            if not stream.registered:
                self._register(stream)
            write(stream.name, data, received, sent, sequence)

    def _fail(self, message):
        if not self.failed:
            self.failed = True
            self.error = message
            self.get_logger().error(message)

    # ----------------------------------------------------------------- state
    @property
    def received_count(self):
        """Messages taken from the middleware (queued or written)."""
        return self._received

    @property
    def dropped_count(self):
        """Messages the recorder took but could not queue (max_queue full)."""
        return self._dropped

    def topic_lost_counts(self):
        """{topic: messages lost in the middleware} of the topics that lost any."""
        return {s.name: s.lost for s in self._streams if s.lost}

    @property
    def written_count(self):
        return self._bag.message_count if self._bag else 0

    def topic_counts(self):
        """Messages per topic so far (received), the run description included."""
        counts = {s.name: s.received for s in self._streams}
        counts[self.resolve_topic_name(RUN_DESCRIPTION_TOPIC)] = 1
        return counts

    # ----------------------------------------------------------------- shutdown
    def drain(self, timeout=None, quiet=_QUIET):
        """Wait (capture thread mode) until no message came for `quiet` s, at most `timeout`."""
        timeout = self.drain_timeout if timeout is None else timeout
        if self.capture != 'thread' or self._capture_thread is None or timeout <= 0:
            return
        deadline = time.monotonic() + timeout
        last, since = self._received, time.monotonic()
        while time.monotonic() < deadline:
            time.sleep(0.005)
            now = time.monotonic()
            if self._received != last:
                last, since = self._received, now
            elif now - since >= quiet:
                break

    def close(self, drain=True):
        """Drain, stop the threads, finish the bag; returns its BagMetadata (idempotent)."""
        if self._closed:
            return self.final_metadata
        if drain and not self.failed:
            self.drain()
        with contextlib.suppress(Exception):
            self._register_published_topics()
        self._closed = True
        self._capture_stop = True
        if self._capture_thread is not None:
            with contextlib.suppress(Exception):
                self._wake.trigger_guard_condition()
            self._capture_thread.join(5.0)
        self._threads_stop.set()
        if self._writer_thread is not None:
            self._writer_thread.join(30.0)
            if self._writer_thread.is_alive():
                self._fail('the writer thread did not stop')
        with contextlib.suppress(Exception):
            self.destroy_timer(self._discovery_timer)
        with contextlib.suppress(Exception):
            self._poll_lost([s for s in self._streams if s.handle is not None])
        self._teardown_streams()
        try:
            self._drain_queue()
            metadata = self._bag.close()
        except Exception as error:
            self._fail('closing %s failed: %r' % (self.bag_dir, error))
            return None
        self.final_metadata = metadata
        lines, warning = close_summary(self.bag_dir, metadata, self.topic_lost_counts(),
                                       self._dropped, self._lost)
        for line in lines:
            self.get_logger().info(line)
        if warning:
            self.get_logger().warning(warning)
        return metadata

    def _teardown_streams(self):
        for stream in self._streams:
            teardown_stream(self, stream)
        if self._wake is not None and (self._capture_thread is None
                                       or not self._capture_thread.is_alive()):
            with contextlib.suppress(Exception):
                self._wake.destroy_when_not_in_use()
            self._wake = None

    def _on_context_shutdown(self):
        """The context went down without close(): stop capturing, finish the bag."""
        if not self._closed:
            with contextlib.suppress(Exception):
                self.close(drain=False)

    def destroy_node(self):
        if self._bag is not None:
            self.close()
        return super().destroy_node()


def main(args=None):
    """Record until SIGINT (exit 0) / SIGTERM (exit 143), closing the bag; bad parameters
    or a refused output exit 2."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    signals = []

    def on_signal(signum, frame):
        signals.append(signum)
        startup.note(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    if startup.received() is not None:      # one came while starting (ompr_kinematics.ros.startup)
        on_signal(startup.received(), None)
    node = None
    executor = None
    code = 0
    try:
        try:
            node = Recorder()
        except RecorderError:
            return EXIT_INVALID_PARAMETER           # already logged by the node
        if node.nice > 0:
            lower_priority(node.nice)
        # The executor only runs the discovery timer, the parameter services and, with
        # use_sim_time, rclpy's /clock subscription (a message per control step): the
        # EventsExecutor (node_runner.make_executor) wakes for it at a fraction of the
        # SingleThreadedExecutor's cost. Capture through callbacks takes the message info,
        # which the EventsExecutor does not pass: the SingleThreadedExecutor then.
        executor = make_executor() if node.capture == 'thread' else SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and not node.failed:
            executor.spin_once(timeout_sec=_DISCOVERY_PERIOD)
        if signals:
            node.get_logger().info('%s: stopping' % signal.Signals(signals[0]).name)
        if node.capture == 'executor' and not node.failed:
            deadline = time.monotonic() + node.drain_timeout
            last, since = node.received_count, time.monotonic()
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
                if node.received_count != last:
                    last, since = node.received_count, time.monotonic()
                elif time.monotonic() - since >= _QUIET:
                    break
        node.close()
        code = EXIT_FAILURE if node.failed else startup.exit_status(
            signals[0] if signals else None)      # SIGTERM: 143 (ompr_kinematics.ros.startup)
    except KeyboardInterrupt:
        code = 0
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return code


if __name__ == '__main__':
    sys.exit(main())
