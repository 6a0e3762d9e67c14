"""The bag writer core: a bag it writes opens with rosbags and with mcap + mcap_ros2."""

import math
import os

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.core import message_codec, schema
from ompr_experiments.core.bag_writer import BagExistsError, BagWriter, BagWriterError

T0 = 1_797_000_000_123_456_789
OFFER = bm.QosProfile(history='unknown', depth=0, reliability='reliable', durability='volatile')
LATCHED = bm.QosProfile(history='unknown', depth=0, reliability='reliable',
                        durability='transient_local')
CLOCK_OFFER = bm.QosProfile(history='keep_last', depth=1, reliability='best_effort',
                            durability='volatile')


def _stamp(ns):
    return {'sec': ns // 10 ** 9, 'nanosec': ns % 10 ** 9}


def _header(ns, frame='world'):
    return {'stamp': _stamp(ns), 'frame_id': frame}


def joint_state(k):
    return {'header': _header(k * 1_000_000), 'name': ['ups1', 'ups2', 'ups3', 'head_psi',
                                                       'head_phi'],
            'position': [0.1 * k + j for j in range(5)], 'velocity': [-0.5 * k] * 5,
            'effort': [1e3 + k, 2e3, 3e3, 0.25, -0.125]}


def servo_command(k):
    return {'header': _header(k * 1_000_000), 'step_index': k, 'mode': k % 2,
            'position_reference': [k * 1e-3 + j for j in range(5)],
            'compensation': [1e-6 * k, -1e-6 * k, 0.0, 0.0, 0.0],
            'velocity_feedforward': [0.5] * 5, 'torque_feedforward': [10.0, 20.0, 30.0, 0.0, 0.0]}


def contour_error(k):
    return {'header': _header(k * 1_000_000), 'step_index': k, 'estimator': 'osculating_circle',
            'error_frenet': [1e-6, 2e-6, 3e-6], 'error_world': [3e-6, 2e-6, 1e-6],
            'magnitude': 3.7e-6, 'tracking_error_world': [1e-5, 0.0, -1e-5],
            'leg_tracking_error': [1e-6, 1e-6, 1e-6], 'compensation_world': [0.0, 0.0, 1e-7],
            'curvature_radius': math.inf if k % 3 == 0 else 0.2}


def task_reference():
    n = 4
    return {'header': _header(0), 'path_name': 'arc', 'path_parameters_yaml': 'radius: 0.2\n',
            'sample_count': n, 'sample_period': 0.02, 'duration': 0.06,
            'time': [0.0, 0.02, 0.04, 0.06], 'position': [0.1 * i for i in range(3 * n)],
            'velocity': [0.0] * (3 * n), 'acceleration': [1.0] * (3 * n),
            'tangent': [1.0, 0.0, 0.0] * n, 'normal': [0.0, 1.0, 0.0] * n,
            'binormal': [0.0, 0.0, 1.0] * n, 'curvature_radius': [0.2, 0.2, math.inf, 0.2],
            'surface_normal': [0.0, 0.0, 1.0] * n}


def pose(k):
    return {'header': _header(k * 1_000_000),
            'pose': {'position': {'x': 0.001 * k, 'y': -0.2, 'z': 1.097},
                     'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}}}


def diagnostics(k):
    return {'header': _header(k), 'status': [
        {'level': 1, 'name': 'plant', 'message': 'ok', 'hardware_id': 'sim',
         'values': [{'key': 'late_commands', 'value': str(k)}, {'key': 'mode',
                                                                  'value': 'lockstep'}]}]}


# topic, type, offers, message factory, count
STREAMS = [
    ('/joint_states', 'sensor_msgs/msg/JointState', [OFFER], joint_state, 300),
    ('/ompr/servo_command', 'ompr_msgs/msg/ServoCommand', [OFFER], servo_command, 300),
    ('/ompr/contour_error', 'ompr_msgs/msg/ContourError', [OFFER], contour_error, 300),
    ('/ompr/tool_pose', 'geometry_msgs/msg/PoseStamped', [OFFER], pose, 150),
    ('/clock', 'rosgraph_msgs/msg/Clock', [CLOCK_OFFER], lambda k: {'clock': _stamp(k * 10 ** 6)},
     300),
    ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', [OFFER], diagnostics, 10),
    ('/ompr/task_reference', 'ompr_msgs/msg/TaskReference', [LATCHED, LATCHED],
     lambda k: task_reference(), 1),
]


def write_sample_bag(bag_dir, chunk_size=8192, close=True):
    """Write STREAMS interleaved; returns (writer, {topic: [(log, publish, message dict)]})."""
    writer = BagWriter(bag_dir, custom_data={'strategy': 'ff_ccc', 'path': 'arc', 'seed': '7'},
                       chunk_size=chunk_size)
    for topic, type_name, offers, _, _ in STREAMS:
        writer.add_topic(topic, type_name, offers)
    written = {topic: [] for topic, *_ in STREAMS}
    for k in range(300):
        for topic, type_name, _, factory, count in STREAMS:
            if k < count:
                message = factory(k)
                log_time = T0 + k * 1_000_000 + len(written[topic])
                publish_time = log_time - 40_000
                writer.write(topic, message_codec.encode(type_name, message), log_time,
                             publish_time)
                written[topic].append((log_time, publish_time, message))
    writer.write_run_description({'run_id': 'arc_ff_ccc', 'strategy': 'ff_ccc', 'path': 'arc',
                                  'mode': 'lockstep', 'seed': 7, 'control_rate': 1000.0,
                                  'robot_yaml': 'a: 1\n'}, log_time=T0 + 400_000_000)
    if close:
        writer.close()
    return writer, written


def assert_same(decoded, expected, where=''):
    """A decoded message (mcap_ros2 object or rosbags dataclass) equals a message dict."""
    if isinstance(expected, dict):
        for key, value in expected.items():
            assert_same(getattr(decoded, key), value, where + '.' + key)
    elif isinstance(expected, (list, tuple)):
        values = list(decoded) if not isinstance(decoded, (bytes, bytearray)) else decoded
        assert len(values) == len(expected), where
        for index, (got, want) in enumerate(zip(values, expected)):
            assert_same(got, want, '%s[%d]' % (where, index))
    elif isinstance(expected, bytes):
        got = decoded if isinstance(decoded, (bytes, int)) else bytes(decoded)
        assert got in (expected, expected[0]), where
    elif isinstance(expected, float):
        assert float(decoded) == expected or (math.isnan(expected) and math.isnan(decoded)), \
            where
    else:
        assert decoded == expected, where


def _typestore_from_schemas(reader):
    store = get_typestore(Stores.EMPTY)
    types = {}
    for connection in reader.connections:
        types.update(get_types_from_msg(connection.msgdef.data, connection.msgtype))
    store.register(types)
    return store


@pytest.fixture(scope='module')
def sample(tmp_path_factory):
    bag_dir = tmp_path_factory.mktemp('bags') / 'sample_run'
    writer, written = write_sample_bag(bag_dir)
    return bag_dir, writer, written


def test_layout_of_the_directory(sample):
    bag_dir, writer, _ = sample
    assert sorted(os.listdir(bag_dir)) == ['metadata.yaml', 'sample_run_0.mcap']
    assert writer.mcap_path == str(bag_dir / 'sample_run_0.mcap')


def test_rosbags_reads_every_message(sample):
    bag_dir, _, written = sample
    with Reader(bag_dir) as reader:
        store = _typestore_from_schemas(reader)
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {**{t: len(m) for t, m in written.items()},
                          '/ompr/run_description': 1}
        assert reader.message_count == sum(counts.values())
        got = {topic: [] for topic in counts}
        for connection, timestamp, raw in reader.messages():
            got[connection.topic].append(
                (timestamp, store.deserialize_cdr(raw, connection.msgtype)))
        for topic, entries in written.items():
            assert len(got[topic]) == len(entries), topic
            for (timestamp, decoded), (log_time, _, message) in zip(got[topic], entries):
                assert timestamp == log_time
                assert_same(decoded, message, topic)
        description = got['/ompr/run_description'][0][1]
        assert (description.strategy, description.seed, description.robot_yaml) == \
            ('ff_ccc', 7, 'a: 1\n')
        assert reader.ros_distro == 'jazzy'
        assert reader.storage.metadata.custom == {'strategy': 'ff_ccc', 'path': 'arc',
                                                  'seed': '7'}


def test_mcap_and_mcap_ros2_read_every_message(sample):
    bag_dir, _, written = sample
    with open(bag_dir / 'sample_run_0.mcap', 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == 'ros2'
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        for schema_record in summary.schemas.values():
            assert schema_record.data.decode() == schema.full_text(schema_record.name)
        got = {}
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            got.setdefault(channel.topic, []).append((message, decoded))
    for topic, entries in written.items():
        assert len(got[topic]) == len(entries), topic
        for index, ((message, decoded), (log_time, publish_time, expected)) in enumerate(
                zip(got[topic], entries)):
            assert message.log_time == log_time
            assert message.publish_time == publish_time
            assert message.sequence == index + 1
            assert_same(decoded, expected, topic)


def test_full_indexes_statistics_and_chunks(sample):
    bag_dir, writer, written = sample
    with open(bag_dir / 'sample_run_0.mcap', 'rb') as stream:
        summary = make_reader(stream).get_summary()
    total = sum(len(m) for m in written.values()) + 1
    stats = summary.statistics
    assert stats.message_count == total
    assert stats.channel_count == len(STREAMS) + 1 and stats.schema_count == len(STREAMS) + 1
    assert stats.metadata_count == 1
    assert len(summary.chunk_indexes) == stats.chunk_count
    assert stats.chunk_count > 10
    by_topic = {c.topic: cid for cid, c in summary.channels.items()}
    for topic, entries in written.items():
        assert stats.channel_message_counts[by_topic[topic]] == len(entries)
    # every chunk carries message indexes for the channels it holds (what rosbags iterates)
    assert all(index.message_index_offsets and index.message_index_length > 0
               for index in summary.chunk_indexes)
    assert all(index.compression == '' for index in summary.chunk_indexes)
    # bounded memory: chunks close at about chunk_size bytes
    assert max(index.uncompressed_size for index in summary.chunk_indexes) < 3 * 8192


def test_channel_metadata_matches_metadata_yaml(sample):
    """rosbags pairs channels and topics by QoS: both must encode the same profiles."""
    bag_dir, _, _ = sample
    metadata = bm.BagMetadata.from_yaml((bag_dir / 'metadata.yaml').read_text())
    with open(bag_dir / 'sample_run_0.mcap', 'rb') as stream:
        summary = make_reader(stream).get_summary()
    for channel in summary.channels.values():
        topic = metadata.topic(channel.topic)
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert bm.qos_profiles_from_yaml(channel.metadata['offered_qos_profiles']) == \
            topic.offered_qos_profiles
        assert channel.metadata['topic_type_hash'] == topic.type_description_hash
        assert topic.type_description_hash == schema.type_hash(topic.type)
    task = metadata.topic('/ompr/task_reference')
    assert task.offered_qos_profiles == [LATCHED, LATCHED]


def test_rosbag2_metadata_record_is_complete(sample):
    bag_dir, _, _ = sample
    with open(bag_dir / 'sample_run_0.mcap', 'rb') as stream:
        records = list(make_reader(stream).iter_metadata())
    assert [r.name for r in records] == ['rosbag2']
    assert set(records[0].metadata) == {'serialized_metadata'}
    stored = bm.BagMetadata.from_serialized(records[0].metadata['serialized_metadata'])
    on_disk = bm.BagMetadata.from_yaml((bag_dir / 'metadata.yaml').read_text())
    assert stored.to_dict() == on_disk.to_dict()


def test_chunks_reach_the_disk_while_writing(tmp_path):
    writer = BagWriter(tmp_path / 'live', chunk_size=4096)
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [OFFER])
    data = message_codec.encode('sensor_msgs/msg/JointState', joint_state(1))
    sizes = []
    for k in range(600):
        writer.write('/joint_states', data, T0 + k)
        sizes.append(os.path.getsize(writer.mcap_path))
    # the file grows chunk by chunk while writing, and by little more than a chunk at a time
    assert sizes[-1] > 20 * 4096
    growth = [b - a for a, b in zip(sizes, sizes[1:]) if b > a]
    assert len(growth) >= 20 and max(growth) < 3 * 4096
    assert writer.durable_message_count <= writer.message_count == 600
    writer.close()


def test_snapshot_describes_flushed_messages(tmp_path):
    writer = BagWriter(tmp_path / 'snap', chunk_size=1 << 20)
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [OFFER])
    data = message_codec.encode('sensor_msgs/msg/JointState', joint_state(1))
    for k in range(50):
        writer.write('/joint_states', data, T0 + k * 10)
    assert writer.durable_message_count == 0
    snapshot = writer.write_metadata_snapshot()
    assert writer.durable_message_count == 50
    on_disk = bm.BagMetadata.from_yaml(
        (tmp_path / 'snap' / bm.SNAPSHOT_FILENAME).read_text())
    assert on_disk.message_count == snapshot.message_count == 50
    assert (on_disk.starting_time_ns, on_disk.duration_ns) == (T0, 490)
    assert on_disk.topic('/joint_states').message_count == 50
    assert not (tmp_path / 'snap' / 'metadata.yaml').exists()     # not complete yet
    final = writer.close()
    assert final.message_count == 50
    assert sorted(os.listdir(tmp_path / 'snap')) == ['metadata.yaml', 'snap_0.mcap']


def test_metadata_yaml_appears_only_when_the_mcap_file_is_complete(tmp_path):
    """A reader that waits for metadata.yaml and then opens the bag always finds a
    complete MCAP file: the writer snapshots while recording (metadata.yaml.partial) and
    writes metadata.yaml last, atomically, after the file is finished and fsynced (before,
    the first snapshot was metadata.yaml itself: 'File end magic is invalid')."""
    import threading
    import time
    from ompr_experiments.core import repair
    bag_dir = tmp_path / 'growing'
    writer = BagWriter(bag_dir, chunk_size=4096)
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [OFFER])
    data = message_codec.encode('sensor_msgs/msg/JointState', joint_state(1))
    seen = {}

    def reader():
        deadline = time.monotonic() + 60.0
        while not (bag_dir / 'metadata.yaml').exists() and time.monotonic() < deadline:
            time.sleep(0.0005)
        seen['complete'] = repair.mcap_is_complete(str(writer.mcap_path))
        try:
            with Reader(bag_dir) as bag:
                seen['count'] = sum(1 for _ in bag.messages())
        except Exception as error:           # e.g. rosbags: 'File end magic is invalid'
            seen['error'] = str(error)

    thread = threading.Thread(target=reader)
    thread.start()
    for k in range(3000):
        writer.write('/joint_states', data, T0 + k * 1000)
        if k % 100 == 99:
            writer.write_metadata_snapshot()
    writer.close()
    thread.join(60.0)
    assert seen == {'complete': True, 'count': 3000}
    assert sorted(os.listdir(bag_dir)) == ['growing_0.mcap', 'metadata.yaml']


def test_close_writes_metadata_after_the_fsynced_file(tmp_path, monkeypatch):
    """The order of close(): the MCAP file is fsynced and closed, then metadata.yaml is
    written to a temporary file, fsynced and renamed, then the directory is fsynced."""
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(('fsync', os.readlink('/proc/self/fd/%d' % fd)))
        return real_fsync(fd)

    def replace(a, b):
        events.append(('replace', os.path.basename(a), os.path.basename(b)))
        return real_replace(a, b)

    writer = BagWriter(tmp_path / 'ordered')
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [OFFER])
    writer.write('/joint_states', message_codec.encode('sensor_msgs/msg/JointState',
                                                       joint_state(1)), T0)
    monkeypatch.setattr(os, 'fsync', fsync)
    monkeypatch.setattr(os, 'replace', replace)
    writer.close()
    monkeypatch.undo()
    steps = [(e[0], os.path.basename(e[1])) if e[0] == 'fsync' else e for e in events]
    assert steps == [('fsync', 'ordered_0.mcap'), ('fsync', 'metadata.yaml.tmp'),
                     ('replace', 'metadata.yaml.tmp', 'metadata.yaml'), ('fsync', 'ordered')]


def test_refuses_to_overwrite(tmp_path):
    (tmp_path / 'used').mkdir()
    (tmp_path / 'used' / 'something').write_text('x')
    with pytest.raises(BagExistsError, match='not empty: refusing to overwrite'):
        BagWriter(tmp_path / 'used')
    (tmp_path / 'afile').write_text('x')
    with pytest.raises(BagExistsError, match='not a directory'):
        BagWriter(tmp_path / 'afile')
    assert os.listdir(tmp_path / 'used') == ['something']
    BagWriter(tmp_path / 'empty_dir_is_fine').close()


def test_usage_errors(tmp_path):
    writer = BagWriter(tmp_path / 'errors')
    with pytest.raises(BagWriterError, match='not registered'):
        writer.write('/nowhere', b'\x00\x01\x00\x00', T0)
    writer.add_topic('/a', 'std_msgs/msg/Header')
    assert writer.add_topic('/a', 'std_msgs/Header') == writer.add_topic('/a',
                                                                          'std_msgs/msg/Header')
    with pytest.raises(BagWriterError, match='already registered'):
        writer.add_topic('/a', 'sensor_msgs/msg/JointState')
    with pytest.raises(schema.SchemaError):
        writer.add_topic('/b', 'no_pkg/msg/Nothing')
    writer.close()
    with pytest.raises(BagWriterError, match='closed'):
        writer.write('/a', b'', T0)
    with pytest.raises(BagWriterError, match='chunk_size'):
        BagWriter(tmp_path / 'tiny', chunk_size=10)


def test_empty_bag(tmp_path):
    metadata = BagWriter(tmp_path / 'empty').close()
    assert metadata.message_count == 0 and metadata.duration_ns == 0
    assert metadata.starting_time_ns == 2 ** 63 - 1
    with Reader(tmp_path / 'empty') as reader:
        assert reader.message_count == 0 and reader.connections == []


def test_codec_round_trip_of_special_values():
    message = contour_error(3)
    data = message_codec.encode('ompr_msgs/msg/ContourError', message)
    decoded = message_codec.decode('ompr_msgs/msg/ContourError', data)
    assert decoded.curvature_radius == math.inf
    assert_same(decoded, message)
    assert np.allclose(decoded.error_frenet, [1e-6, 2e-6, 3e-6], rtol=0, atol=0)
