"""Checks of a recorded bag from outside the project: read with the `rosbags` library
(the bag's own message definitions registered), never with the project's reader.

- `velocity_integral_residuals`: the trapezoid integral of /joint_states velocities
  (and of /ompr/tool_twist's linear velocity) over the header stamps against the
  recorded position change, less what the trapezoid rule itself must leave (docs/bags.md);
- `header_stamps`: every header stamp (and /clock's clock) of every message."""

import numpy as np


def _typestore(reader):
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for connection in reader.connections:
        if connection.msgtype.startswith('ompr_msgs/'):
            types.update(get_types_from_msg(connection.msgdef.data, connection.msgtype))
    store.register(types)
    return store


def read_messages(bag, topics=None):
    """[(topic, message)] of a bag directory, decoded by rosbags, in log-time order."""
    from rosbags.rosbag2 import Reader
    out = []
    with Reader(bag) as reader:
        store = _typestore(reader)
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        for connection, _, raw in reader.messages(connections=connections):
            out.append((connection.topic, store.deserialize_cdr(raw, connection.msgtype)))
    return out


def _ns(stamp):
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_stamps(message, found=None):
    """Every header stamp (ns) inside a message, nested ones (a Path's poses, a joint
    reference's task) included, and a /clock message's clock."""
    found = [] if found is None else found
    if hasattr(message, 'header') and hasattr(message.header, 'stamp'):
        found.append(_ns(message.header.stamp))
    if type(message).__name__.endswith('Clock') and hasattr(message, 'clock'):
        found.append(_ns(message.clock))
    for name in getattr(message, '__dataclass_fields__', {}):
        if name == 'header':
            continue
        value = getattr(message, name)
        if hasattr(value, '__dataclass_fields__'):
            header_stamps(value, found)
        elif isinstance(value, list):
            for item in value:
                if hasattr(item, '__dataclass_fields__'):
                    header_stamps(item, found)
    return found


def _by_stamp(samples):
    """(times s, values) sorted by stamp, the first message of each stamp kept."""
    seen = {}
    for stamp, value in samples:
        seen.setdefault(stamp, value)
    stamps = np.array(sorted(seen), dtype=np.int64)
    return stamps * 1e-9, np.array([seen[s] for s in stamps], dtype=float)


def _residuals(t, x, v, period):
    """Per column: |trapezoid of v - (x[-1] - x[0])| minus what the trapezoid rule leaves
    for mean-over-period samples ((T/2) |v[0] - v[-1]|, and |v before - v after| T per
    missing sample), relative to each axis's travel (the tool's: to its largest)."""
    integral = np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)
    change = x[-1] - x[0]
    gaps = np.round(np.diff(t) / period).astype(int) - 1
    allowed = 0.5 * period * np.abs(v[0] - v[-1]) + 1e-12 * (1.0 + np.abs(x).max(axis=0))
    if gaps.any():
        allowed = allowed + period * np.sum(
            gaps[:, None] * np.abs(v[1:] - v[:-1]), axis=0)
    error = np.abs(integral - change)
    travel = np.maximum(np.abs(x - x[0]).max(axis=0), 1e-12)
    if x.shape[1] == 3:             # tool: relative to the largest in-plane travel
        travel[:] = travel.max()
    return error / travel, allowed / travel


def velocity_integral_residuals(bag, period):
    """{'joints': (relative error (5,), relative allowance (5,)), 'tool': (... (3,))} of a
    bag: each /joint_states velocity against the position change it integrates to, and
    the tool twist's linear part against /ompr/tool_pose."""
    joints, poses, twists = [], [], []
    for topic, msg in read_messages(bag, {'/joint_states', '/ompr/tool_pose',
                                          '/ompr/tool_twist'}):
        stamp = _ns(msg.header.stamp)
        if topic == '/joint_states':
            joints.append((stamp, np.concatenate([msg.position, msg.velocity])))
        elif topic == '/ompr/tool_pose':
            p = msg.pose.position
            poses.append((stamp, (p.x, p.y, p.z)))
        else:
            v = msg.twist.linear
            twists.append((stamp, (v.x, v.y, v.z)))
    t, js = _by_stamp(joints)
    out = {'joints': _residuals(t, js[:, :5], js[:, 5:], period)}
    tp, pose = _by_stamp(poses)
    tt, twist = _by_stamp(twists)
    common, ip, it = np.intersect1d(tp, tt, return_indices=True)
    out['tool'] = _residuals(common, pose[ip], twist[it], period)
    return out
