"""The topics of the node graph (docs/architecture.md, "Topics of the node graph").

The recorder records all of them by default. For each: the message type, the QoS the
publisher offers (table of architecture.md) and the QoS the recorder requests, chosen to
match every such publisher: reliable where the publisher is reliable, best effort for
/clock (a reliable request would not match rclpy's best-effort clock publisher),
transient local for the latched topics so a recorder started late still gets their last
sample, and keep-all reader histories for the streams so that a busy recorder does not
lose samples it already received (a keep-last history drops its oldest sample without a
word when the capture thread falls behind; the recorder's own queue, `max_queue`, is the
bound then).
"""

import dataclasses

from .bag_metadata import QosProfile

RUN_DESCRIPTION_TOPIC = '/ompr/run_description'


@dataclasses.dataclass(frozen=True)
class GraphTopic:
    name: str
    type: str
    reliability: str          # offered by the publisher: 'reliable' or 'best_effort'
    durability: str           # offered: 'volatile' or 'transient_local'
    depth: int                # publisher history depth (keep last)
    publisher: str

    @property
    def latched(self):
        return self.durability == 'transient_local'

    def request_depth(self):
        """History depth of the recorder's subscription; None: keep all."""
        if self.latched:
            return max(self.depth, 10)
        return None

    def offered_profile(self):
        """The profile the publisher reports through the graph (Fast DDS reports history
        'unknown' / depth 0 and infinite durations for remote endpoints)."""
        return QosProfile(history='unknown', depth=0, reliability=self.reliability,
                          durability=self.durability)


GRAPH_TOPICS = (
    GraphTopic('/ompr/task_reference', 'ompr_msgs/msg/TaskReference', 'reliable',
               'transient_local', 1, 'trajectory_planner'),
    GraphTopic('/ompr/path', 'nav_msgs/msg/Path', 'reliable', 'transient_local', 1,
               'trajectory_planner'),
    GraphTopic('/ompr/joint_reference', 'ompr_msgs/msg/JointReference', 'reliable',
               'transient_local', 1, 'serial_inverse_solver'),
    GraphTopic('/ompr/servo_command', 'ompr_msgs/msg/ServoCommand', 'reliable', 'volatile', 100,
               'contour_controller'),
    GraphTopic('/ompr/contour_error', 'ompr_msgs/msg/ContourError', 'reliable', 'volatile', 100,
               'contour_controller'),
    GraphTopic('/joint_states', 'sensor_msgs/msg/JointState', 'reliable', 'volatile', 100,
               'servo_plant'),
    GraphTopic('/ompr/tool_pose', 'geometry_msgs/msg/PoseStamped', 'reliable', 'volatile', 100,
               'servo_plant'),
    GraphTopic('/ompr/tool_twist', 'geometry_msgs/msg/TwistStamped', 'reliable', 'volatile',
               100, 'servo_plant'),
    GraphTopic('/clock', 'rosgraph_msgs/msg/Clock', 'best_effort', 'volatile', 1,
               'servo_plant'),
    GraphTopic('/ompr/fault', 'ompr_msgs/msg/Fault', 'reliable', 'transient_local', 10,
               'any node'),
    GraphTopic(RUN_DESCRIPTION_TOPIC, 'ompr_msgs/msg/RunDescription', 'reliable',
               'transient_local', 1, 'recorder'),
    GraphTopic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'reliable', 'volatile', 10,
               'servo_plant'),
    # the viewer scene (core.markers) at the viewer rate, off the 1 kHz loop
    GraphTopic('/ompr/markers', 'visualization_msgs/msg/MarkerArray', 'reliable', 'volatile', 10,
               'marker_publisher'),
    GraphTopic('/ompr/velocity_error', 'geometry_msgs/msg/Vector3Stamped', 'reliable',
               'volatile', 10, 'marker_publisher'),
)

GRAPH_TOPICS_BY_NAME = {topic.name: topic for topic in GRAPH_TOPICS}
DEFAULT_TOPIC_NAMES = tuple(topic.name for topic in GRAPH_TOPICS)


def adapt_request(offers):
    """rosbag2's Rosbag2QoS::adapt_request_to_offers for [(reliability, durability)] offers:
    reliable only if every publisher is, transient local only if every publisher is."""
    if not offers:
        return 'reliable', 'volatile'
    reliable = all(r == 'reliable' for r, _ in offers)
    latched = all(d == 'transient_local' for _, d in offers)
    return ('reliable' if reliable else 'best_effort',
            'transient_local' if latched else 'volatile')
