"""TaskSamples -> nav_msgs/Path (the TaskReference converters are
ompr_kinematics.ros.conversions).

The only module of ompr_contour_ctrl outside nodes/ that imports message packages.
nav_msgs/Path needs one PoseStamped per sample (a loop of message constructions, the
orientations computed vectorised): pose k is the reference point of sample k with the
orientation of its Frenet frame R_F = [t n b] (x along the tangent, y along the principal
normal, z along the binormal), stamped start + time[k].
"""

import numpy as np

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from nav_msgs.msg import Path as PathMsg
from std_msgs.msg import Header

from ompr_kinematics.core.samples import TaskSamples

WORLD_FRAME = 'world'


def frame_quaternions(tangent, normal, binormal):
    """Quaternions (N, 4) x, y, z, w of the rotations R_F = [t n b] (vectorised)."""
    r = np.stack([np.asarray(tangent), np.asarray(normal), np.asarray(binormal)], axis=-1)
    m00, m11, m22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    trace = m00 + m11 + m22
    q = np.empty((r.shape[0], 4))
    cases = np.argmax(np.stack([trace, m00, m11, m22], axis=-1), axis=-1)
    for case in range(4):
        sel = cases == case
        if not np.any(sel):
            continue
        m = r[sel]
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + trace[sel])
            q[sel] = np.stack([(m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s,
                               (m[:, 1, 0] - m[:, 0, 1]) / s, 0.25 * s], axis=-1)
        elif case == 1:
            s = 2.0 * np.sqrt(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2])
            q[sel] = np.stack([0.25 * s, (m[:, 0, 1] + m[:, 1, 0]) / s,
                               (m[:, 0, 2] + m[:, 2, 0]) / s, (m[:, 2, 1] - m[:, 1, 2]) / s],
                              axis=-1)
        elif case == 2:
            s = 2.0 * np.sqrt(1.0 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2])
            q[sel] = np.stack([(m[:, 0, 1] + m[:, 1, 0]) / s, 0.25 * s,
                               (m[:, 1, 2] + m[:, 2, 1]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s],
                              axis=-1)
        else:
            s = 2.0 * np.sqrt(1.0 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1])
            q[sel] = np.stack([(m[:, 0, 2] + m[:, 2, 0]) / s, (m[:, 1, 2] + m[:, 2, 1]) / s,
                               0.25 * s, (m[:, 1, 0] - m[:, 0, 1]) / s], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def path_from_samples(samples: TaskSamples, stamp=None, frame_id=WORLD_FRAME) -> PathMsg:
    """nav_msgs/Path with one pose per sample (same points as the TaskReference)."""
    msg = PathMsg()
    msg.header.frame_id = frame_id
    start_ns = 0
    if stamp is not None:
        msg.header.stamp = stamp
        start_ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    stamps_ns = start_ns + np.round(np.asarray(samples.time) * 1e9).astype(np.int64)
    quats = frame_quaternions(samples.tangent, samples.normal, samples.binormal).tolist()
    points = np.asarray(samples.position, dtype=float).tolist()
    poses = []
    for (x, y, z), (qx, qy, qz, qw), ns in zip(points, quats, stamps_ns.tolist()):
        poses.append(PoseStamped(
            header=Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                          frame_id=frame_id),
            pose=Pose(position=Point(x=x, y=y, z=z),
                      orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))))
    msg.poses = poses
    return msg


def path_positions(msg: PathMsg) -> np.ndarray:
    """(N, 3) positions of a nav_msgs/Path."""
    return np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                     for p in msg.poses], dtype=float).reshape(-1, 3)
