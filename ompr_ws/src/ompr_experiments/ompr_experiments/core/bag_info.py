"""`ros2 bag info` of ROS 2 Jazzy, reproduced from metadata.yaml without rosbag2.

Sources checked (ros2/rosbag2 jazzy, 0.26.x):
- `ros2bag/ros2bag/verb/info.py` and `rosbag2_py/src/rosbag2_py/_info.cpp`: the verb prints
  `format_bag_meta_data(metadata)` followed by a newline; options -t/--topic-name (names
  only, service event topics left out), --sort {name,type,count} (default name; 0.26.6+);
- `rosbag2_py/src/rosbag2_py/format_bag_metadata.cpp`: the layout below (a leading empty
  line, 19-column labels, ``%b %e %Y`` local dates, 9-digit nanoseconds, 1024-based sizes
  with one decimal, topics sorted by the sort key, service event topics listed under
  "Service:" / "Service information:"; Jazzy says ``Service:``, later distros ``Services:``);
- `rosbag2_cpp/src/rosbag2_cpp/info.cpp` and `rosbag2_storage/.../metadata_io.cpp`:
  a directory is read through metadata.yaml only ("Could not find metadata in bag
  directory ..." without it, "Exception on parsing info file: ..." when it does not
  parse); Bag size is the size of the regular files directly in the bag directory
  (rcutils_calculate_directory_size); a single .mcap file is read through its summary.
- `rosbag2_cpp/src/rosbag2_cpp/service_utils.cpp`: what a service event topic is.
"""

import os
import time

from . import bag_metadata as bm

SORT_METHODS = ('name', 'type', 'count')
_INDENT = 19
_MONTHS = ('Jan', 'Feb', 'Mar', 'Apr', 'May', 'Jun', 'Jul', 'Aug', 'Sep', 'Oct', 'Nov', 'Dec')
_SERVICE_EVENT_POSTFIX = '/_service_event'


class BagInfoError(RuntimeError):
    """The bag cannot be described (missing path, no metadata, unreadable metadata)."""


# --------------------------------------------------------------------------- reading
def read_metadata(bag_path):
    """The BagMetadata of a bag directory (metadata.yaml) or of one .mcap file, bag_size set."""
    path = os.fspath(bag_path)
    if not os.path.exists(path):
        raise BagInfoError('Bag path %s does not exist.' % path)
    if os.path.isdir(path):
        metadata_file = os.path.join(path, bm.METADATA_FILENAME)
        if not os.path.isfile(metadata_file):
            hint = ''
            if os.path.isfile(os.path.join(path, bm.SNAPSHOT_FILENAME)):
                hint = (' (it holds %s: a recording still running, or killed: '
                        '`bag_tool repair %s` finishes it)' % (bm.SNAPSHOT_FILENAME, path))
            raise BagInfoError('Could not find metadata in bag directory %s%s' % (path, hint))
        try:
            with open(metadata_file, encoding='utf-8') as stream:
                text = stream.read()
        except (OSError, UnicodeDecodeError) as error:
            raise BagInfoError('Exception on parsing info file: %s: %s'
                               % (metadata_file, error)) from None
        try:
            metadata = bm.BagMetadata.from_yaml(text, metadata_file)
        except bm.MetadataError as error:
            raise BagInfoError('Exception on parsing info file: %s' % error) from None
        metadata.bag_size = bm.directory_size(path)
        return metadata
    return read_mcap_file_metadata(path)


def read_mcap_file_metadata(path):
    """BagMetadata of a single MCAP file from its summary (what rosbag2's MCAP plugin does)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    try:
        with open(path, 'rb') as stream:
            reader = make_reader(stream)
            header = reader.get_header()
            summary = reader.get_summary()
            records = list(reader.iter_metadata()) if summary is not None else []
    except (McapError, OSError, ValueError, EOFError) as error:
        raise BagInfoError('No plugin detected that could open file %s (%s)' % (path, error)) \
            from None
    if summary is None or summary.statistics is None:
        raise BagInfoError('No plugin detected that could open file %s (no MCAP summary: '
                           'a killed recording? see `bag_tool repair`)' % path)
    if header.profile != 'ros2':
        raise BagInfoError("%s: MCAP profile is '%s', not 'ros2'" % (path, header.profile))
    metadata = bm.BagMetadata(ros_distro='')
    for record in records:
        if record.name == 'rosbag2':
            serialized = record.metadata.get('serialized_metadata', '')
            if serialized:
                try:
                    stored = bm.BagMetadata.from_serialized(serialized)
                    metadata.version = stored.version
                    metadata.ros_distro = stored.ros_distro
                    metadata.custom_data = stored.custom_data
                except bm.MetadataError:
                    pass
            metadata.ros_distro = record.metadata.get('ROS_DISTRO', metadata.ros_distro)
    stats = summary.statistics
    metadata.message_count = stats.message_count
    metadata.starting_time_ns = stats.message_start_time
    metadata.duration_ns = stats.message_end_time - stats.message_start_time
    metadata.relative_file_paths = [path]
    metadata.bag_size = os.path.getsize(path)
    for channel_id, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        try:
            qos = bm.qos_profiles_from_yaml(channel.metadata.get('offered_qos_profiles', ''))
        except bm.MetadataError:
            qos = []
        metadata.topics.append(bm.TopicInformation(
            name=channel.topic, type=schema.name if schema else '',
            serialization_format=channel.message_encoding, offered_qos_profiles=qos,
            type_description_hash=channel.metadata.get('topic_type_hash', ''),
            message_count=stats.channel_message_counts.get(channel_id, 0)))
    return metadata


# --------------------------------------------------------------------------- formatting
def _trunc_div(value, divisor):
    quotient = abs(value) // divisor
    return quotient if value >= 0 else -quotient


def format_duration(nanoseconds):
    """rosbag2's format_duration: {'date', 'time', 'time_in_sec'} in local time."""
    seconds = _trunc_div(int(nanoseconds), 10 ** 9)
    fraction = '%09d' % (int(nanoseconds) - seconds * 10 ** 9)
    try:
        tm = time.localtime(seconds)
        date = '%s %2d %d' % (_MONTHS[tm.tm_mon - 1], tm.tm_mday, tm.tm_year)
        clock = '%02d:%02d:%02d.%s' % (tm.tm_hour, tm.tm_min, tm.tm_sec, fraction)
    except (OverflowError, OSError, ValueError):
        date, clock = '', '.' + fraction
    return {'date': date, 'time': clock, 'time_in_sec': '%d.%s' % (seconds, fraction)}


def format_time_point(nanoseconds):
    formatted = format_duration(nanoseconds)
    return '%s %s (%s)' % (formatted['date'], formatted['time'], formatted['time_in_sec'])


def format_file_size(size):
    """1024-based, one decimal except for bytes (rosbag2's format_file_size)."""
    value = float(size)
    units = ('B', 'KiB', 'MiB', 'GiB', 'TiB')
    index = 0
    while value >= 1024 and index < 4:
        value /= 1024
        index += 1
    return ('%.0f %s' if index == 0 else '%.1f %s') % (value, units[index])


def is_service_event_topic(name, type_name):
    return (len(name) > len(_SERVICE_EVENT_POSTFIX) and name.endswith(_SERVICE_EVENT_POSTFIX)
            and len(type_name) > len('_Event') and '/srv/' in type_name
            and type_name.endswith('_Event'))


def _sorted(items, sort, name, type_name, count):
    if sort not in SORT_METHODS:
        raise BagInfoError('Enum value match for "%s" string is not found.' % sort)
    key = {'name': name, 'type': type_name, 'count': count}[sort]
    return sorted(items, key=key)


def _sorted_topics(metadata, sort):
    return _sorted(metadata.topics, sort, lambda t: t.name.encode(), lambda t: t.type.encode(),
                   lambda t: t.message_count)


def format_bag_info(metadata, sort='name'):
    """Exactly what `ros2 bag info` (Jazzy) prints for `metadata`, without the final newline."""
    lines = ['']
    paths = list(metadata.relative_file_paths)
    pad = ' ' * _INDENT
    lines.append('Files:             ' + (paths[0] if paths else ''))
    lines.extend(pad + p for p in paths[1:])
    lines.append('Bag size:          ' + format_file_size(metadata.bag_size))
    lines.append('Storage id:        ' + metadata.storage_identifier)
    lines.append('ROS Distro:        ' + (metadata.ros_distro or 'unknown'))
    lines.append('Duration:          %ss' % format_duration(metadata.duration_ns)['time_in_sec'])
    lines.append('Start:             ' + format_time_point(metadata.starting_time_ns))
    lines.append('End:               ' + format_time_point(metadata.starting_time_ns
                                                           + metadata.duration_ns))
    services = [t for t in metadata.topics if is_service_event_topic(t.name, t.type)]
    lines.append('Messages:          %d'
                 % (metadata.message_count - sum(s.message_count for s in services)))
    topics = [t for t in _sorted_topics(metadata, sort)
              if not is_service_event_topic(t.name, t.type)]
    topic_lines = ['Topic: %s | Type: %s | Count: %d | Serialization Format: %s'
                   % (t.name, t.type, t.message_count, t.serialization_format) for t in topics]
    lines.append('Topic information: ' + (topic_lines[0] if topic_lines else ''))
    lines.extend(pad + line for line in topic_lines[1:])
    lines.append('Service:           %d' % len(services))
    text = '\n'.join(lines) + '\n' + 'Service information: '
    if services:
        entries = [(t.name[:-len(_SERVICE_EVENT_POSTFIX)], t.type[:-len('_Event')],
                    t.message_count, t.serialization_format) for t in services]
        entries = _sorted(entries, sort, lambda e: e[0].encode(), lambda e: e[1].encode(),
                          lambda e: e[2])
        service_lines = ['Service: %s | Type: %s | Event Count: %d | Serialization Format: %s'
                         % entry for entry in entries]
        text += service_lines[0] + '\n'
        text += ''.join(' ' * (_INDENT + 2) + line + '\n' for line in service_lines[1:])
    return text


def format_topic_names(metadata, sort='name'):
    """`ros2 bag info -t`: one topic name per line (service event topics left out)."""
    return '\n'.join(t.name for t in _sorted_topics(metadata, sort)
                     if not is_service_event_topic(t.name, t.type))


# --------------------------------------------------------------------------- command line
def add_info_arguments(parser):
    """The arguments of `ros2 bag info` (Jazzy), on an argparse parser."""
    def existing_path(value):
        if os.path.exists(value):
            return value
        import argparse
        raise argparse.ArgumentTypeError("Bag path '%s' does not exist!" % value)

    parser.add_argument('bag_path', type=existing_path, help='Bag to open')
    parser.add_argument('-s', '--storage', default=None, choices=['mcap', 'sqlite3'],
                        help="Storage implementation of bag. By default attempts to detect "
                             "automatically - use this argument to override.")
    parser.add_argument('-t', '--topic-name', action='store_true',
                        help='Only display topic names.')
    parser.add_argument('-v', '--verbose', action='store_true',
                        help='Display request/response information for services '
                             '(not available in this implementation)')
    parser.add_argument('--sort', default='name', choices=SORT_METHODS,
                        help='Configuration for sorting of output. By default sorts by topic '
                             'name - use this argument to override.')


def run_info(args, out=None, err=None, prog='ros2 bag info'):
    """Run the info command for parsed `args`; return the exit code."""
    import sys
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    if args.verbose:
        print('%s: error: --verbose needs to read every message with rosbag2; it is not '
              'available here (the summary without -v is)' % prog, file=err)
        return 1
    try:
        metadata = read_metadata(args.bag_path)
    except BagInfoError as error:
        print('%s: error: %s' % (prog, error), file=err)
        return 1
    if args.topic_name:
        names = format_topic_names(metadata, args.sort)
        if names:
            print(names, file=out)
    else:
        print(format_bag_info(metadata, args.sort), file=out)
    return 0
