"""The recorder's streams (ROS adapter: rclpy, no node): one recorded topic each, its
message class, the QoS it requests, the profile its publishers offer (as rosbag2 writes
it into metadata.yaml), and the raw subscription the capture thread takes from.

The QoS choice follows rosbag2's (recorded_topics: the request of a graph topic; for a
topic discovered later, `adapt_request` of the offers of its publishers).
"""

import contextlib
import importlib

from rclpy.event_handler import QoSSubscriptionEventType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.core import schema as schema_mod
from ompr_experiments.core.recorded_topics import adapt_request
from ompr_experiments.core.recording import RecorderError

__all__ = ['Stream', 'message_class', 'offered_profile', 'request_qos', 'graph_stream',
           'discovered_stream', 'open_raw_subscription', 'take_available', 'teardown_stream']


def message_class(type_name):
    """The rclpy message class of 'pkg/msg/Name'; RecorderError if it is not importable."""
    package, namespace, name = schema_mod.split_type_name(type_name)
    try:
        module = importlib.import_module('%s.%s' % (package, namespace))
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise RecorderError("message type %s is not importable (is its package built and "
                            "sourced?)" % type_name) from None


def _duration_pair(duration):
    nanoseconds = int(duration.nanoseconds)
    return nanoseconds // 10 ** 9, nanoseconds % 10 ** 9


def offered_profile(qos):
    """bag_metadata.QosProfile of an rclpy QoSProfile (as rosbag2 serializes rmw profiles)."""
    return bm.QosProfile(
        history=qos.history.name.lower(), depth=int(qos.depth),
        reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
        deadline=_duration_pair(qos.deadline), lifespan=_duration_pair(qos.lifespan),
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration=_duration_pair(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))


def request_qos(reliability, durability, depth):
    """The recorder's subscription QoS; depth None: keep all (recorded_topics)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if depth is None else HistoryPolicy.KEEP_LAST,
        depth=depth or 0,
        reliability=(ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


class Stream:
    """One recorded topic: its subscription and what the bag needs to know about it."""

    __slots__ = ('name', 'type', 'msg_class', 'request', 'expected_offer', 'handle',
                 'subscription', 'pointer', 'received', 'registered', 'lost_event', 'lost')

    def __init__(self, name, type_name, msg_class, request, expected_offer):
        self.name = name
        self.type = type_name
        self.msg_class = msg_class
        self.request = request
        self.expected_offer = expected_offer
        self.handle = None           # rclpy C subscription (capture thread mode)
        self.subscription = None     # rclpy Subscription (executor mode)
        self.pointer = None
        self.received = 0
        self.registered = False
        self.lost_event = None       # rcl message-lost event of `handle` (capture thread)
        self.lost = 0                # messages the middleware reports lost to this reader


def graph_stream(name, known):
    """The Stream of a topic of the graph's table (recorded_topics.GraphTopic `known`)."""
    request = request_qos(known.reliability, known.durability, known.request_depth())
    return Stream(name, known.type, message_class(known.type), request,
                  known.offered_profile())


def discovered_stream(name, infos):
    """The Stream of a topic outside the table, from its publishers' endpoint infos: the
    type of the first, a request every offer matches (keep all)."""
    type_name = schema_mod.normalize_type_name(infos[0].topic_type)
    request = adapt_request([(offered_profile(i.qos_profile).reliability,
                              offered_profile(i.qos_profile).durability) for i in infos])
    return Stream(name, type_name, message_class(type_name),
                  request_qos(request[0], request[1], None), None)


def open_raw_subscription(node, stream):
    """Create `stream`'s subscription on `node` (it shows in the graph as the node's) but
    not through create_subscription: no executor ever takes its messages, the capture
    thread does; with it the middleware's message-lost event where the rmw has one."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.type_support import check_is_valid_msg_type
    check_is_valid_msg_type(stream.msg_class)
    with node.handle:
        stream.handle = _rclpy.Subscription(node.handle, stream.msg_class, stream.name,
                                            stream.request.get_c_qos_profile())
    stream.pointer = stream.handle.pointer
    try:        # DDS's sample-lost status: what never reached this reader
        stream.lost_event = _rclpy.EventHandle(
            stream.handle, QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST)
    except Exception:                   # an rmw without the event
        stream.lost_event = None


def take_available(stream, enqueue, limit=10000):
    """Take what `stream`'s raw subscription holds (at most `limit` messages), passing
    each (stream, serialized bytes, message info) to `enqueue`."""
    take = stream.handle.take_message
    msg_class = stream.msg_class
    for _ in range(limit):
        taken = take(msg_class, True)
        if taken is None:
            break
        enqueue(stream, taken[0], taken[1])


def teardown_stream(node, stream):
    """Destroy `stream`'s subscription, raw or rclpy's, and its lost event."""
    if stream.lost_event is not None:
        with contextlib.suppress(Exception):
            stream.lost_event.destroy_when_not_in_use()
        stream.lost_event = None
    if stream.handle is not None:
        with contextlib.suppress(Exception):
            stream.handle.destroy_when_not_in_use()
        stream.handle = None
    if stream.subscription is not None:
        with contextlib.suppress(Exception):
            node.destroy_subscription(stream.subscription)
        stream.subscription = None
