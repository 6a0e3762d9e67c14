"""rosbag2 bag metadata (metadata.yaml, version 9 as ROS 2 Jazzy writes it) without ROS.

Sources checked (ros2/rosbag2, Jazzy): `rosbag2_storage/include/rosbag2_storage/yaml.hpp`
(key order of BagMetadata, TopicInformation, TopicMetadata, FileInformation and the
per-version decoding rules), `rosbag2_storage/src/rosbag2_storage/qos.cpp` (QoS profile
keys, enum names of version 9, `serialize_rclcpp_qos_vector` = YAML::Dump of the list),
`rosbag2_storage/src/rosbag2_storage/metadata_io.cpp` (top key
`rosbag2_bagfile_information`, `fout << node`: yaml-cpp block style, no trailing newline).

The text is PyYAML's with a dumper shaped like yaml-cpp's output (`_MetadataDumper`): block
style, sequences indented under their key, no aliases (rosbag2's parser and rosbags'
expect none; PyYAML would write `&id001` for a repeated QoS dict), ``~`` for an empty
custom_data, ``""`` for empty strings, ``[]`` for an empty list, no final newline, no
line folding. A string that a YAML 1.1/1.2 reader could take for another type is
double-quoted; integers and booleans are plain, so every reader types them alike.
"""

import dataclasses
import os
import re
from typing import Dict, List, Optional, Tuple

import yaml

METADATA_FILENAME = 'metadata.yaml'
# While a bag is written its metadata snapshots go here: metadata.yaml appears only when the
# MCAP file is complete (written last, atomically), so its presence means a finished bag.
SNAPSHOT_FILENAME = 'metadata.yaml.partial'
TOP_KEY = 'rosbag2_bagfile_information'
METADATA_VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
SERIALIZATION_FORMAT = 'cdr'
ROS_DISTRO = 'jazzy'
INT64_MAX = 2 ** 63 - 1
# RMW_DURATION_INFINITE as rosbag2 writes it: {sec: 9223372036, nsec: 854775807}
INFINITE = (INT64_MAX // 10 ** 9, INT64_MAX % 10 ** 9)

HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
LIVELINESS = ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
              'best_available')


class MetadataError(ValueError):
    """metadata.yaml (or a metadata record) is missing a key or holds a bad value."""


# --------------------------------------------------------------------------- QoS profiles
@dataclasses.dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile as rosbag2 stores it (rmw_qos_profile_t with string enums)."""

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: Tuple[int, int] = INFINITE
    lifespan: Tuple[int, int] = INFINITE
    liveliness: str = 'automatic'
    liveliness_lease_duration: Tuple[int, int] = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self):
        for name, allowed in (('history', HISTORY), ('reliability', RELIABILITY),
                              ('durability', DURABILITY), ('liveliness', LIVELINESS)):
            if getattr(self, name) not in allowed:
                raise MetadataError('QoS %s %r is not one of %s'
                                    % (name, getattr(self, name), ', '.join(allowed)))

    def to_dict(self):
        """A fresh dict in rosbag2's key order (never shared: no YAML anchors)."""
        return {
            'history': self.history,
            'depth': int(self.depth),
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': {'sec': int(self.deadline[0]), 'nsec': int(self.deadline[1])},
            'lifespan': {'sec': int(self.lifespan[0]), 'nsec': int(self.lifespan[1])},
            'liveliness': self.liveliness,
            'liveliness_lease_duration': {'sec': int(self.liveliness_lease_duration[0]),
                                          'nsec': int(self.liveliness_lease_duration[1])},
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, item, where='offered_qos_profiles'):
        """From a parsed profile; enums as version 9 names or as version <= 8 integers."""
        if not isinstance(item, dict):
            raise MetadataError('%s: a QoS profile must be a mapping, got %r' % (where, item))

        def enum(key, names):
            value = _required(item, key, where)
            if isinstance(value, str) and value.strip().lstrip('-').isdigit():
                value = int(value)
            if isinstance(value, int) and not isinstance(value, bool):
                if 0 <= value < len(names):
                    return names[value]
                raise MetadataError('%s: %s %d is not a known value' % (where, key, value))
            if value in names:
                return value
            raise MetadataError('%s: %s %r is not one of %s'
                                % (where, key, value, ', '.join(names)))

        def duration(key):
            value = _required(item, key, where)
            if not isinstance(value, dict):
                raise MetadataError('%s: %s must be a mapping {sec, nsec}' % (where, key))
            return (_as_int(_required(value, 'sec', where + '.' + key), where + '.' + key),
                    _as_int(_required(value, 'nsec', where + '.' + key), where + '.' + key))

        return cls(history=enum('history', HISTORY),
                   depth=_as_int(_required(item, 'depth', where), where + '.depth'),
                   reliability=enum('reliability', RELIABILITY),
                   durability=enum('durability', DURABILITY),
                   deadline=duration('deadline'),
                   lifespan=duration('lifespan'),
                   liveliness=enum('liveliness', LIVELINESS),
                   liveliness_lease_duration=duration('liveliness_lease_duration'),
                   avoid_ros_namespace_conventions=_as_bool(
                       _required(item, 'avoid_ros_namespace_conventions', where),
                       where + '.avoid_ros_namespace_conventions'))


def qos_profiles_to_yaml(profiles):
    """The channel metadata string `offered_qos_profiles`: YAML::Dump of the profile list."""
    if not profiles:
        return '[]'
    return _dump([p.to_dict() for p in profiles])


def qos_profiles_from_yaml(text, where='offered_qos_profiles'):
    """Parse a QoS list given as YAML text (channel metadata, metadata.yaml version <= 8)."""
    if text is None or not str(text).strip():
        return []
    items = _load_yaml(str(text), where)
    if items is None:
        return []
    if not isinstance(items, list):
        raise MetadataError('%s: expected a list of QoS profiles' % where)
    return [QosProfile.from_dict(item, '%s[%d]' % (where, i)) for i, item in enumerate(items)]


# --------------------------------------------------------------------------- metadata model
@dataclasses.dataclass
class TopicInformation:
    """One entry of topics_with_message_count."""

    name: str
    type: str
    serialization_format: str = SERIALIZATION_FORMAT
    offered_qos_profiles: List[QosProfile] = dataclasses.field(default_factory=list)
    type_description_hash: str = ''
    message_count: int = 0

    def to_dict(self):
        return {
            'topic_metadata': {
                'name': self.name,
                'type': self.type,
                'serialization_format': self.serialization_format,
                'offered_qos_profiles': [p.to_dict() for p in self.offered_qos_profiles],
                'type_description_hash': self.type_description_hash,
            },
            'message_count': int(self.message_count),
        }


@dataclasses.dataclass
class FileInformation:
    """One entry of files."""

    path: str
    starting_time_ns: int = INT64_MAX
    duration_ns: int = 0
    message_count: int = 0

    def to_dict(self):
        return {
            'path': self.path,
            'starting_time': {'nanoseconds_since_epoch': int(self.starting_time_ns)},
            'duration': {'nanoseconds': int(self.duration_ns)},
            'message_count': int(self.message_count),
        }


@dataclasses.dataclass
class BagMetadata:
    """rosbag2's BagMetadata (bag_size is computed by readers, never stored)."""

    version: int = METADATA_VERSION
    storage_identifier: str = STORAGE_IDENTIFIER
    duration_ns: int = 0
    starting_time_ns: int = INT64_MAX
    message_count: int = 0
    topics: List[TopicInformation] = dataclasses.field(default_factory=list)
    compression_format: str = ''
    compression_mode: str = ''
    relative_file_paths: List[str] = dataclasses.field(default_factory=list)
    files: List[FileInformation] = dataclasses.field(default_factory=list)
    custom_data: Optional[Dict[str, str]] = None
    ros_distro: str = ROS_DISTRO
    bag_size: int = 0

    def topic(self, name):
        for topic in self.topics:
            if topic.name == name:
                return topic
        raise KeyError(name)

    def to_dict(self):
        """The mapping rosbag2 encodes (YAML::convert<BagMetadata>::encode), in key order."""
        return {
            'version': int(self.version),
            'storage_identifier': self.storage_identifier,
            'duration': {'nanoseconds': int(self.duration_ns)},
            'starting_time': {'nanoseconds_since_epoch': int(self.starting_time_ns)},
            'message_count': int(self.message_count),
            'topics_with_message_count': [t.to_dict() for t in self.topics],
            'compression_format': self.compression_format,
            'compression_mode': self.compression_mode,
            'relative_file_paths': list(self.relative_file_paths),
            'files': [f.to_dict() for f in self.files],
            'custom_data': dict(self.custom_data) if self.custom_data else None,
            'ros_distro': self.ros_distro,
        }

    def to_yaml(self):
        """The text of metadata.yaml."""
        return _dump({TOP_KEY: self.to_dict()})

    def serialized_metadata(self):
        """The `serialized_metadata` value of the MCAP metadata record named `rosbag2`."""
        return _dump(self.to_dict())

    @classmethod
    def from_yaml(cls, text, source=METADATA_FILENAME):
        """Parse metadata.yaml text (top key rosbag2_bagfile_information) as rosbag2 does."""
        document = _load_yaml(text, source)
        if not isinstance(document, dict) or TOP_KEY not in document:
            raise MetadataError('%s: no top-level key %s' % (source, TOP_KEY))
        return cls.from_dict(document[TOP_KEY], source)

    @classmethod
    def from_serialized(cls, text, source='rosbag2 metadata record'):
        """Parse the serialized_metadata of an MCAP `rosbag2` metadata record."""
        return cls.from_dict(_load_yaml(text, source), source)

    @classmethod
    def from_dict(cls, node, source=METADATA_FILENAME):
        """Decode like YAML::convert<rosbag2_storage::BagMetadata>::decode (per version)."""
        if not isinstance(node, dict):
            raise MetadataError('%s: %s must be a mapping' % (source, TOP_KEY))
        version = _as_int(_required(node, 'version', source), source + ': version')
        if version < 1:
            raise MetadataError('%s: version %d is not a rosbag2 metadata version'
                                % (source, version))
        md = cls(version=version)
        md.storage_identifier = _as_str(_required(node, 'storage_identifier', source),
                                        source + ': storage_identifier')
        md.duration_ns = _nested_int(node, 'duration', 'nanoseconds', source)
        md.starting_time_ns = _nested_int(node, 'starting_time', 'nanoseconds_since_epoch',
                                          source)
        md.message_count = _as_int(_required(node, 'message_count', source),
                                   source + ': message_count')
        topics = _required(node, 'topics_with_message_count', source)
        if topics is None or (isinstance(topics, str) and topics in _NULLS):
            topics = []
        if not isinstance(topics, list):
            raise MetadataError('%s: topics_with_message_count must be a list' % source)
        md.topics = [_decode_topic(item, version, '%s: topics_with_message_count[%d]'
                                   % (source, index)) for index, item in enumerate(topics)]
        paths = _required(node, 'relative_file_paths', source)
        if not isinstance(paths, list):
            raise MetadataError('%s: relative_file_paths must be a list' % source)
        md.relative_file_paths = [_as_str(p, source + ': relative_file_paths') for p in paths]
        if version >= 3:
            md.compression_format = _as_str(_required(node, 'compression_format', source),
                                            source + ': compression_format')
            md.compression_mode = _as_str(_required(node, 'compression_mode', source),
                                          source + ': compression_mode')
        if version >= 5:
            files = _required(node, 'files', source)
            if files is None or (isinstance(files, str) and files in _NULLS):
                files = []
            if not isinstance(files, list):
                raise MetadataError('%s: files must be a list' % source)
            md.files = []
            for index, item in enumerate(files):
                where = '%s: files[%d]' % (source, index)
                if not isinstance(item, dict):
                    raise MetadataError('%s must be a mapping' % where)
                md.files.append(FileInformation(
                    path=_as_str(_required(item, 'path', where), where + '.path'),
                    starting_time_ns=_nested_int(item, 'starting_time',
                                                 'nanoseconds_since_epoch', where),
                    duration_ns=_nested_int(item, 'duration', 'nanoseconds', where),
                    message_count=_as_int(_required(item, 'message_count', where),
                                          where + '.message_count')))
        if version >= 6:
            custom = _required(node, 'custom_data', source)
            if custom is None or (isinstance(custom, str) and custom in _NULLS):
                md.custom_data = None
            elif isinstance(custom, dict):
                md.custom_data = {str(k): _as_str(v, source + ': custom_data.' + str(k))
                                  for k, v in custom.items()}
            else:
                raise MetadataError('%s: custom_data must be a mapping of strings' % source)
        if version >= 8:
            md.ros_distro = _as_str(_required(node, 'ros_distro', source),
                                    source + ': ros_distro')
        else:
            md.ros_distro = ''
        return md


def _decode_topic(item, version, where):
    if not isinstance(item, dict):
        raise MetadataError('%s must be a mapping' % where)
    meta = _required(item, 'topic_metadata', where)
    if not isinstance(meta, dict):
        raise MetadataError('%s.topic_metadata must be a mapping' % where)
    where_meta = where + '.topic_metadata'
    topic = TopicInformation(
        name=_as_str(_required(meta, 'name', where_meta), where_meta + '.name'),
        type=_as_str(_required(meta, 'type', where_meta), where_meta + '.type'),
        serialization_format=_as_str(_required(meta, 'serialization_format', where_meta),
                                     where_meta + '.serialization_format'),
        message_count=_as_int(_required(item, 'message_count', where), where + '.message_count'))
    if version >= 4:
        qos = _required(meta, 'offered_qos_profiles', where_meta)
        where_qos = where_meta + '.offered_qos_profiles'
        if version >= 9:
            if isinstance(qos, str) and qos.strip() not in ('', '[]'):
                raise MetadataError('%s: version %d needs a YAML list, not a string'
                                    % (where_qos, version))
            if qos is None or isinstance(qos, str):
                qos = []
            if not isinstance(qos, list):
                raise MetadataError('%s: expected a list of QoS profiles' % where_qos)
            topic.offered_qos_profiles = [QosProfile.from_dict(p, '%s[%d]' % (where_qos, i))
                                          for i, p in enumerate(qos)]
        else:
            if isinstance(qos, list):
                raise MetadataError('%s: version %d stores the profiles as a YAML string'
                                    % (where_qos, version))
            topic.offered_qos_profiles = qos_profiles_from_yaml(qos or '', where_qos)
    if version >= 7:
        topic.type_description_hash = _as_str(
            _required(meta, 'type_description_hash', where_meta),
            where_meta + '.type_description_hash')
    return topic


def write_atomically(path, text, sync=True):
    """Write `text` to `path` through a temporary file in the same directory and a rename,
    so that a reader sees either no file or the whole of it; with `sync` the file and then
    the directory are flushed to disk (the rename survives a power cut)."""
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as stream:
        stream.write(text)
        stream.flush()
        if sync:
            os.fsync(stream.fileno())
    os.replace(tmp, path)
    if sync:
        sync_directory(os.path.dirname(path) or '.')


def sync_directory(path):
    """fsync a directory (its entries: renames, new files)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def directory_size(path):
    """Bytes of the regular files directly in `path` (rcutils_calculate_directory_size, as
    rosbag2 computes the bag size when it reads metadata.yaml)."""
    total = 0
    with os.scandir(path) as entries:
        for entry in entries:
            try:
                if entry.is_file():
                    total += entry.stat().st_size
            except OSError:
                continue
    return total


# --------------------------------------------------------------------------- helpers
def _required(node, key, where):
    if not isinstance(node, dict) or key not in node:
        raise MetadataError("%s: missing key '%s'" % (where, key))
    return node[key]


def _as_int(value, where):
    if isinstance(value, bool):
        raise MetadataError('%s: expected an integer, got %r' % (where, value))
    if isinstance(value, int):
        return value
    if isinstance(value, str) and re.fullmatch(r'[+-]?\d+', value.strip()):
        return int(value)
    raise MetadataError('%s: expected an integer, got %r' % (where, value))


def _as_bool(value, where):
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ('true', 'yes', 'on', '1', 'y'):
        return True
    if text in ('false', 'no', 'off', '0', 'n'):
        return False
    raise MetadataError('%s: expected true or false, got %r' % (where, value))


def _as_str(value, where):
    if value is None:
        return ''
    if isinstance(value, (dict, list)):
        raise MetadataError('%s: expected a string, got %r' % (where, value))
    return str(value)


def _nested_int(node, key, inner, where):
    value = _required(node, key, where)
    if not isinstance(value, dict):
        raise MetadataError("%s: '%s' must be a mapping with key '%s'" % (where, key, inner))
    return _as_int(_required(value, inner, where + '.' + key), '%s: %s.%s' % (where, key, inner))


def _load_yaml(text, source):
    """Load YAML the way yaml-cpp sees it: every scalar a string (no type guessing)."""
    try:
        return yaml.load(text, Loader=yaml.BaseLoader)
    except yaml.YAMLError as error:
        raise MetadataError('%s: not valid YAML: %s' % (source, error)) from None


# --------------------------------------------------------------------------- emitter
_NULLS = frozenset(('', '~', 'null', 'Null', 'NULL'))
# Strings written plain: identifiers and paths that no YAML 1.1 (PyYAML, yaml-cpp) or 1.2
# (ruamel, as rosbags reads) resolver takes for a number, bool or null ('1e3' is a float
# in 1.2 only); any other string is double-quoted.
_PLAIN = re.compile(r'[A-Za-z_/][A-Za-z0-9_./-]*\Z')
_RESERVED = frozenset(('y', 'n', 'yes', 'no', 'true', 'false', 'on', 'off', 'null', '~'))


def _represent_str(dumper, text):
    plain = bool(_PLAIN.match(text)) and text.lower() not in _RESERVED
    return dumper.represent_scalar('tag:yaml.org,2002:str', text,
                                   style=None if plain else '"')


class _MetadataDumper(yaml.SafeDumper):
    """yaml.SafeDumper writing yaml-cpp's block layout, without aliases."""

    def ignore_aliases(self, data):
        return True

    def increase_indent(self, flow=False, indentless=False):
        # yaml-cpp indents a block sequence under its mapping key; PyYAML would not
        return super().increase_indent(flow, False)


_MetadataDumper.add_representer(
    type(None), lambda dumper, _: dumper.represent_scalar('tag:yaml.org,2002:null', '~'))
_MetadataDumper.add_representer(str, _represent_str)


def _dump(data):
    """YAML text of plain data (dict, list, str, int, bool, None), yaml-cpp's layout."""
    text = yaml.dump(data, Dumper=_MetadataDumper, default_flow_style=False, sort_keys=False,
                     allow_unicode=False, width=1 << 30)
    return text[:-1] if text.endswith('\n') else text


def yaml_scalar(value):
    """One YAML scalar as this module emits it (plain when unambiguous, else quoted)."""
    return _dump({'k': value})[len('k: '):]
