"""bag_tool export: one CSV file per topic of a bag, every topic it holds.

Each message is decoded with rclpy's CDR deserializer into the installed message type
its channel's schema names (`pkg/msg/Name`), so any topic of the bag is exported, not
only the graph's. The layouts:
- a row per message: `log_time_ns`, then the message's fields flattened (`header.stamp.sec`,
  `position[2]`, ...); the columns are the first message's (a topic without messages gets
  a file with the columns of a default message and no rows);
- `/ompr/task_reference`, `/ompr/joint_reference` (the last message): a row per sample of
  the trajectory (`time`, `position.x`, ..., `velocity.ups1`, ...);
- `nav_msgs/msg/Path` (the last message, e.g. /ompr/path): a row per pose;
- `visualization_msgs/msg/MarkerArray` (/ompr/markers): a row per marker of every message
  (`log_time_ns`, stamp, frame, ns, id, type, action, pose, scale, colour, then its points
  and per-point colours as JSON lists `[[x, y, z], ...]`, `[[r, g, b, a], ...]`, whose
  lengths vary from marker to marker);
- `diagnostic_msgs/msg/DiagnosticArray` (/diagnostics): a row per key/value of every
  status of every message (`log_time_ns`, stamp, status name, level, message,
  hardware_id, key, value), so statuses with different keys fit one table.
Files are named after the topic (`/ompr/tool_pose` -> `ompr__tool_pose.csv`).
"""

import contextlib
import csv
import importlib
import os

import numpy as np

_NS = 1_000_000_000


class ExportError(RuntimeError):
    """A bag or topic that cannot be exported (the message names it)."""


def export_arguments(parser):
    parser.add_argument('bag', help='bag directory (or its .mcap file)')
    parser.add_argument('--out', required=True, help='directory for one CSV per topic')
    parser.add_argument('--topics', nargs='*',
                        help='topics to export (default: every topic of the bag)')


def csv_name(out, topic):
    return os.path.join(out, topic.strip('/').replace('/', '__') + '.csv')


def message_class(type_name):
    """The installed message class of 'pkg/msg/Name' (ExportError if not installed)."""
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ExportError('message type %r is not of the form pkg/msg/Name' % type_name)
    try:
        return getattr(importlib.import_module('%s.msg' % parts[0]), parts[2])
    except (ImportError, AttributeError):
        raise ExportError('message type %s is not installed (source the workspace that '
                          'builds it)' % type_name) from None


def bag_topics(path):
    """{topic: type name} of the channels in the MCAP file's summary (None without one)."""
    from mcap.reader import make_reader
    try:
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
    except Exception as error:  # the mcap reader raises several exception types
        raise ExportError('cannot read %s: %s' % (path, error)) from None
    if summary is None:
        return None
    return {channel.topic: summary.schemas[channel.schema_id].name
            for channel in summary.channels.values() if channel.schema_id in summary.schemas}


def flatten(prefix, value, row):
    """The fields of a message (recursively) into `row` under dotted / indexed names."""
    if hasattr(value, 'get_fields_and_field_types'):
        for name in value.get_fields_and_field_types():
            flatten('%s.%s' % (prefix, name) if prefix else name, getattr(value, name), row)
    elif isinstance(value, (str, bytes, bool, int, float)):
        row[prefix] = value
    else:
        items = list(value)
        if items and hasattr(items[0], 'get_fields_and_field_types'):
            for i, item in enumerate(items):
                flatten('%s[%d]' % (prefix, i), item, row)
        else:
            for i, item in enumerate(items):
                row['%s[%d]' % (prefix, i)] = item.item() if hasattr(item, 'item') else item


def _stamp(header):
    return header.stamp.sec * _NS + header.stamp.nanosec


def _diagnostic_rows(log_time, message):
    for status in message.status:
        base = {'log_time_ns': log_time, 'stamp_ns': _stamp(message.header),
                'name': status.name, 'level': int.from_bytes(status.level, 'little')
                if isinstance(status.level, bytes) else int(status.level),
                'message': status.message, 'hardware_id': status.hardware_id}
        for item in status.values or [None]:
            row = dict(base)
            row['key'], row['value'] = (item.key, item.value) if item is not None else ('', '')
            yield row


def _pose_rows(message):
    for index, pose in enumerate(message.poses):
        p, q = pose.pose.position, pose.pose.orientation
        yield {'index': index, 'stamp_ns': _stamp(pose.header), 'frame_id': pose.header.frame_id,
               'position.x': p.x, 'position.y': p.y, 'position.z': p.z,
               'orientation.x': q.x, 'orientation.y': q.y, 'orientation.z': q.z,
               'orientation.w': q.w}


def _marker_rows(log_time, message):
    import json
    for marker in message.markers:
        p, q, c = marker.pose.position, marker.pose.orientation, marker.color
        yield {'log_time_ns': log_time, 'stamp_ns': _stamp(marker.header),
               'frame_id': marker.header.frame_id, 'ns': marker.ns, 'id': marker.id,
               'type': marker.type, 'action': marker.action,
               'position.x': p.x, 'position.y': p.y, 'position.z': p.z,
               'orientation.x': q.x, 'orientation.y': q.y, 'orientation.z': q.z,
               'orientation.w': q.w, 'scale.x': marker.scale.x, 'scale.y': marker.scale.y,
               'scale.z': marker.scale.z, 'color.r': c.r, 'color.g': c.g, 'color.b': c.b,
               'color.a': c.a, 'text': marker.text,
               'points': json.dumps([[v.x, v.y, v.z] for v in marker.points]),
               'colors': json.dumps([[v.r, v.g, v.b, v.a] for v in marker.colors])}


def _sample_rows(samples, names):
    """Per-sample rows of a reference trajectory (TaskSamples/JointSamples)."""
    for k in range(samples.sample_count):
        row = {'time': float(samples.time[k])}
        for field, labels in names:
            values = np.atleast_1d(getattr(samples, field)[k])
            for label, value in zip(labels, values):
                row['%s.%s' % (field, label)] = float(value)
        yield row


def _reference_layouts():
    """{topic: (rows of its last message)} of the trajectory references."""
    from ompr_kinematics.ros.conversions import msg_to_joint_samples, msg_to_task_samples
    from ompr_kinematics.core.robot_model import AXIS_NAMES
    xyz = ('x', 'y', 'z')
    task = [(f, xyz) for f in ('position', 'velocity', 'acceleration', 'tangent', 'normal',
                               'binormal', 'surface_normal')] + [('curvature_radius', ('m',))]
    joint = [(f, AXIS_NAMES) for f in ('position', 'velocity', 'acceleration')]
    joint += [('platform_position', xyz), ('up_length', ('m',)), ('jacobian_condition', ('1',))]
    return {'/ompr/task_reference': lambda m: _sample_rows(msg_to_task_samples(m), task),
            '/ompr/joint_reference': lambda m: _sample_rows(msg_to_joint_samples(m), joint)}


def _columns(type_name):
    """The CSV columns of a topic without messages: those of a default message."""
    row = {'log_time_ns': 0}
    flatten('', message_class(type_name)(), row)
    return list(row)


class _Tables:
    """The open CSV files, one per topic; columns from each file's first row."""

    def __init__(self, out, files):
        self.out, self.files = out, files
        self.writers, self.counts = {}, {}

    def write(self, topic, rows, log_time=None):
        for row in rows:
            writer = self.writers.get(topic)
            if writer is None:
                stream = self.files.enter_context(open(csv_name(self.out, topic), 'w',
                                                       newline='', encoding='utf-8'))
                writer = self.writers[topic] = csv.DictWriter(stream, fieldnames=list(row))
                writer.writeheader()
                self.counts[topic] = 0
            try:
                writer.writerow(row)
            except ValueError:
                extra = [key for key in row if key not in writer.fieldnames]
                raise ExportError('%s: the message at log time %s ns has fields the first '
                                  "one has not (%s); the CSV columns are the first message's"
                                  % (topic, log_time, ', '.join(extra[:5]))) from None
            self.counts[topic] += 1

    def write_empty(self, topic, type_name):
        """A header-only file for a topic the bag holds no message of."""
        with open(csv_name(self.out, topic), 'w', newline='', encoding='utf-8') as stream:
            csv.writer(stream).writerow(_columns(type_name))
        self.counts[topic] = 0


def export_bag(bag, out, topics=None, skipped_out=None):
    """Write one CSV per topic of `bag` (all, or `topics`) into `out`, reading the bag once
    in log-time order; returns {topic: rows written}. ExportError naming the problem.
    Messages that do not decode as their topic's type are skipped, counted per topic in
    `skipped_out` (a dict) when given."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from ompr_experiments.bag_reader import BagReadError, mcap_file
    try:
        path = mcap_file(bag)
    except BagReadError as error:
        raise ExportError(str(error)) from None
    known = bag_topics(path)
    wanted = set(topics) if topics else None
    if wanted and known is not None and wanted - set(known):
        raise ExportError('the bag has no topic %s (its topics: %s)'
                          % (', '.join(sorted(wanted - set(known))), ', '.join(sorted(known))))
    os.makedirs(out, exist_ok=True)
    references = _reference_layouts()
    last = {}                                  # topic -> its last message (one-off layouts)
    classes = {}
    skipped = {}                               # topic -> undecodable messages left out
    with contextlib.ExitStack() as files:
        tables = _Tables(out, files)
        try:
            stream = files.enter_context(open(path, 'rb'))
            for schema, channel, record in make_reader(stream).iter_messages(
                    topics=sorted(wanted) if wanted else None, log_time_order=True):
                topic = channel.topic
                type_name = schema.name if schema is not None else ''
                if topic not in classes:
                    classes[topic] = (type_name, message_class(type_name))
                try:
                    message = deserialize_message(record.data, classes[topic][1])
                except Exception:              # bytes that are no message of the topic's type
                    skipped[topic] = skipped.get(topic, 0) + 1
                    continue
                if topic in references or type_name == 'nav_msgs/msg/Path':
                    last[topic] = message
                elif type_name == 'visualization_msgs/msg/MarkerArray':
                    tables.write(topic, _marker_rows(record.log_time, message),
                                 record.log_time)
                elif type_name == 'diagnostic_msgs/msg/DiagnosticArray':
                    tables.write(topic, _diagnostic_rows(record.log_time, message),
                                 record.log_time)
                else:
                    row = {'log_time_ns': record.log_time}
                    flatten('', message, row)
                    tables.write(topic, [row], record.log_time)
        except ExportError as error:
            raise ExportError('%s (the CSV files in %s are incomplete)' % (error, out)) from None
        except Exception as error:  # the mcap reader raises many types
            from ompr_experiments.core.repair import mcap_is_complete
            advice = '' if mcap_is_complete(path) else \
                'the file has no MCAP summary: a killed recording? try `bag_tool repair`; '
            raise ExportError('cannot read %s: %s (%sthe CSV files in %s are incomplete)'
                              % (path, error, advice, out)) from None
        for topic, message in last.items():
            rows = references[topic](message) if topic in references else _pose_rows(message)
            tables.write(topic, rows)
        for topic, type_name in sorted((known or {}).items()):
            if topic not in tables.counts and (wanted is None or topic in wanted):
                tables.write_empty(topic, type_name)
    missing = sorted((wanted or set()) - set(tables.counts))
    if missing:
        raise ExportError('the bag has no message on %s' % ', '.join(missing))
    if skipped_out is not None:
        skipped_out.update(skipped)
    return tables.counts


def export(args):
    import sys
    skipped = {}
    try:
        counts = export_bag(args.bag, args.out, args.topics, skipped_out=skipped)
    except ExportError as error:
        print('bag_tool export: error: %s' % error, file=sys.stderr)
        return 1
    for topic in sorted(counts):
        print('%s: %d rows -> %s' % (topic, counts[topic], csv_name(args.out, topic)))
    for topic, count in sorted(skipped.items()):
        print('bag_tool export: warning: %s: %d undecodable message(s) skipped (not of the '
              "topic's type)" % (topic, count), file=sys.stderr)
    return 0
