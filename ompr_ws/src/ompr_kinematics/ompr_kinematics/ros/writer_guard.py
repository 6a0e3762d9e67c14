"""One writer per command stream: raw subscriptions that know who sent each message.

    from ompr_kinematics.ros.writer_guard import GuardedInput

    self.inputs = GuardedInput(self, policy=values['foreign_writers'],
                               on_foreign=self.on_foreign_writer)
    self.inputs.subscribe(JointState, '/joint_states', STREAM, self.on_raw_state)
    ...
    def on_raw_state(self, data, writer):   # CDR bytes, the writer's Writer
        ...                                  # decode and check the message, then
        self.inputs.accept('/joint_states', writer)    # pins the graph's own writer

A topic is taken from one writer, the graph's own publisher: the writer of the first
message the node accepted on it (valid, and for the lock-step streams answered or
applied: the readiness handshake). Every later message of another writer is dropped and
counted (`dropped`), and each other writer of the topic, seen in a message or in the ROS
graph (checked every `graph_period`), is reported once by node name and GID:
`on_foreign(topic, writer)`, which the node logs, publishes as a Fault and in
/diagnostics, and, with foreign_writers: fault, stops on.

How the writer is known: rmw's message info carries the publisher's GID (the DDS writer
GUID) of every sample, but rclpy 7.1.6 does not pass it on (its message info dict holds
timestamps and sequence numbers only), and its EventsExecutor fails on callbacks taking
the message info at all (node_runner). So the subscription is an rclpy Waitable (both
executors run Waitables) around an rcl subscription the executor does not take from, and
`take_data` takes each message with `rcl_take_serialized_message` through ctypes, with
its full rmw_message_info_t (publisher_gid included; RMW_GID_STORAGE_SIZE 16 since Iron).
The GIDs match those of `Node.get_publishers_info_by_topic(topic)[i].endpoint_gid`, which
also give the writer's node name. On these machines the Waitable costs about 25-50 us more
per message than rclpy's raw subscription on the EventsExecutor (a Task per message).
"""

import ctypes
import threading
import time

__all__ = ['POLICIES', 'GRAPH_WRITERS', 'Writer', 'GuardedInput', 'GuardedSubscription',
           'GuardedNode', 'gid_text', 'rcl_take_serialized']

POLICIES = ('reject', 'fault')
# The graph's own publisher of each guarded topic (docs/architecture.md, topic table): a
# message of another node, refused before any writer is pinned, is a stranger's.
GRAPH_WRITERS = {'/joint_states': 'servo_plant', '/ompr/servo_command': 'contour_controller',
                 '/ompr/joint_reference': 'serial_inverse_solver',
                 '/ompr/task_reference': 'trajectory_planner',
                 '/ompr/contour_error': 'contour_controller', '/clock': 'servo_plant'}
_GID_SIZE = 16                    # RMW_GID_STORAGE_SIZE (rmw/types.h, Iron and later)
_TAKE_FAILED = 401                # RCL_RET_SUBSCRIPTION_TAKE_FAILED: nothing to take
_INITIAL_CAPACITY = 1024          # bytes; rmw grows the buffer as needed
_UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'   # rmw's node name of a not yet discovered node


def gid_text(gid):
    """A GID as ROS 2 tools print it: dotted hex bytes, e.g. 01.0f.78.fd...."""
    return '.'.join('%02x' % b for b in bytes(gid))


class Writer:
    """The publisher of a message: its GID (16 bytes) and, once the ROS graph knows it,
    its node's fully qualified name ('' until then)."""
    __slots__ = ('gid', 'node')

    def __init__(self, gid, node=''):
        self.gid = bytes(gid)
        self.node = node

    def __str__(self):
        return 'node %s, GID %s' % (self.node or '(not yet in the ROS graph)',
                                   gid_text(self.gid))


# ---------------------------------------------------------------------------- ctypes
class _Allocator(ctypes.Structure):       # rcutils_allocator_t
    _fields_ = [(name, ctypes.c_void_p) for name in ('allocate', 'deallocate', 'reallocate',
                                                      'zero_allocate', 'state')]


class _SerializedMessage(ctypes.Structure):   # rcl_serialized_message_t = rcutils_uint8_array_t
    _fields_ = [('buffer', ctypes.POINTER(ctypes.c_uint8)), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


class _Gid(ctypes.Structure):             # rmw_gid_t
    _fields_ = [('implementation_identifier', ctypes.c_char_p),
                ('data', ctypes.c_uint8 * _GID_SIZE)]


class _MessageInfo(ctypes.Structure):     # rmw_message_info_t
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64),
                ('reception_sequence_number', ctypes.c_uint64), ('publisher_gid', _Gid),
                ('from_intra_process', ctypes.c_bool)]


_LIBRARIES = {}
_LIBRARY_LOCK = threading.Lock()


def _libraries():
    """librcl and librcutils (already loaded by rclpy: dlopen returns the same ones)."""
    with _LIBRARY_LOCK:
        if not _LIBRARIES:
            rcl = ctypes.CDLL('librcl.so')
            rcutils = ctypes.CDLL('librcutils.so')
            rcutils.rcutils_get_default_allocator.restype = _Allocator
            rcutils.rcutils_uint8_array_init.argtypes = [
                ctypes.POINTER(_SerializedMessage), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
            rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_SerializedMessage)]
            rcl.rcl_take_serialized_message.argtypes = [
                ctypes.c_void_p, ctypes.POINTER(_SerializedMessage),
                ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
            _LIBRARIES.update(rcl=rcl, rcutils=rcutils)
    return _LIBRARIES


class _Taker:
    """rcl_take_serialized_message into one reusable buffer."""

    def __init__(self):
        libraries = _libraries()
        self._take = libraries['rcl'].rcl_take_serialized_message
        self._rcutils = libraries['rcutils']
        self._message = _SerializedMessage()
        allocator = self._rcutils.rcutils_get_default_allocator()
        if self._rcutils.rcutils_uint8_array_init(ctypes.byref(self._message),
                                                  _INITIAL_CAPACITY, ctypes.byref(allocator)):
            raise MemoryError('cannot allocate a serialized message buffer')
        self._info = _MessageInfo()
        self._message_ref = ctypes.byref(self._message)
        self._info_ref = ctypes.byref(self._info)

    def take(self, pointer):
        """(CDR bytes, publisher GID bytes) of the next message of the rcl subscription at
        `pointer`, or None when there is none."""
        ret = self._take(pointer, self._message_ref, self._info_ref, None)
        if ret == _TAKE_FAILED:
            return None
        if ret:
            raise RuntimeError('rcl_take_serialized_message failed (%d)' % ret)
        message = self._message
        return (ctypes.string_at(message.buffer, message.buffer_length),
                bytes(self._info.publisher_gid.data))

    def close(self):
        if self._message is not None:
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._message))
            self._message = None


def rcl_take_serialized(subscription_handle):
    """One raw take with the publisher's GID from an rclpy subscription handle (the C++
    `_rclpy.Subscription`): (CDR bytes, GID bytes) or None. For tests and tools; nodes use
    GuardedSubscription, which keeps its buffer."""
    taker = _Taker()
    try:
        with subscription_handle:
            return taker.take(subscription_handle.pointer)
    finally:
        taker.close()


# ---------------------------------------------------------------------------- the Waitable
class _Done:
    """What execute() hands the executor, the work being done in take_data: awaitable
    (the SingleThreadedExecutor awaits execute()) and callable (the EventsExecutor makes
    a Task of it; a plain callable costs less than a coroutine there)."""

    def __call__(self):
        return None

    def __await__(self):
        return iter(())


_DONE = _Done()


def _waitable_base():
    from rclpy.waitable import Waitable
    return Waitable


class GuardedSubscription(_waitable_base()):
    """A raw subscription whose callback gets (CDR bytes, publisher GID bytes).

    An rclpy Waitable: the executor (EventsExecutor or SingleThreadedExecutor) reports
    the subscription ready, `take_data` takes one message with its GID and calls
    `callback(data, gid)` at once; `execute` has nothing left to do. The rcl
    subscription shows in the ROS graph as the node's. `destroy()` removes it."""

    def __init__(self, node, msg_type, topic, qos, callback):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_is_valid_msg_type
        super().__init__(node.default_callback_group)
        check_is_valid_msg_type(msg_type)
        self.topic = topic
        self.callback = callback
        self._node = node
        with node.handle:
            self.handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                              qos.get_c_qos_profile())
        self._pointer = self.handle.pointer
        self._taker = _Taker()
        self._index = None
        node.add_waitable(self)

    # -- rclpy Waitable interface
    def __enter__(self):
        # in use while an executor waits on it (the EventsExecutor holds its Waitables
        # entered while their callbacks are registered): destroy() then waits for that
        self.handle.__enter__()

    def __exit__(self, t, v, tb):
        self.handle.__exit__(t, v, tb)

    def is_ready(self, wait_set):
        return self._index is not None and wait_set.is_ready('subscription', self._index)

    def take_data(self):
        if getattr(self, '_removed', False):
            return None
        with self.handle:
            taken = self._taker.take(self._pointer)
        if taken is not None:
            self.callback(*taken)
        return None

    def execute(self, taken_data):
        return _DONE

    def get_num_entities(self):
        from rclpy.waitable import NumberOfEntities
        return NumberOfEntities(1, 0, 0, 0, 0, 0)

    def add_to_wait_set(self, wait_set):
        self._index = wait_set.add_subscription(self.handle)

    # --
    def get_publisher_count(self):
        with self.handle:
            return self.handle.get_publisher_count()

    def destroy(self):
        if getattr(self, '_removed', False):
            return
        try:
            self._node.remove_waitable(self)
        except Exception:            # the node is being destroyed already
            pass
        self.handle.destroy_when_not_in_use()
        # the taker's buffer (1 kB) stays: an executor may still call take_data once
        self._removed = True


# ---------------------------------------------------------------------------- the policy
class _Topic:
    __slots__ = ('name', 'subscription', 'pinned', 'dropped', 'reported', 'pending_report')

    def __init__(self, name):
        self.name = name
        self.subscription = None
        self.pinned = None            # Writer of the graph's own publisher
        self.dropped = 0              # messages of other writers
        self.reported = {}            # gid -> Writer, reported foreign writers
        self.pending_report = {}      # gid -> Writer not yet in the graph (name unknown)


class GuardedInput:
    """The guarded inputs of one node: per topic, the pinned writer, the messages of other
    writers dropped and counted, each foreign writer reported once.

    `policy`: 'reject' (drop and warn) or 'fault' (the same, and `on_foreign` is expected
    to stop the node safely). `on_foreign(topic, writer)` is called once per foreign
    writer of a topic, `writer.node` filled in as soon as the ROS graph names it (within
    `graph_period` of its discovery; a writer never named is reported with its GID only
    after `name_wait` s)."""

    def __init__(self, node, policy='reject', on_foreign=None, graph_period=0.25,
                 name_wait=3.0):
        if policy not in POLICIES:
            raise ValueError("parameter 'foreign_writers': %r is not one of %s"
                             % (policy, ', '.join(POLICIES)))
        from rclpy.clock import Clock, ClockType
        self.node = node
        self.policy = policy
        self.on_foreign = on_foreign
        self.name_wait = name_wait
        self.topics = {}
        self._own = None                   # GIDs of this process's publishers
        self._first_seen = {}
        self.rejected = {}                 # (topic, reason) -> messages refused
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(graph_period, self.check_graph, clock=self._steady)
        self._diagnostics = None
        self._diagnostics_timer = None
        self._dirty = False

    def publish_diagnostics(self, hardware_id, period=0.2):
        """Publish the inputs' status on /diagnostics ('<node>: inputs': the pinned
        writers, dropped, refused and foreign writers; WARN once any) whenever it changed,
        at most every `period` s (steady time). For nodes that have no status of their
        own; the plant adds `diagnostic_values()` to its own."""
        from diagnostic_msgs.msg import DiagnosticArray
        from ompr_kinematics.ros.qos import DIAGNOSTICS_QOS
        self._hardware_id = hardware_id
        self._diagnostics = self.node.create_publisher(DiagnosticArray, '/diagnostics',
                                                       DIAGNOSTICS_QOS)
        self._diagnostics_timer = self.node.create_timer(period, self._publish_if_changed,
                                                         clock=self._steady)

    def _publish_if_changed(self):
        if self._dirty:
            self.publish_status()

    def publish_status(self):
        """Publish the inputs' status now (see publish_diagnostics)."""
        if self._diagnostics is None:
            return
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        self._dirty = False
        status = DiagnosticStatus()
        status.name = '%s: inputs' % self.node.get_name()
        status.hardware_id = self._hardware_id
        problems = self.dropped() + sum(self.rejected.values())
        foreign = len(self.foreign_writers())
        status.level = DiagnosticStatus.WARN if problems or foreign else DiagnosticStatus.OK
        status.message = ('%d message(s) dropped or refused, %d foreign writer(s)'
                          % (problems, foreign)) if problems or foreign else 'ok'
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in
                         self.diagnostic_values()]
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = [status]
        self._diagnostics.publish(msg)

    def refuse(self, topic, reason, text, warn=True):
        """Count a message refused on `topic` (`reason`: 'undecodable', 'invalid',
        'changed', ...) and log `text` (the first 5 per topic and reason, then every
        1000th: a flood does not flood the log). Returns the count."""
        key = (topic, reason)
        count = self.rejected.get(key, 0) + 1
        self.rejected[key] = count
        self._dirty = True
        if count <= 5 or count % 1000 == 0:
            log = self.node.get_logger().warning if warn else self.node.get_logger().error
            log('%s message refused (%s #%d): %s' % (topic, reason, count, text))
        return count

    def foreign_text(self, topic, writer):
        """What a node says about a foreign writer of `topic`."""
        return ('a second publisher on %s: %s (the graph\'s own: %s); its messages are '
                'dropped (foreign_writers: %s)' % (topic, writer, self.topics[topic].pinned,
                                                    self.policy))

    def subscribe(self, msg_type, topic, qos, callback):
        """A guarded raw subscription: `callback(data, writer)` for every message of the
        pinned writer, or of any writer while none is pinned; other writers' messages are
        dropped here."""
        state = self.topics.setdefault(topic, _Topic(topic))
        from rclpy.qos import DurabilityPolicy, QoSProfile
        if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL and qos.depth < 100:
            # a latched topic: every sample of a burst is taken and counted (a depth-1
            # reader history would keep only the last of them)
            qos = QoSProfile(history=qos.history, depth=100, reliability=qos.reliability,
                             durability=qos.durability)

        def on_message(data, gid, state=state):
            pinned = state.pinned
            if pinned is not None and gid != pinned.gid:
                self._drop(state, gid)
                return
            callback(data, pinned if pinned is not None else Writer(gid))
        state.subscription = GuardedSubscription(self.node, msg_type, topic, qos, on_message)
        return state.subscription

    def may_pin(self, topic, writer):
        """Whether `writer` may become the graph's own writer of `topic` (none is pinned
        yet): no publisher of the topic has the graph's node name for it (GRAPH_WRITERS),
        or this one has. A stranger's valid message therefore never pins it while the
        graph's own publisher is there."""
        expected = GRAPH_WRITERS.get(topic)
        if expected is None:
            return True
        names = self._names(topic)
        if not writer.node:
            writer.node = names.get(writer.gid, '')
        named = [gid for gid, name in names.items() if name.rsplit('/', 1)[-1] == expected]
        return not named or writer.gid in named

    def accept(self, topic, writer):
        """Whether the node may take `writer`'s (valid) message on `topic`: the first one
        accepted pins the writer (if `may_pin`); False: a stranger's, counted as refused
        ('stranger') and not to be used."""
        state = self.topics[topic]
        if state.pinned is not None:
            return writer.gid == state.pinned.gid
        if not self.may_pin(topic, writer):
            self.refuse(topic, 'stranger', 'a message of %s while the graph\'s own publisher '
                        '(%s) is there' % (writer, GRAPH_WRITERS.get(topic)))
            return False
        state.pinned = writer
        self.node.get_logger().info('taking %s from %s; any other writer is %s'
                                    % (topic, writer, 'dropped' if self.policy == 'reject'
                                       else 'dropped and a fault'))
        self.check_graph()
        return True

    def pinned(self, topic):
        return self.topics[topic].pinned

    def dropped(self, topic=None):
        """Messages of foreign writers dropped (on `topic`, or on all)."""
        if topic is not None:
            return self.topics[topic].dropped
        return sum(state.dropped for state in self.topics.values())

    def foreign_writers(self):
        """[(topic, Writer)] of every foreign writer reported so far."""
        return [(state.name, writer) for state in self.topics.values()
                for writer in state.reported.values()]

    def diagnostic_values(self):
        """(key, value) pairs for /diagnostics: per topic the pinned writer, the dropped
        messages and each foreign writer."""
        values = [('foreign_writers', self.policy)]
        for state in self.topics.values():
            if state.pinned is not None:
                values.append(('writer.%s' % state.name, str(state.pinned)))
            values.append(('foreign_dropped.%s' % state.name, state.dropped))
            for i, writer in enumerate(state.reported.values()):
                values.append(('foreign_writer.%s.%d' % (state.name, i), str(writer)))
        for (topic, reason), count in sorted(self.rejected.items()):
            values.append(('refused.%s.%s' % (topic, reason), count))
        return values

    # -- internals
    def _drop(self, state, gid):
        state.dropped += 1
        self._dirty = True
        if gid not in state.reported and gid not in state.pending_report:
            self._first_seen.setdefault(gid, time.monotonic())
            writer = Writer(gid, self._names(state.name).get(gid, ''))
            if writer.node:
                self._report(state, writer)
            else:
                state.pending_report[gid] = writer

    def _names(self, topic):
        """{GID bytes: node name} of the topic's publishers in the ROS graph."""
        try:
            infos = self.node.get_publishers_info_by_topic(topic)
        except Exception:                  # the context is shutting down
            return {}
        out = {}
        for info in infos:
            namespace = info.node_namespace.rstrip('/')
            # rmw names an endpoint whose participant's node list has not come yet
            # _NODE_NAME_UNKNOWN_: not a name (the writer is reported once named)
            known = info.node_name and info.node_name != _UNKNOWN_NODE
            out[bytes(info.endpoint_gid[:_GID_SIZE])] = \
                '%s/%s' % (namespace, info.node_name) if known else ''
        return out

    def _report(self, state, writer):
        state.pending_report.pop(writer.gid, None)
        if writer.gid in state.reported:
            return
        state.reported[writer.gid] = writer
        self._dirty = True
        if self.on_foreign is not None:
            self.on_foreign(state.name, writer)

    def check_graph(self):
        """Timer: report the foreign writers of pinned topics that the graph shows, and
        the pending ones once named (or after name_wait s)."""
        now = time.monotonic()
        for state in self.topics.values():
            if state.pinned is None:
                continue
            names = self._names(state.name)
            if not state.pinned.node:
                state.pinned.node = names.get(state.pinned.gid, '')
            for gid, name in names.items():
                if gid == state.pinned.gid or gid in state.reported:
                    continue
                if name:
                    self._report(state, Writer(gid, name))
                elif gid not in state.pending_report:      # in the graph, not named yet
                    self._first_seen.setdefault(gid, now)
                    state.pending_report[gid] = Writer(gid, '')
            for gid, writer in list(state.pending_report.items()):
                if names.get(gid):
                    writer.node = names[gid]
                    self._report(state, writer)
                elif now - self._first_seen.get(gid, now) >= self.name_wait:
                    self._report(state, writer)

    def destroy(self):
        """Publish the last status (it reaches the recorder, stopped after the nodes), then
        remove the subscriptions and timers."""
        if self._diagnostics is not None and self.node.context.ok():
            from rclpy.duration import Duration
            try:
                self.publish_status()
                self._diagnostics.wait_for_all_acked(Duration(seconds=0.5))
            except Exception:                # the context is going down
                pass
        for timer in (self._timer, self._diagnostics_timer):
            if timer is not None:
                self.node.destroy_timer(timer)
        self._timer = self._diagnostics_timer = None
        for state in self.topics.values():
            if state.subscription is not None:
                state.subscription.destroy()
                state.subscription = None


class GuardedNode:
    """Mixin for a Node whose GuardedInput is `self.inputs`: destroy_node destroys the
    inputs first (their last status, subscriptions and timers), then the node.

        class MyNode(GuardedNode, Node): ...
    """

    def destroy_node(self):
        inputs = getattr(self, 'inputs', None)
        if inputs is not None:
            inputs.destroy()
            self.inputs = None
        return super().destroy_node()
