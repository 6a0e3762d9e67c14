"""`ros2 bag info` (Jazzy) output from metadata.yaml, compared field by field."""

import os
import re
import subprocess
import sys
import time

import pytest
import yaml

from ompr_experiments.cli import bag_tool
from ompr_experiments.core import bag_info
from ompr_experiments.core import bag_metadata as bm
from ompr_experiments.core.bag_writer import BagWriter

sys.path.insert(0, os.path.dirname(__file__))
from test_bag_writer import write_sample_bag  # noqa: E402
from support import REPO

FALLBACK_DIR = str(REPO / 'tools' / 'ros2_fallback')
FALLBACK_ROS2 = os.path.join(FALLBACK_DIR, 'bin', 'ros2')


@pytest.fixture
def utc(monkeypatch):
    monkeypatch.setenv('TZ', 'UTC')
    time.tzset()
    yield
    monkeypatch.undo()
    time.tzset()


@pytest.fixture(scope='module')
def sample(tmp_path_factory):
    bag_dir = tmp_path_factory.mktemp('info') / 'info_run'
    write_sample_bag(bag_dir)
    return bag_dir


def _fallback():
    sys.path.insert(0, FALLBACK_DIR)
    try:
        from ros2_fallback import bag_info as fallback
    finally:
        sys.path.remove(FALLBACK_DIR)
    return fallback


def test_exact_text(tmp_path, utc):
    """The literal layout of rosbag2_py's format_bag_meta_data (Jazzy 0.26)."""
    metadata = bm.BagMetadata(
        duration_ns=22_031_464_610, starting_time_ns=1_764_769_520_641_051_266,
        message_count=1383, relative_file_paths=['subset_0.mcap'], bag_size=106_496,
        topics=[bm.TopicInformation('/turtle1/pose', 'turtlesim/msg/Pose', message_count=1378),
                bm.TopicInformation('/turtle1/cmd_vel', 'geometry_msgs/msg/Twist',
                                    message_count=5)])
    assert bag_info.format_bag_info(metadata) == (
        '\n'
        'Files:             subset_0.mcap\n'
        'Bag size:          104.0 KiB\n'
        'Storage id:        mcap\n'
        'ROS Distro:        jazzy\n'
        'Duration:          22.031464610s\n'
        'Start:             Dec  3 2025 13:45:20.641051266 (1764769520.641051266)\n'
        'End:               Dec  3 2025 13:45:42.672515876 (1764769542.672515876)\n'
        'Messages:          1383\n'
        'Topic information: Topic: /turtle1/cmd_vel | Type: geometry_msgs/msg/Twist | '
        'Count: 5 | Serialization Format: cdr\n'
        '                   Topic: /turtle1/pose | Type: turtlesim/msg/Pose | Count: 1378 | '
        'Serialization Format: cdr\n'
        'Service:           0\n'
        'Service information: ')


def test_field_by_field_against_metadata_yaml(sample, utc, capsys):
    assert _fallback().main([str(sample)]) == 0
    out = capsys.readouterr().out
    info = yaml.safe_load((sample / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    lines = out.split('\n')
    assert lines[0] == '' and lines[-1] == '' and lines[-2] == 'Service information: '
    fields = {}
    for line in lines[1:]:
        match = re.match(r'^([A-Za-z ]+):\s+(.*)$', line)
        if match and not line.startswith(' '):
            fields.setdefault(match.group(1), match.group(2))
    assert fields['Files'] == info['relative_file_paths'][0]
    size = sum(os.path.getsize(sample / f) for f in os.listdir(sample))
    assert fields['Bag size'] == bag_info.format_file_size(size)
    assert fields['Storage id'] == info['storage_identifier']
    assert fields['ROS Distro'] == info['ros_distro']
    duration = info['duration']['nanoseconds']
    assert fields['Duration'] == '%d.%09ds' % (duration // 10 ** 9, duration % 10 ** 9)
    start = info['starting_time']['nanoseconds_since_epoch']
    for key, ns in (('Start', start), ('End', start + duration)):
        stamp = re.search(r'\((\d+)\.(\d{9})\)$', fields[key])
        assert int(stamp.group(1)) * 10 ** 9 + int(stamp.group(2)) == ns
        assert fields[key].startswith(time.strftime('%b %e %Y %H:%M:%S',
                                                    time.gmtime(ns // 10 ** 9)))
    assert int(fields['Messages']) == info['message_count']
    topic_lines = [l for l in lines if 'Topic: ' in l]
    assert topic_lines[0].startswith('Topic information: Topic: ')
    assert all(l.startswith(' ' * 19 + 'Topic: ') for l in topic_lines[1:])
    parsed = [re.search(r'Topic: (\S+) \| Type: (\S+) \| Count: (\d+) \| Serialization Format: '
                        r'(\S+)$', l).groups() for l in topic_lines]
    expected = sorted((t['topic_metadata']['name'], t['topic_metadata']['type'],
                       str(t['message_count']), t['topic_metadata']['serialization_format'])
                      for t in info['topics_with_message_count'])
    assert parsed == expected                  # sorted by name, like --sort name (default)
    assert fields['Service'] == '0'


def test_sort_and_topic_names(sample, capsys):
    metadata = bag_info.read_metadata(sample)
    by_count = bag_info.format_bag_info(metadata, sort='count')
    counts = [int(c) for c in re.findall(r'Count: (\d+)', by_count)]
    assert counts == sorted(counts)
    by_type = re.findall(r'Type: (\S+)', bag_info.format_bag_info(metadata, sort='type'))
    assert by_type == sorted(by_type)
    assert _fallback().main(['-t', str(sample)]) == 0
    assert capsys.readouterr().out.split() == sorted(t.name for t in metadata.topics)


def test_services_are_listed_apart(utc):
    metadata = bm.BagMetadata(
        starting_time_ns=10 ** 18, message_count=7, relative_file_paths=['a_0.mcap'],
        topics=[bm.TopicInformation('/x', 'std_msgs/msg/String', message_count=3),
                bm.TopicInformation('/srv_b/_service_event', 'pkg/srv/B_Event', message_count=1),
                bm.TopicInformation('/srv_a/_service_event', 'pkg/srv/A_Event', message_count=3)])
    text = bag_info.format_bag_info(metadata)
    assert 'Messages:          3\n' in text
    assert text.endswith(
        'Service:           2\n'
        'Service information: Service: /srv_a | Type: pkg/srv/A | Event Count: 3 | '
        'Serialization Format: cdr\n'
        '                     Service: /srv_b | Type: pkg/srv/B | Event Count: 1 | '
        'Serialization Format: cdr\n')
    assert bag_info.format_topic_names(metadata) == '/x'


@pytest.mark.parametrize('size, text', [(0, '0 B'), (1023, '1023 B'), (1024, '1.0 KiB'),
                                        (1536, '1.5 KiB'), (1048576, '1.0 MiB'),
                                        (5 * 1024 ** 3 + 1, '5.0 GiB'),
                                        (3 * 1024 ** 5, '3072.0 TiB')])
def test_file_size(size, text):
    assert bag_info.format_file_size(size) == text


def test_durations(utc):
    assert bag_info.format_duration(5_000_000)['time_in_sec'] == '0.005000000'
    assert bag_info.format_duration(0)['time_in_sec'] == '0.000000000'
    empty = bag_info.format_time_point(2 ** 63 - 1)    # an empty bag (rosbag2 writes max)
    assert empty == 'Apr 11 2262 23:47:16.854775807 (9223372036.854775807)'


def test_empty_and_unknown_distro(tmp_path, utc):
    BagWriter(tmp_path / 'nothing').close()
    metadata = bag_info.read_metadata(tmp_path / 'nothing')
    text = bag_info.format_bag_info(metadata)
    assert 'Messages:          0\nTopic information: \nService:           0\n' in text
    metadata.ros_distro = ''
    assert 'ROS Distro:        unknown\n' in bag_info.format_bag_info(metadata)


def test_errors_name_the_problem(tmp_path, capsys, sample):
    fallback = _fallback()
    assert fallback.main([str(tmp_path / 'missing')]) == 2
    assert "Bag path '%s' does not exist!" % (tmp_path / 'missing') in capsys.readouterr().err
    (tmp_path / 'no_metadata').mkdir()
    assert fallback.main([str(tmp_path / 'no_metadata')]) == 1
    assert 'Could not find metadata in bag directory %s' % (tmp_path / 'no_metadata') in \
        capsys.readouterr().err
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information:\n  version: [9\n')
    assert fallback.main([str(broken)]) == 1
    err = capsys.readouterr().err
    assert 'Exception on parsing info file' in err and 'not valid YAML' in err
    text = (sample / 'metadata.yaml').read_text().replace('  storage_identifier: mcap\n', '')
    (broken / 'metadata.yaml').write_text(text)
    assert fallback.main([str(broken)]) == 1
    assert "missing key 'storage_identifier'" in capsys.readouterr().err
    assert fallback.main([str(sample), '--sort', 'size']) == 2
    assert fallback.main([str(sample), '-v']) == 1


def test_single_mcap_file(sample, utc):
    metadata = bag_info.read_metadata(sample / 'info_run_0.mcap')
    from_dir = bag_info.read_metadata(sample)
    assert metadata.message_count == from_dir.message_count
    assert metadata.ros_distro == 'jazzy'
    assert [(t.name, t.message_count) for t in sorted(metadata.topics, key=lambda t: t.name)] \
        == [(t.name, t.message_count) for t in sorted(from_dir.topics, key=lambda t: t.name)]
    assert metadata.relative_file_paths == [str(sample / 'info_run_0.mcap')]


def test_bag_tool_and_fallback_ros2_print_the_same(sample):
    env = dict(os.environ, TZ='UTC')
    ros2 = subprocess.run([sys.executable, FALLBACK_ROS2, 'bag', 'info', str(sample)],
                          capture_output=True, text=True, env=env, timeout=60)
    tool = subprocess.run([sys.executable, '-m', 'ompr_experiments.cli.bag_tool', 'info',
                           str(sample)], capture_output=True, text=True, env=env, timeout=60)
    assert ros2.returncode == tool.returncode == 0, ros2.stderr + tool.stderr
    assert ros2.stdout == tool.stdout
    assert ros2.stdout.startswith('\nFiles:             info_run_0.mcap\n')


def test_bag_tool_strips_ros_args(sample, capsys):
    assert bag_tool.main(['info', str(sample), '--ros-args', '-r', '__node:=x']) == 0
    assert 'Files:             info_run_0.mcap' in capsys.readouterr().out
