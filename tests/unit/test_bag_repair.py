"""bag_tool repair: a truncated MCAP (killed recorder) gives back every complete chunk."""

import json
import os
import shutil
import struct
import sys

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from ompr_experiments.cli import bag_tool
from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.core import message_codec, repair
from ompr_experiments.core.bag_writer import BagWriter

sys.path.insert(0, os.path.dirname(__file__))
from test_bag_writer import OFFER, assert_same, joint_state, write_sample_bag  # noqa: E402


@pytest.fixture(scope='module')
def complete(tmp_path_factory):
    """A complete bag and the layout of its chunks: [(end offset, [(topic, log, data)])]."""
    bag_dir = tmp_path_factory.mktemp('complete') / 'killed_run'
    write_sample_bag(bag_dir, chunk_size=6000)
    path = bag_dir / 'killed_run_0.mcap'
    chunks = []
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    topics = {cid: c.topic for cid, c in summary.channels.items()}
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        with open(path, 'rb') as stream:
            stream.seek(index.chunk_start_offset)
            record = stream.read(index.chunk_length)
        records = _chunk_messages(record)
        chunks.append((index.chunk_start_offset + index.chunk_length,
                       [(topics[cid], log, data) for cid, log, data in records]))
    return bag_dir, chunks


def _chunk_messages(record):
    """(channel, log_time, data) of the message records of one whole chunk record."""
    body = record[9:]
    offset = 8 + 8 + 8 + 4
    (compression_length,) = struct.unpack_from('<I', body, offset)
    offset += 4 + compression_length + 8
    out = []
    while offset < len(body):
        opcode = body[offset]
        (length,) = struct.unpack_from('<Q', body, offset + 1)
        inner = body[offset + 9:offset + 9 + length]
        if opcode == 0x05:
            channel, _, log_time, _ = struct.unpack_from('<HIQQ', inner)
            out.append((channel, log_time, inner[22:]))
        offset += 9 + length
    return out


def _killed_copy(complete, tmp_path, cut, name='killed_run', metadata=True):
    source, _ = complete
    target = tmp_path / name
    shutil.copytree(source, target)
    if name != 'killed_run':
        os.rename(target / 'killed_run_0.mcap', target / ('%s_0.mcap' % name))
    path = target / ('%s_0.mcap' % name)
    with open(path, 'r+b') as stream:
        stream.truncate(cut)
    if not metadata:
        os.remove(target / 'metadata.yaml')
    return target, path


def _read_all(bag_dir):
    with Reader(bag_dir) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        messages = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    return counts, messages


@pytest.mark.parametrize('where', ['mid_chunk', 'after_chunk', 'mid_message_index',
                                   'summary_lost', 'few_bytes_in'])
def test_recovers_every_complete_chunk(complete, tmp_path, where):
    _, chunks = complete
    ends = [end for end, _ in chunks]
    cut = {'mid_chunk': ends[5] - 1000, 'after_chunk': ends[5],
           'mid_message_index': ends[5] + 7, 'summary_lost': ends[-1] + 40,
           'few_bytes_in': 60}[where]
    bag_dir, path = _killed_copy(complete, tmp_path, cut)
    assert not repair.mcap_is_complete(str(path))
    expected = [m for end, messages in chunks if end <= cut for m in messages]

    report = repair.repair_bag(bag_dir)

    assert report.action == 'repaired' and not report.scan.complete
    assert report.messages_recovered == len(expected)
    assert report.scan.chunks_ok == sum(1 for end in ends if end <= cut)
    counts, messages = _read_all(bag_dir)
    assert sum(counts.values()) == len(expected)
    assert sorted((topic, log, data) for topic, log, data in messages) == sorted(expected)
    metadata = bm.BagMetadata.from_yaml((bag_dir / 'metadata.yaml').read_text())
    assert metadata.message_count == len(expected)
    for topic in metadata.topics:
        assert topic.message_count == counts[topic.name] == report.recovered[topic.name]
    assert sorted(os.listdir(bag_dir)) == ['killed_run_0.mcap', 'killed_run_0.mcap.orig',
                                           'metadata.yaml', 'metadata.yaml.orig']
    assert os.path.getsize(bag_dir / 'killed_run_0.mcap.orig') == cut
    # the repaired file is a complete MCAP with the same channels, QoS and schemas
    assert repair.mcap_is_complete(str(path))
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        for _, channel, message, decoded in reader.iter_decoded_messages():
            assert channel.metadata['offered_qos_profiles'] == bm.qos_profiles_to_yaml(
                metadata.topic(channel.topic).offered_qos_profiles)
        assert [r.name for r in reader.iter_metadata()] == ['rosbag2']


def test_partial_chunk_is_counted_as_lost(complete, tmp_path):
    _, chunks = complete
    end, messages = chunks[3]
    start = chunks[2][0]
    # keep the chunk header and most of its records: count the records that were complete
    cut = start + (end - start) * 3 // 4
    bag_dir, _ = _killed_copy(complete, tmp_path, cut)
    report = repair.repair_bag(bag_dir)
    assert report.scan.lost_chunk_compression == ''
    assert 0 < report.scan.lost_messages_seen < len(messages)
    assert report.scan.lost_bytes == cut - report.scan.good_until > 0
    assert report.snapshot_message_count is not None
    assert report.lost_vs_snapshot == report.snapshot_message_count - report.messages_recovered
    text = '\n'.join(report.summary_lines())
    assert 'complete message records' in text and 'recovered %d messages' % \
        report.messages_recovered in text


def test_corrupt_chunk_stops_the_recovery(complete, tmp_path):
    _, chunks = complete
    bag_dir, path = _killed_copy(complete, tmp_path, chunks[8][0])
    with open(path, 'r+b') as stream:         # flip a byte in the data of the 5th chunk
        stream.seek(chunks[4][0] - 300)
        byte = stream.read(1)
        stream.seek(-1, os.SEEK_CUR)
        stream.write(bytes([byte[0] ^ 0xFF]))
    report = repair.repair_bag(bag_dir)
    assert report.scan.chunks_ok == 4
    assert 'CRC mismatch' in report.scan.stop_reason
    assert report.messages_recovered == sum(len(m) for _, m in chunks[:4])


def test_killed_writer_without_metadata(tmp_path):
    """What SIGKILL leaves: no footer, no metadata.yaml; messages of the flushed chunks."""
    writer = BagWriter(tmp_path / 'crash', chunk_size=2048, custom_data={'strategy': 'pid'})
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [OFFER])
    written = []
    for k in range(400):
        data = message_codec.encode('sensor_msgs/msg/JointState', joint_state(k))
        writer.write('/joint_states', data, 10 ** 18 + k)
        written.append(data)
    flushed = writer.durable_message_count
    writer.abort()                          # no summary, nothing after the last chunk
    assert not os.path.exists(tmp_path / 'crash' / 'metadata.yaml')
    report = repair.repair_bag(tmp_path / 'crash', backup=False)
    assert report.messages_recovered == flushed > 300
    assert report.old_metadata_error == 'no metadata.yaml'
    assert sorted(os.listdir(tmp_path / 'crash')) == ['crash_0.mcap', 'metadata.yaml']
    counts, messages = _read_all(tmp_path / 'crash')
    assert counts == {'/joint_states': flushed}
    assert [data for _, _, data in messages] == written[:flushed]
    decoded = message_codec.decode('sensor_msgs/msg/JointState', messages[-1][2])
    assert_same(decoded, joint_state(flushed - 1))
    metadata = bm.BagMetadata.from_yaml((tmp_path / 'crash' / 'metadata.yaml').read_text())
    assert metadata.custom_data['repaired_by_bag_tool'].startswith('recovered %d' % flushed)


def test_complete_bag_needs_nothing_unless_forced(complete, tmp_path):
    source, _ = complete
    bag_dir = tmp_path / 'killed_run'
    shutil.copytree(source, bag_dir)
    report = repair.repair_bag(bag_dir)
    assert report.action == 'nothing_to_do'
    assert sorted(os.listdir(bag_dir)) == ['killed_run_0.mcap', 'metadata.yaml']
    forced = repair.repair_bag(bag_dir, force=True)
    assert forced.action == 'repaired' and forced.scan.complete
    assert forced.messages_recovered == report.snapshot_message_count
    # a complete MCAP whose metadata.yaml is gone gets a new one
    os.remove(bag_dir / 'metadata.yaml')
    rebuilt = repair.repair_bag(bag_dir, backup=False)
    assert rebuilt.action == 'repaired' and rebuilt.messages_recovered == \
        forced.messages_recovered
    assert rebuilt.metadata.custom_data['strategy'] == 'ff_ccc'   # from the rosbag2 record


def test_errors(tmp_path, capsys):
    with pytest.raises(repair.RepairError, match='does not exist'):
        repair.repair_bag(tmp_path / 'nowhere')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(repair.RepairError, match='no .mcap file'):
        repair.repair_bag(tmp_path / 'empty')
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'junk_0.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(repair.RepairError, match='not an MCAP file'):
        repair.repair_bag(tmp_path / 'junk')
    assert bag_tool.main(['repair', str(tmp_path / 'junk')]) == 1
    assert 'bag_tool repair: error:' in capsys.readouterr().err
    assert os.listdir(tmp_path / 'junk') == ['junk_0.mcap']     # nothing left behind


def test_command_line(complete, tmp_path, capsys):
    _, chunks = complete
    bag_dir, _ = _killed_copy(complete, tmp_path, chunks[2][0] + 100, name='cli_run')
    assert bag_tool.main(['repair', str(bag_dir), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['action'] == 'repaired' and report['chunks_recovered'] == 3
    assert report['messages_recovered'] == sum(len(m) for _, m in chunks[:3])
    assert bag_tool.main(['repair', str(bag_dir)]) == 0
    assert 'nothing to repair' in capsys.readouterr().out


def test_a_killed_recording_has_only_its_snapshot_and_repair_finishes_it(complete, tmp_path):
    """What a recorder killed now leaves: the truncated MCAP and metadata.yaml.partial, no
    metadata.yaml (written only when the bag is complete). Repair keeps the snapshot's
    custom data, compares with its count, and writes metadata.yaml last."""
    _, chunks = complete
    bag_dir, path = _killed_copy(complete, tmp_path, chunks[5][0] - 1000)
    os.replace(bag_dir / 'metadata.yaml', bag_dir / bm.SNAPSHOT_FILENAME)
    snapshot = bm.BagMetadata.from_yaml((bag_dir / bm.SNAPSHOT_FILENAME).read_text())
    report = repair.repair_bag(bag_dir)
    assert report.action == 'repaired'
    assert report.snapshot_message_count == snapshot.message_count
    assert sorted(os.listdir(bag_dir)) == ['killed_run_0.mcap', 'killed_run_0.mcap.orig',
                                           'metadata.yaml', 'metadata.yaml.partial.orig']
    metadata = bm.BagMetadata.from_yaml((bag_dir / 'metadata.yaml').read_text())
    custom = dict(metadata.custom_data)
    assert custom.pop('repaired_by_bag_tool').startswith('recovered')
    assert custom == snapshot.custom_data
    assert repair.mcap_is_complete(str(path))
    assert repair.repair_bag(bag_dir).action == 'nothing_to_do'
