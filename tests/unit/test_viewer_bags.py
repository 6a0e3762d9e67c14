"""Viewer-ready bags: the batch writer's /ompr/markers and `bag_tool annotate`, read back by
`rosbags` and by the libraries Foxglove opens ROS 2 MCAP files with (@mcap/core,
@foxglove/rosmsg, @foxglove/rosmsg2-serialization, run by node: tests/js/decode_bag.mjs).

Each leg marker ends at the hinges of the joint state it is stamped with (its length is
that state's recorded leg length, 1 um), the trace's colours are the colour scale of the
recorded /ompr/contour_error, and annotate copies every message of a source it leaves
byte for byte as it was, adding the very scene the batch writer draws."""

import hashlib
import json

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from ompr_experiments.cli import bag_tool
from ompr_experiments.core.markers import MarkerOptions
from support import REPO, error_ramp, node_script

NS = 1_000_000_000


def _stamp(header):
    return header.stamp.sec * NS + header.stamp.nanosec


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """A 0.6 s batch arc written twice, with the scene and without; the latter annotated."""
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    from ompr_experiments.core.batch_bag import write_bag
    root = tmp_path_factory.mktemp('viewer_bags')
    params = batch_parameters('arc', 'ff_ccc', str(root / 'unused'), duration=0.6, seed=2)
    data, extras = run_batch_parameters(params, full=True)
    start = 1_797_000_000_000_000_000
    write_bag(data, extras, str(root / 'batch'), start_wall_ns=start,
              robot_yaml=open(data.run['robot_file'], encoding='utf-8').read())
    write_bag(data, extras, str(root / 'plain'), start_wall_ns=start, markers=None,
              robot_yaml=open(data.run['robot_file'], encoding='utf-8').read())
    before = _digests(root / 'plain')
    assert bag_tool.main(['annotate', str(root / 'plain'), '--out',
                          str(root / 'annotated')]) == 0
    return {'batch': root / 'batch', 'plain': root / 'plain', 'annotated': root / 'annotated',
            'plain_digests': before, 'data': data, 'root': root}


def _digests(directory):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in
            sorted(directory.iterdir())}


def _rosbags_messages(bag, topics):
    """{topic: [(log time, decoded message)]} with rosbags, types from the bag's schemas."""
    store = get_typestore(Stores.EMPTY)
    out = {topic: [] for topic in topics}
    with Reader(bag) as reader:
        types = {}
        for connection in reader.connections:
            types.update(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        store.register(types)
        wanted = [c for c in reader.connections if c.topic in topics]
        for connection, timestamp, raw in reader.messages(connections=wanted):
            out[connection.topic].append(
                (timestamp, store.deserialize_cdr(raw, connection.msgtype)))
    return out


def _raw(bag):
    """[(topic, log time, publish time, sequence, bytes)] of the bag's MCAP in file order."""
    path = next(bag.glob('*.mcap'))
    with open(path, 'rb') as stream:
        return [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _, c, m in make_reader(stream).iter_messages(log_time_order=False)]


def _legs(array):
    return {m.id: m for m in array.markers if m.ns == 'legs'}


@pytest.mark.parametrize('which', ['batch', 'annotated'])
def test_leg_markers_end_at_the_hinges_of_the_recorded_joint_state(bags, which):
    messages = _rosbags_messages(bags[which], ['/ompr/markers', '/joint_states'])
    states = {}
    for log_time, state in messages['/joint_states']:
        states.setdefault(_stamp(state.header), (log_time, state))
    arrays = messages['/ompr/markers']
    assert len(arrays) == 34                        # 1.1 s at 30 Hz, from state 0 on
    for log_time, array in arrays:
        legs = _legs(array)
        assert sorted(legs) == [1, 2, 3]
        stamps = {_stamp(m.header) for m in array.markers}
        assert len(stamps) == 1, stamps                 # every marker: the state it draws
        state_log_time, state = states[stamps.pop()]
        assert log_time == state_log_time                # logged with the joint state
        assert {m.header.frame_id for m in array.markers} == {'world'}
        for i, leg in legs.items():
            assert leg.type == 5 and len(leg.points) == 2          # LINE_LIST, two hinges
            a, b = (np.array([p.x, p.y, p.z]) for p in leg.points)
            index = list(state.name).index('ups%d' % i)
            assert abs(np.linalg.norm(b - a) - state.position[index]) < 1e-6


def test_trace_colours_follow_the_recorded_contour_error(bags):
    messages = _rosbags_messages(bags['batch'], ['/ompr/markers', '/ompr/contour_error'])
    errors = {_stamp(m.header): m.magnitude for _, m in messages['/ompr/contour_error']}
    arrays = [array for _, array in messages['/ompr/markers']]
    drawn = [_stamp(_legs(a)[1].header) for a in arrays]
    with_error = [s for s in drawn if s in errors]
    assert len(with_error) == len(drawn) - 1               # all but the final state
    trace = [m for m in arrays[-1].markers if m.ns == 'tool_trace'][0]
    assert len(trace.points) == len(trace.colors) == len(with_error)
    span = MarkerOptions().color_range
    magnitudes = np.array([errors[s] for s in with_error])
    assert np.ptp(magnitudes) > 0.1 * span                 # the colours do vary
    for color, magnitude in zip(trace.colors, magnitudes):
        assert np.allclose((color.r, color.g, color.b), error_ramp(magnitude, span), atol=1e-6)
    # each array's error arrow: that state's recorded error, magnified at the tool
    contour = {_stamp(m.header): m for _, m in messages['/ompr/contour_error']}
    for array, stamp in zip(arrays[:-1], drawn):
        arrow = [m for m in array.markers if m.ns == 'contour_error'][0]
        spindle = [m for m in array.markers if m.ns == 'spindle'][0]
        tail, tip = (np.array([p.x, p.y, p.z]) for p in arrow.points)
        assert np.allclose(tail, [spindle.points[1].x, spindle.points[1].y, spindle.points[1].z])
        assert np.allclose(tip - tail, MarkerOptions().error_gain *
                           np.array(contour[stamp].error_world), atol=1e-9)


def test_annotate_keeps_the_source_and_adds_the_batch_writers_scene(bags):
    assert _digests(bags['plain']) == bags['plain_digests']      # byte for byte
    source, annotated, batch = _raw(bags['plain']), _raw(bags['annotated']), _raw(bags['batch'])
    scene = ('/ompr/markers', '/ompr/velocity_error')
    assert [m for m in annotated if m[0] not in scene] == source     # every message as it was
    assert [m for m in annotated if m[0] in scene] == [m for m in batch if m[0] in scene]
    meta = yaml.safe_load((bags['annotated'] / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['custom_data']['annotated_from'] == str(bags['plain'])
    assert info['custom_data']['strategy'] == 'ff_ccc'              # the source's kept
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts['/ompr/markers'] == counts['/ompr/velocity_error'] == 34
    source_meta = yaml.safe_load((bags['plain'] / 'metadata.yaml').read_text())
    for topic in source_meta['rosbag2_bagfile_information']['topics_with_message_count']:
        same = [t for t in info['topics_with_message_count']
                if t['topic_metadata']['name'] == topic['topic_metadata']['name']]
        assert same == [topic]                  # type, QoS, hash and count of the source


def test_annotate_refuses_before_writing(bags, capsys):
    root = bags['root']
    inside = bags['plain'] / 'sub'
    assert bag_tool.main(['annotate', str(bags['plain']), '--out', str(inside)]) == 1
    assert 'inside the source bag' in capsys.readouterr().err and not inside.exists()
    assert bag_tool.main(['annotate', str(bags['batch']), '--out', str(root / 'again')]) == 1
    assert 'already has /ompr/markers' in capsys.readouterr().err
    assert not (root / 'again').exists()
    assert bag_tool.main(['annotate', str(bags['plain']), '--out', str(root / 'bad'),
                          '--rate', '0']) == 2
    assert 'rate' in capsys.readouterr().err
    before = _digests(bags['batch'])
    assert bag_tool.main(['annotate', str(bags['batch']), '--out', str(root / 'forced'),
                          '--force', '--rate', '10']) == 0
    assert _digests(bags['batch']) == before
    arrays = [m for m in _raw(root / 'forced') if m[0] == '/ompr/markers']
    assert len(arrays) == 12                              # drawn anew at 10 Hz


def test_foxglove_libraries_decode_every_message(bags):
    """@mcap/core reads the file, @foxglove/rosmsg parses every schema, and
    @foxglove/rosmsg2-serialization decodes every message, as Foxglove does."""
    bag = bags['annotated']
    out = node_script('decode_bag.mjs', next(bag.glob('*.mcap')), '--topic', '/ompr/markers',
                      '--topic', '/joint_states', '--topic', '/ompr/velocity_error')
    assert out['profile'] == 'ros2'
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    expected = {t['topic_metadata']['name']: t['message_count']
                for t in meta['topics_with_message_count']}
    assert {topic: info['count'] for topic, info in out['topics'].items()} == expected
    assert out['messageCount'] == meta['message_count']
    assert out['topics']['/ompr/markers']['schema'] == 'visualization_msgs/msg/MarkerArray'
    states = {}
    for entry in out['decoded']['/joint_states']:
        stamp = entry['message']['header']['stamp']
        states.setdefault(stamp['sec'] * NS + stamp['nanosec'], entry['message'])
    reference = _rosbags_messages(bag, ['/ompr/markers'])['/ompr/markers']
    assert len(out['decoded']['/ompr/markers']) == len(reference) == 34
    for entry, (_, mine) in zip(out['decoded']['/ompr/markers'], reference):
        decoded = entry['message']['markers']
        assert [(m['ns'], m['id'], m['type']) for m in decoded] == \
            [(m.ns, m.id, m.type) for m in mine.markers]
        for m, r in zip(decoded, mine.markers):
            assert np.allclose([[p['x'], p['y'], p['z']] for p in m['points']],
                               [[p.x, p.y, p.z] for p in r.points], rtol=0, atol=0)
            assert m['text'] == r.text
        for m in decoded:
            if m['ns'] == 'legs':
                stamp = m['header']['stamp']
                state = states[stamp['sec'] * NS + stamp['nanosec']]
                a, b = (np.array([p['x'], p['y'], p['z']]) for p in m['points'])
                length = state['position'][state['name'].index('ups%d' % m['id'])]
                assert abs(np.linalg.norm(b - a) - length) < 1e-6
    velocity = out['decoded']['/ompr/velocity_error']
    assert len(velocity) == 34 and velocity[0]['message']['header']['frame_id'] == 'world'
    json.dumps(out)                                       # plain JSON all the way down


CONFIG = REPO / 'ompr_ws' / 'src' / 'ompr_experiments' / 'config'


def _leaves(node):
    if isinstance(node, str):
        return [node]
    return _leaves(node['first']) + _leaves(node['second'])


def _field(message, path):
    """The value at a Foxglove message path's field part ('vector.x', 'effort[0]')."""
    for part in path.split('.'):
        name, _, index = part.partition('[')
        message = getattr(message, name)
        if index:
            message = message[int(index.rstrip(']'))]
    return message


def test_foxglove_layout_shows_the_scene_and_plots_recorded_fields(bags):
    layout = json.loads((CONFIG / 'foxglove_layout.json').read_text())
    panels = layout['configById']
    assert sorted(_leaves(layout['layout'])) == sorted(panels)     # each panel placed once
    three_d = panels['3D!ompr']
    assert three_d['followTf'] == 'world' and three_d['topics']['/ompr/markers']['visible']
    first = {}
    for topic, _, _, _, data in _raw(bags['batch']):
        first.setdefault(topic, data)
    from ompr_experiments.core import message_codec
    from ompr_experiments.core.recorded_topics import GRAPH_TOPICS_BY_NAME
    plotted = set()
    for name, config in panels.items():
        if not name.startswith('Plot!'):
            continue
        for path in config['paths']:
            topic, _, field = path['value'].partition('.')
            message = message_codec.decode(GRAPH_TOPICS_BY_NAME[topic].type, first[topic])
            assert isinstance(float(_field(message, field)), float), path['value']
            assert path['timestampMethod'] == 'receiveTime'
            plotted.add(path['value'])
    assert {'/ompr/contour_error.magnitude', '/ompr/velocity_error.vector.x',
            '/ompr/velocity_error.vector.y', '/joint_states.effort[0]',
            '/joint_states.effort[1]', '/joint_states.effort[2]'} <= plotted


def test_rviz_config_shows_the_markers_in_the_world_frame(bags):
    config = yaml.safe_load((CONFIG / 'ompr_markers.rviz').read_text())
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'world'
    display = [d for d in manager['Displays']
               if d['Class'] == 'rviz_default_plugins/MarkerArray'][0]
    assert display['Topic']['Value'] == '/ompr/markers'
    # the recorded publisher's QoS (reliable, volatile) serves this subscription
    assert display['Topic']['Reliability Policy'] == 'Reliable'
    assert display['Topic']['Durability Policy'] == 'Volatile'
    arrays = _rosbags_messages(bags['batch'], ['/ompr/markers'])['/ompr/markers']
    drawn = {m.ns for _, array in arrays for m in array.markers}
    assert set(display['Namespaces']) == drawn
