"""ROS 2 message definitions as rosbag2 stores them in MCAP schemas (`ros2msg` encoding).

Pure module: no rclpy, no message packages. Message definitions are found like
`ament_index_cpp::get_package_share_directory`: the first prefix of AMENT_PREFIX_PATH
that has `share/ament_index/resource_index/packages/<pkg>` holds `share/<pkg>/msg/T.msg`.

The schema text is built exactly as rosbag2 Jazzy does it
(`rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp`,
`LocalMessageDefinitionSource::get_full_text`):

  - the root type's .msg file text, unchanged (comments included);
  - the dependencies of a definition are the field types matched by the regex
    ``(?:^|\\n)\\s*([a-zA-Z0-9_/]+)(?:\\[[^\\]]*\\])?\\s+`` that are not primitive types;
    a type without a package gets the package of the file it appears in; they are kept
    in a ``std::set`` (sorted, byte order, no duplicates);
  - the dependencies are appended depth first, in that sorted order, each one only the
    first time it is met anywhere in the closure (one ``seen`` set for the whole text);
    each is preceded by ``"\\n"``, a line of 80 ``=``, a line ``MSG: <pkg>/<Type>`` (the
    name as spelled in the field, without ``/msg/``), then its own text.

The rosidl type hash (RIHS01) of a type is read from `share/<pkg>/msg/<Type>.json`, the
type description rosidl generates next to the .msg (the value rclpy reports as
`TopicEndpointInfo.topic_type_hash`).
"""

import functools
import json
import os
import re

SCHEMA_ENCODING = 'ros2msg'
DELIMITER = '=' * 80 + '\n'

# rosbag2's MSG_FIELD_TYPE_REGEX (ECMAScript; '^' only matches at the start of the text).
_MSG_FIELD_TYPE_REGEX = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))
_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_NO_NAMESPACE = re.compile(r'^(%s)/(%s)$' % (_ROS_NAME, _ROS_NAME))
_WITH_NAMESPACE = re.compile(r'^(%s)/(%s)/(%s)$' % (_ROS_NAME, _ROS_NAME, _ROS_NAME))
_MAX_RECURSION_DEPTH = 50   # ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH


class SchemaError(RuntimeError):
    """A message type or its definition could not be found or understood."""


def split_type_name(type_name):
    """'pkg/msg/Type' or 'pkg/Type' -> (pkg, namespace, Type); namespace defaults to 'msg'."""
    match = _NO_NAMESPACE.match(type_name)
    if match:
        return match.group(1), 'msg', match.group(2)
    match = _WITH_NAMESPACE.match(type_name)
    if match:
        return match.group(1), match.group(2), match.group(3)
    raise SchemaError("invalid message type name '%s' (expected pkg/msg/Type)" % type_name)


def normalize_type_name(type_name):
    """The 'pkg/msg/Type' form of a type name ('pkg/Type' is accepted)."""
    package, namespace, name = split_type_name(type_name)
    return '%s/%s/%s' % (package, namespace, name)


def ament_prefixes(environ=None):
    """The prefixes of AMENT_PREFIX_PATH, in order (empty entries dropped)."""
    environ = os.environ if environ is None else environ
    return [p for p in environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def package_share_directory(package, prefixes=None):
    """share/<package> of the first ament prefix that registers <package>."""
    prefixes = ament_prefixes() if prefixes is None else prefixes
    for prefix in prefixes:
        marker = os.path.join(prefix, 'share', 'ament_index', 'resource_index', 'packages',
                              package)
        if os.path.isfile(marker):
            return os.path.join(prefix, 'share', package)
    raise SchemaError("package '%s' not found in the ament index (AMENT_PREFIX_PATH=%s): "
                      'source scripts/env.sh' % (package, os.pathsep.join(prefixes) or '<unset>'))


def definition_path(type_name, extension='.msg', prefixes=None):
    """Path of the interface file of a type, e.g. share/std_msgs/msg/Header.msg."""
    package, namespace, name = split_type_name(type_name)
    return os.path.join(package_share_directory(package, prefixes), namespace, name + extension)


def parse_dependencies(text, package_context):
    """The dependency type names of one .msg text, sorted as rosbag2's std::set."""
    dependencies = set()
    for match in _MSG_FIELD_TYPE_REGEX.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        if '/' not in field_type:
            field_type = package_context + '/' + field_type
        dependencies.add(field_type)
    # std::set<std::string> orders by byte value; encode to compare like std::string does.
    return sorted(dependencies, key=lambda name: name.encode('utf-8'))


@functools.lru_cache(maxsize=None)
def _load_text(type_name, prefixes):
    path = definition_path(type_name, '.msg', list(prefixes))
    try:
        with open(path, 'rb') as stream:
            return stream.read().decode('utf-8')
    except FileNotFoundError:
        raise SchemaError("no .msg definition for '%s' (looked for %s)" % (type_name, path)) \
            from None


def _walk(root_type):
    """(name as spelled, text) for the root and every dependency, in schema order."""
    prefixes = tuple(ament_prefixes())
    seen = set()
    out = []

    def visit(name, depth):
        if depth <= 0:
            raise SchemaError('reached max recursion depth resolving definition of %s'
                              % root_type)
        text = _load_text(name, prefixes)
        out.append((name, text))
        package = split_type_name(name)[0]
        for dependency in parse_dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                visit(dependency, depth - 1)

    visit(root_type, _MAX_RECURSION_DEPTH)
    return out


@functools.lru_cache(maxsize=None)
def _full_text(type_name, prefixes):
    del prefixes  # part of the cache key only
    parts = []
    for index, (name, text) in enumerate(_walk(type_name)):
        if index:
            parts.append('\n' + DELIMITER + 'MSG: ' + name + '\n')
        parts.append(text)
    return ''.join(parts)


def full_text(type_name):
    """The complete `ros2msg` schema text of `type_name`, as rosbag2_storage_mcap writes it."""
    split_type_name(type_name)
    return _full_text(type_name, tuple(ament_prefixes()))


def dependency_closure(type_name):
    """Every type the definition of `type_name` needs, as 'pkg/msg/Type', in schema order."""
    return [normalize_type_name(name) for name, _ in _walk(type_name)[1:]]


def schema_sections(text):
    """Split a ros2msg schema text into [(type or None for the root, definition text)]."""
    sections = []
    name = None
    chunks = text.split('\n' + DELIMITER)
    for index, chunk in enumerate(chunks):
        if index:
            header, _, body = chunk.partition('\n')
            if not header.startswith('MSG: '):
                raise SchemaError('malformed ros2msg schema: expected "MSG: <type>" after '
                                  'the delimiter, got %r' % header)
            name = header[len('MSG: '):].strip()
            chunk = body
        sections.append((name, chunk))
    return sections


@functools.lru_cache(maxsize=None)
def _type_hash(type_name, prefixes):
    normalized = normalize_type_name(type_name)
    try:
        path = definition_path(type_name, '.json', list(prefixes))
        with open(path, encoding='utf-8') as stream:
            description = json.load(stream)
    except (SchemaError, OSError, ValueError):
        return ''
    for entry in description.get('type_hashes', []):
        if entry.get('type_name') == normalized:
            return str(entry.get('hash_string', ''))
    return ''


def type_hash(type_name):
    """The RIHS01 type hash of a type from its rosidl .json description, or '' if unknown."""
    return _type_hash(type_name, tuple(ament_prefixes()))


def rosidl_referenced_types(type_name):
    """The types rosidl lists as referenced by `type_name` (its .json), as 'pkg/msg/Type'."""
    path = definition_path(type_name, '.json')
    with open(path, encoding='utf-8') as stream:
        description = json.load(stream)
    return sorted(entry['type_name'] for entry in
                  description['type_description_msg']['referenced_type_descriptions'])
