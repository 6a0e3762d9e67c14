"""`bag_tool annotate`: a copy of a recorded bag with the viewer scene added.

    ros2 run ompr_experiments bag_tool annotate BAG --out NEW [--rate HZ] [--error-gain G]

The source is only read. The new bag (core.bag_writer: rosbag2 Jazzy MCAP directory) holds
every message of the source unchanged, in the source's file order, with its channel's
schema text, QoS profiles and type hash, its log and publish times and its sequence
number, plus /ompr/markers and /ompr/velocity_error of core.markers: one of each per
viewer period, stamped with the joint state they draw and written right after it at its
log time, as the marker_publisher node does during a run. The scene is drawn from the
recorded joint states and contour errors (bag_reader.read_run, first occurrence of each
stamp) with the robot of the run: the robot text the run description holds, else
`robot_file`, else the default robot. metadata.yaml keeps the source's custom data, plus
`annotated_from` and `annotated_by`.
"""

import os
import struct

import yaml
from mcap.reader import NonSeekingReader, make_reader

from ompr_experiments.bag_reader import BagReadError, mcap_file, read_messages, read_run
from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.core.bag_writer import BagWriter
from ompr_experiments.core.marker_cdr import encode_marker_array
from ompr_experiments.core.markers import (MARKER_TOPIC, VELOCITY_ERROR_TOPIC, MarkerOptions,
                                           draw_run, vector3_stamped)
from ompr_experiments.core import message_codec
from ompr_experiments.core.recorded_topics import GRAPH_TOPICS_BY_NAME
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import RobotConfigError, load_robot, robot_from_dict

SCENE_TOPICS = (MARKER_TOPIC, VELOCITY_ERROR_TOPIC)
NS = 1_000_000_000


class AnnotateError(RuntimeError):
    """The bag cannot be annotated as asked (the message says why)."""


def _robot(bag, robot_file):
    """(OmprRobot, where it came from) for the bag's run."""
    if robot_file:
        try:
            return OmprRobot(load_robot(robot_file)), robot_file
        except RobotConfigError as error:
            raise AnnotateError(str(error)) from None
    descriptions = read_messages(bag, ['/ompr/run_description'])['/ompr/run_description']
    text = descriptions[-1][1].robot_yaml if descriptions else ''
    if text:
        where = 'the robot_yaml of the run description in %s' % bag
        try:
            return OmprRobot(robot_from_dict(yaml.safe_load(text), where)), where
        except (RobotConfigError, yaml.YAMLError) as error:
            raise AnnotateError('%s (use --robot FILE)' % error) from None
    return OmprRobot(), 'the default robot (the bag records no robot description)'


def _scene(bag, robot, options):
    """{joint state stamp ns: (MarkerArray CDR, Vector3Stamped CDR or None)}."""
    data = read_run(bag)
    stamps = [int(round(t * NS)) for t in data.time]
    error_stamps = [int(round(t * NS)) for t in data.error_time]
    scene = {}
    for _, stamp, markers, velocity_error in draw_run(
            robot, stamps, data.position, data.velocity, error_stamps, data.error_world,
            data.error_magnitude, data.task, options):
        velocity = None if velocity_error is None else message_codec.encode(
            GRAPH_TOPICS_BY_NAME[VELOCITY_ERROR_TOPIC].type,
            vector3_stamped(stamp, velocity_error))
        scene[stamp] = (encode_marker_array(markers), velocity)
    return scene


def _check_paths(source, out):
    source_dir = os.path.abspath(source if os.path.isdir(source) else os.path.dirname(source))
    out = os.path.abspath(out)
    if out == source_dir or out.startswith(source_dir + os.sep):
        raise AnnotateError('--out %s is inside the source bag %s: choose a directory outside '
                            'it (the source is left untouched)' % (out, source_dir))


def _source_metadata(source):
    path = os.path.join(source, bm.METADATA_FILENAME) if os.path.isdir(source) else None
    if path is None or not os.path.isfile(path):
        return None
    with open(path, encoding='utf-8') as stream:
        return bm.BagMetadata.from_yaml(stream.read(), path)


def annotate_bag(source, out, options=None, robot_file=None, force=False):
    """Write `out`: the bag `source` plus its viewer scene (module docstring).

    Returns (BagMetadata of the new bag, number of marker arrays, where the robot came
    from). Raises AnnotateError (or BagReadError) before writing anything when the source
    cannot be annotated: it is no OMPR run, already has the scene topics (unless `force`:
    they are then replaced), or `out` is inside it.
    """
    options = options or MarkerOptions()
    _check_paths(source, out)
    path = mcap_file(source)
    metadata = _source_metadata(source)
    summary = _summary(path)
    present = sorted({c.topic for c in summary.channels.values()} & set(SCENE_TOPICS))
    if present and not force:
        raise AnnotateError('%s already has %s: use --force to draw them anew'
                            % (source, ', '.join(present)))
    robot, robot_source = _robot(source, robot_file)
    scene = _scene(source, robot, options)
    custom = dict((metadata.custom_data or {}) if metadata else {})
    custom.update({'annotated_from': os.path.abspath(source),
                   'annotated_by': 'ompr_experiments bag_tool annotate'})
    writer = BagWriter(out, custom_data=custom,
                       ros_distro=metadata.ros_distro if metadata else bm.ROS_DISTRO)
    try:
        _add_topics(writer, summary)
        with open(path, 'rb') as stream:
            drawn = _copy(NonSeekingReader(stream), writer, scene)
    except Exception as error:        # the mcap reader raises several exception types
        writer.abort()
        raise BagReadError('cannot read %s: %s' % (path, error)) from None
    return writer.close(), drawn, robot_source


def _summary(path):
    try:
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
    except Exception as error:        # the mcap reader raises several exception types
        raise BagReadError('cannot read %s: %s' % (path, error)) from None
    if summary is None:
        raise AnnotateError('%s has no MCAP summary (a killed recording? run `bag_tool '
                            'repair` first)' % path)
    return summary


def _add_topics(writer, summary):
    """The source's topics (channel order: schema text, encodings, QoS and type hash of
    each channel), then the scene's."""
    for channel_id in sorted(summary.channels):
        channel = summary.channels[channel_id]
        if channel.topic in SCENE_TOPICS:
            continue                                   # replaced (force): drawn anew
        schema = summary.schemas[channel.schema_id]
        profiles = bm.qos_profiles_from_yaml(channel.metadata.get('offered_qos_profiles',
                                                                  '[]'))
        writer.add_topic(channel.topic, schema.name, profiles,
                         channel.metadata.get('topic_type_hash', ''),
                         serialization_format=channel.message_encoding,
                         schema_text=schema.data.decode('utf-8'),
                         schema_encoding=schema.encoding)
    for name in SCENE_TOPICS:
        info = GRAPH_TOPICS_BY_NAME[name]
        writer.add_topic(name, info.type, [info.offered_profile()])


def _stamp_ns(data):
    """Header stamp (ns) of CDR bytes of a stamped message (either byte order)."""
    sec, nanosec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, 4)
    return sec * NS + nanosec


def _copy(reader, writer, scene):
    """Copy every message of `reader` into `writer` (same topics, times and sequence
    numbers), the scene right after the joint state each array draws (the first
    occurrence of its stamp). Returns the number of arrays written."""
    written = set()
    for _, channel, message in reader.iter_messages():
        if channel.topic in SCENE_TOPICS:
            continue
        writer.write(channel.topic, message.data, message.log_time, message.publish_time,
                     message.sequence)
        if channel.topic != '/joint_states' or len(message.data) < 12:
            continue
        stamp = _stamp_ns(message.data)
        if stamp in scene and stamp not in written:
            written.add(stamp)
            markers, velocity = scene[stamp]
            writer.write(MARKER_TOPIC, markers, message.log_time, message.log_time)
            if velocity is not None:
                writer.write(VELOCITY_ERROR_TOPIC, velocity, message.log_time,
                             message.log_time)
    return len(written)
