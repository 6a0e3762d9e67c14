"""The QoS profiles of the graph's topics (docs/architecture.md, topic table).

    from ompr_kinematics.ros.qos import LATCHED, STREAM
"""

from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile,
                       QoSReliabilityPolicy)

__all__ = ['LATCHED', 'STREAM', 'CLOCK_QOS', 'FAULT_QOS', 'DIAGNOSTICS_QOS', 'VIEWER_INPUT_QOS',
           'VIEWER_QOS']

LATCHED = QoSProfile(depth=1, history=QoSHistoryPolicy.KEEP_LAST,
                     reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
# The per-step streams: a reliable writer can only resend what its history still holds, so
# the history must outlast a reader descheduled for a moment and several 50 ms heartbeats
# of the loopback profile: 1000 samples are 1 s at 1 kHz, 0.37 s at the 2700 steps/s of
# the composed lock-step graph (why 1000, not 100: docs/performance.md).
STREAM = QoSProfile(depth=1000, history=QoSHistoryPolicy.KEEP_LAST,
                    reliability=QoSReliabilityPolicy.RELIABLE,
                    durability=QoSDurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(depth=1, history=QoSHistoryPolicy.KEEP_LAST,
                       reliability=QoSReliabilityPolicy.BEST_EFFORT,
                       durability=QoSDurabilityPolicy.VOLATILE)
FAULT_QOS = QoSProfile(depth=10, history=QoSHistoryPolicy.KEEP_LAST,
                       reliability=QoSReliabilityPolicy.RELIABLE,
                       durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(depth=10, history=QoSHistoryPolicy.KEEP_LAST,
                             reliability=QoSReliabilityPolicy.RELIABLE,
                             durability=QoSDurabilityPolicy.VOLATILE)
# The viewer (marker_publisher): its inputs keep the newest samples only, so a slow viewer
# skips states instead of asking for them again; its scenes are reliable for the recorder.
VIEWER_INPUT_QOS = QoSProfile(depth=1000, history=QoSHistoryPolicy.KEEP_LAST,
                              reliability=QoSReliabilityPolicy.BEST_EFFORT,
                              durability=QoSDurabilityPolicy.VOLATILE)
VIEWER_QOS = QoSProfile(depth=10, history=QoSHistoryPolicy.KEEP_LAST,
                        reliability=QoSReliabilityPolicy.RELIABLE,
                        durability=QoSDurabilityPolicy.VOLATILE)
