"""metadata.yaml as ROS 2 Jazzy writes it (version 9), checked field by field."""

import io
import os
import pathlib
import sys

import pytest
import yaml
from ruamel.yaml import YAML

from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.core import schema

sys.path.insert(0, os.path.dirname(__file__))
from test_bag_writer import OFFER, STREAMS, T0, write_sample_bag  # noqa: E402

TOP_KEYS = ['version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
            'topics_with_message_count', 'compression_format', 'compression_mode',
            'relative_file_paths', 'files', 'custom_data', 'ros_distro']
QOS_KEYS = ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions']
INFINITE = {'sec': 9223372036, 'nsec': 854775807}
# metadata.yaml of `batch --path arc --strategy ff_ccc --duration 0.3`, as the hand-written
# emitter (before PyYAML) wrote it; only the install prefix of two paths edited
OLD_EMITTER_FILE = pathlib.Path(__file__).resolve().parents[1] / 'data' / \
    'batch_arc_metadata_v9.yaml'


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    bag_dir = tmp_path_factory.mktemp('meta') / 'run_7'
    _, written = write_sample_bag(bag_dir)
    text = (bag_dir / 'metadata.yaml').read_text()
    return bag_dir, written, text, yaml.safe_load(text)


def test_keys_and_order(bag):
    _, _, text, document = bag
    assert list(document) == ['rosbag2_bagfile_information']
    info = document['rosbag2_bagfile_information']
    assert list(info) == TOP_KEYS
    for entry in info['topics_with_message_count']:
        assert list(entry) == ['topic_metadata', 'message_count']
        assert list(entry['topic_metadata']) == ['name', 'type', 'serialization_format',
                                                 'offered_qos_profiles', 'type_description_hash']
        for profile in entry['topic_metadata']['offered_qos_profiles']:
            assert list(profile) == QOS_KEYS
    assert list(info['files'][0]) == ['path', 'starting_time', 'duration', 'message_count']
    assert '&id' not in text and '*id' not in text, 'YAML anchors/aliases'
    assert not text.endswith('\n'), 'yaml-cpp writes no final newline'


def test_values(bag):
    bag_dir, written, _, document = bag
    info = document['rosbag2_bagfile_information']
    log_times = [log for entries in written.values() for log, _, _ in entries]
    log_times.append(T0 + 400_000_000)                       # the run description
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['starting_time'] == {'nanoseconds_since_epoch': min(log_times)}
    assert info['duration'] == {'nanoseconds': max(log_times) - min(log_times)}
    assert info['message_count'] == len(log_times)
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['relative_file_paths'] == ['run_7_0.mcap']
    assert info['files'] == [{'path': 'run_7_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': min(log_times)},
                              'duration': {'nanoseconds': max(log_times) - min(log_times)},
                              'message_count': len(log_times)}]
    assert info['custom_data'] == {'strategy': 'ff_ccc', 'path': 'arc', 'seed': '7'}
    assert info['ros_distro'] == 'jazzy'
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == {s[0] for s in STREAMS} | {'/ompr/run_description'}
    assert sum(t['message_count'] for t in topics.values()) == info['message_count']
    for name, type_name, offers, _, _ in STREAMS:
        meta = topics[name]['topic_metadata']
        assert topics[name]['message_count'] == len(written[name])
        assert meta['type'] == type_name and meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == schema.type_hash(type_name)
        assert meta['type_description_hash'].startswith('RIHS01_')
        assert isinstance(meta['offered_qos_profiles'], list)
        assert len(meta['offered_qos_profiles']) == len(offers)
        for got, offer in zip(meta['offered_qos_profiles'], offers):
            assert got == {'history': offer.history, 'depth': offer.depth,
                           'reliability': offer.reliability, 'durability': offer.durability,
                           'deadline': INFINITE, 'lifespan': INFINITE,
                           'liveliness': 'automatic', 'liveliness_lease_duration': INFINITE,
                           'avoid_ros_namespace_conventions': False}


def test_parsers_agree(bag):
    """PyYAML, ruamel (rosbags' parser) and the yaml-cpp-like loader read the same data."""
    bag_dir, _, text, document = bag
    assert YAML(typ='safe').load(io.StringIO(text)) == document
    parsed = bm.BagMetadata.from_yaml(text)
    again = bm.BagMetadata.from_yaml(parsed.to_yaml())
    assert again.to_dict() == parsed.to_dict()
    assert yaml.safe_load(parsed.to_yaml())['rosbag2_bagfile_information'] == \
        document['rosbag2_bagfile_information']


def test_rosbags_parses_qos_like_ours(bag):
    from rosbags.rosbag2.metadata import parse_qos
    _, _, text, document = bag
    parsed = bm.BagMetadata.from_yaml(text)
    for entry in document['rosbag2_bagfile_information']['topics_with_message_count']:
        meta = entry['topic_metadata']
        ours = parsed.topic(meta['name']).offered_qos_profiles
        from_list = parse_qos(meta['offered_qos_profiles'])
        from_channel_string = parse_qos(bm.qos_profiles_to_yaml(ours))
        assert from_list == from_channel_string
        assert [q.reliability.name.lower() for q in from_list] == [q.reliability for q in ours]


def test_empty_bag_metadata():
    metadata = bm.BagMetadata(relative_file_paths=['x_0.mcap'],
                              files=[bm.FileInformation('x_0.mcap')])
    info = yaml.safe_load(metadata.to_yaml())['rosbag2_bagfile_information']
    assert info['custom_data'] is None and 'custom_data: ~' in metadata.to_yaml()
    assert info['starting_time']['nanoseconds_since_epoch'] == 2 ** 63 - 1
    assert info['topics_with_message_count'] == []
    assert 'topics_with_message_count: []' in metadata.to_yaml()


@pytest.mark.parametrize('value', ['true', 'no', '42', '1e3', '0x1F', '', ' padded ', 'a: b',
                                   '# not a comment', 'line1\nline2', 'naïve', '~', 'null',
                                   '12:30', '-', '[list]', "it's", 'x"y', 'plain_value/ok'])
def test_strings_round_trip(value):
    metadata = bm.BagMetadata(custom_data={'key': value, value or 'empty': 'v'})
    text = metadata.to_yaml()
    assert yaml.safe_load(text)['rosbag2_bagfile_information']['custom_data'] == \
        {'key': value, value or 'empty': 'v'}
    assert YAML(typ='safe').load(io.StringIO(text))['rosbag2_bagfile_information'][
        'custom_data']['key'] == value
    assert bm.BagMetadata.from_yaml(text).custom_data['key'] == value


def test_qos_string_of_the_channel_is_yaml_dump_of_the_list():
    text = bm.qos_profiles_to_yaml([OFFER])
    assert text.startswith('- history: unknown\n  depth: 0\n  reliability: reliable\n'
                           '  durability: volatile\n  deadline:\n    sec: 9223372036\n'
                           '    nsec: 854775807\n')
    assert text.endswith('  avoid_ros_namespace_conventions: false')
    assert bm.qos_profiles_to_yaml([]) == '[]'
    assert bm.qos_profiles_from_yaml(text) == [OFFER]
    # version <= 8 strings used integers for the enums
    old = '- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n  deadline: {sec: 0, ' \
          'nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n  ' \
          'liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false'
    assert bm.qos_profiles_from_yaml(old) == [bm.QosProfile(
        history='keep_last', depth=5, reliability='best_effort', durability='transient_local',
        deadline=(0, 0), lifespan=(0, 0), liveliness_lease_duration=(0, 0))]


def _sample_text(bag):
    return bag[2]


@pytest.mark.parametrize('edit, message', [
    (lambda t: t.replace('  version: 9\n', ''), "missing key 'version'"),
    (lambda t: t.replace('  ros_distro: jazzy', ''), "missing key 'ros_distro'"),
    (lambda t: t.replace('message_count: 300', 'message_count: many', 1),
     'expected an integer'),
    (lambda t: t.replace('rosbag2_bagfile_information:', 'something_else:'),
     'no top-level key rosbag2_bagfile_information'),
    (lambda t: t.replace('        type_description_hash:', '        type_hash:', 1),
     "missing key 'type_description_hash'"),
    (lambda t: t.replace('reliability: reliable', 'reliability: sometimes', 1),
     "reliability 'sometimes' is not one of"),
    (lambda t: t + '\n  : [unbalanced', 'not valid YAML'),
])
def test_parse_errors_name_the_problem(bag, edit, message):
    with pytest.raises(bm.MetadataError, match=message):
        bm.BagMetadata.from_yaml(edit(_sample_text(bag)))


def test_version_9_rejects_qos_as_a_string(bag):
    text = _sample_text(bag)
    first = text.index('offered_qos_profiles:')
    end = text.index('type_description_hash', first)
    broken = text[:first] + 'offered_qos_profiles: "- history: 1"\n        ' + text[end:]
    with pytest.raises(bm.MetadataError, match='needs a YAML list, not a string'):
        bm.BagMetadata.from_yaml(broken)
    # version 8 stores the list as a string: accepted there
    old = broken.replace('version: 9', 'version: 8')
    with pytest.raises(bm.MetadataError):
        bm.BagMetadata.from_yaml(old)          # "- history: 1" alone is an incomplete profile


def _types(node):
    """The shape of parsed YAML: the same keys in the same order, each leaf's type."""
    if isinstance(node, dict):
        return [(key, _types(value)) for key, value in node.items()]
    if isinstance(node, list):
        return [_types(item) for item in node]
    return type(node).__name__


def _loaders():
    return {'PyYAML safe': yaml.safe_load,
            'ruamel safe (rosbags)': lambda text: YAML(typ='safe').load(io.StringIO(text)),
            'yaml-cpp-like (all strings)': lambda text: yaml.load(text, Loader=yaml.BaseLoader)}


def test_pyyaml_emitter_reads_as_the_old_emitter_did():
    """A real bag's metadata.yaml from the old emitter and the same metadata from the
    PyYAML one parse to equal objects (values and types) with every parser."""
    old = OLD_EMITTER_FILE.read_text(encoding='utf-8')
    metadata = bm.BagMetadata.from_yaml(old)
    new = metadata.to_yaml()
    for name, load in _loaders().items():
        assert load(new) == load(old), name
    info = yaml.safe_load(new)[bm.TOP_KEY]
    assert info['version'] == 9 and isinstance(info['message_count'], int)
    assert isinstance(info['duration']['nanoseconds'], int)
    assert isinstance(info['starting_time']['nanoseconds_since_epoch'], int)
    assert info['custom_data']['seed'] == '0' and info['custom_data']['control_rate'] == '1000.0'
    for entry in info['topics_with_message_count']:
        profiles = entry['topic_metadata']['offered_qos_profiles']
        assert isinstance(profiles, list) and profiles
        assert all(type(p['depth']) is int and type(p['deadline']['sec']) is int
                   and type(p['avoid_ros_namespace_conventions']) is bool for p in profiles)
    # the MCAP record (no top key) and the channels' QoS strings (YAML text of the list)
    assert yaml.safe_load(metadata.serialized_metadata()) == yaml.safe_load(old)[bm.TOP_KEY]
    first = metadata.topics[0].offered_qos_profiles
    assert yaml.safe_load(bm.qos_profiles_to_yaml(first)) == \
        info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles']


def test_a_batch_bag_has_the_old_emitters_fields_and_opens_with_rosbags(arc_batch_bag):
    """A bag written now (PyYAML emitter) has the fields and types of the old emitter's
    file, and rosbags' Reader, which parses metadata.yaml, reads all its messages."""
    from rosbags.rosbag2 import Reader
    bag_dir, _ = arc_batch_bag
    text = (bag_dir / bm.METADATA_FILENAME).read_text(encoding='utf-8')
    old = yaml.safe_load(OLD_EMITTER_FILE.read_text(encoding='utf-8'))[bm.TOP_KEY]
    new = yaml.safe_load(text)[bm.TOP_KEY]
    assert _types(new) == _types(old)
    assert '&id' not in text and '*id' not in text and not text.endswith('\n')
    with Reader(bag_dir) as reader:
        assert reader.message_count == new['message_count'] > 0
        assert sum(1 for _ in reader.messages()) == new['message_count']
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {t['topic_metadata']['name']: t['message_count']
                      for t in new['topics_with_message_count']}
