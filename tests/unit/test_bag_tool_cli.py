"""bag_tool on what users hand it: `export` writes every topic of the bag (/clock,
/diagnostics, /ompr/path too, checked against what `rosbags` reads), `surface` prints
RMS, PV and MSF in its text output (the numbers of --json), `report` and `compare` warn
when a bag does not hold a whole run (interrupted, repaired) and when runs that are not
the paper's experiment are set beside its figures."""

import csv
import dataclasses
import json
import math
import os
import shutil
import types

import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from ompr_experiments.bag_reader import read_run
from ompr_experiments.cli import bag_tool
from ompr_experiments.cli.bag_warnings import completeness_warnings, paper_warnings
from ompr_experiments.core.bag_writer import BagWriter
from ompr_experiments.core.recorded_topics import GRAPH_TOPICS_BY_NAME

MS = 1_000_000
T0 = 1_797_000_000_000_000_000


def _tool(capsys, *args):
    code = bag_tool.main([str(a) for a in args])
    printed = capsys.readouterr()
    return code, printed.out, printed.err


@pytest.fixture(scope='module')
def short_bag(arc_batch_bag):
    """A batch run's bag (conftest: the arc, 0.5 s + 0.5 s settle, ff_ccc, several chunks
    for repair); read-only: a test that changes it works on a copy."""
    return arc_batch_bag[0]


# ------------------------------------------------------------------------- export
def _put(writer, topic, message, log_time):
    info = GRAPH_TOPICS_BY_NAME[topic]
    writer.write_message(topic, info.type, message, log_time, log_time,
                         [info.offered_profile()])


def _header(ns, frame_id='world'):
    return {'stamp': {'sec': ns // 10 ** 9, 'nanosec': ns % 10 ** 9}, 'frame_id': frame_id}


@pytest.fixture(scope='module')
def other_topics_bag(tmp_path_factory):
    """/clock, /diagnostics (statuses with different keys), /ompr/path and an /ompr/fault
    channel without messages."""
    path = tmp_path_factory.mktemp('bags') / 'others'
    writer = BagWriter(str(path))
    for k in range(5):
        _put(writer, '/clock', {'clock': {'sec': 0, 'nanosec': k * MS}}, T0 + k * MS)
    for k in range(2):
        _put(writer, '/diagnostics', {'header': _header(k * 10 * MS), 'status': [
            {'level': 0, 'name': 'plant', 'message': 'running', 'hardware_id': 'sim',
             'values': [{'key': 'late', 'value': str(k)}, {'key': 'missing', 'value': '0'}]},
            {'level': 1, 'name': 'timing', 'message': 'slow', 'hardware_id': 'sim',
             'values': [{'key': 'held', 'value': '3'}] * (k + 1)}]}, T0 + (10 + k) * MS)
    poses = [{'header': _header(i * 20 * MS), 'pose': {
        'position': {'x': 0.01 * i, 'y': -0.2, 'z': 1.097},
        'orientation': {'x': 0.0, 'y': 0.0, 'z': math.sin(0.1 * i), 'w': math.cos(0.1 * i)}}}
        for i in range(7)]
    _put(writer, '/ompr/path', {'header': _header(0), 'poses': poses}, T0)
    info = GRAPH_TOPICS_BY_NAME['/ompr/fault']
    writer.add_topic('/ompr/fault', info.type, [info.offered_profile()])
    writer.close()
    return path


def _rosbags(bag):
    out = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, log_time, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (log_time, reader.deserialize(raw, connection.msgtype)))
    return out


def _rows(path):
    with open(path, newline='', encoding='utf-8') as stream:
        rows = list(csv.DictReader(stream))
    with open(path, newline='', encoding='utf-8') as stream:
        header = next(csv.reader(stream))
    return header, rows


def test_export_writes_every_topic_of_the_bag(other_topics_bag, tmp_path, capsys):
    code, printed, err = _tool(capsys, 'export', other_topics_bag, '--out', tmp_path)
    assert code == 0, err
    assert sorted(os.listdir(tmp_path)) == ['clock.csv', 'diagnostics.csv', 'ompr__fault.csv',
                                            'ompr__path.csv']
    expected = _rosbags(other_topics_bag)
    header, rows = _rows(tmp_path / 'clock.csv')
    assert header == ['log_time_ns', 'clock.sec', 'clock.nanosec']
    assert [(int(r['log_time_ns']), int(r['clock.nanosec'])) for r in rows] == \
        [(t, m.clock.nanosec) for t, m in expected['/clock']]
    header, rows = _rows(tmp_path / 'diagnostics.csv')
    want = [(t, s.name, s.message, v.key, v.value) for t, m in expected['/diagnostics']
            for s in m.status for v in s.values]
    assert [(int(r['log_time_ns']), r['name'], r['message'], r['key'], r['value'])
            for r in rows] == want
    assert {r['name']: int(r['level']) for r in rows} == {'plant': 0, 'timing': 1}
    header, rows = _rows(tmp_path / 'ompr__path.csv')
    path = expected['/ompr/path'][-1][1]
    assert len(rows) == len(path.poses) == 7
    for row, pose in zip(rows, path.poses):
        assert float(row['position.x']) == pose.pose.position.x
        assert float(row['orientation.z']) == pose.pose.orientation.z
    header, rows = _rows(tmp_path / 'ompr__fault.csv')      # no message: the columns only
    assert rows == [] and header[0] == 'log_time_ns' and 'code' in header
    assert '/ompr/fault: 0 rows' in printed and '/diagnostics: %d rows' % len(want) in printed


def test_export_of_clock_alone(other_topics_bag, tmp_path, capsys):
    code, printed, err = _tool(capsys, 'export', other_topics_bag, '--out', tmp_path,
                               '--topics', '/clock')
    assert code == 0, err
    assert os.listdir(tmp_path) == ['clock.csv'] and '/clock: 5 rows' in printed
    code, _, err = _tool(capsys, 'export', other_topics_bag, '--out', tmp_path / 'x',
                         '--topics', '/tf')
    assert code == 1 and 'the bag has no topic /tf' in err and '/clock' in err


# ------------------------------------------------------------------------- surface
def test_surface_text_prints_rms_pv_and_msf_of_the_json(short_bag, capsys):
    code, text, err = _tool(capsys, 'surface', short_bag)
    assert code == 0, err
    code, printed, err = _tool(capsys, 'surface', short_bag, '--json')
    error = json.loads(printed)['error']
    values = dict(line.split(None, 1) for line in text.splitlines()[1:])
    for key in ('rms_nm', 'pv_nm', 'msf_rms_nm'):
        assert float(values['error.' + key]) == pytest.approx(error[key], rel=1e-5), key
    assert text.splitlines()[0].startswith('surface error in the clear aperture: RMS ')
    assert 'PV' in text.splitlines()[0] and 'MSF RMS' in text.splitlines()[0]


# ------------------------------------------------------------------------- warnings
def _cut(data, end):
    """RunData of `data` up to sim time `end` (what a run stopped there records)."""
    keep = data.time <= end + 1e-12
    tool = data.tool_time <= end + 1e-12
    return dataclasses.replace(data, time=data.time[keep], position=data.position[keep],
                               velocity=data.velocity[keep], effort=data.effort[keep],
                               tool_time=data.tool_time[tool],
                               tool_position=data.tool_position[tool],
                               tool_velocity=data.tool_velocity[tool])


def test_a_complete_run_has_no_warning_and_a_cut_one_is_incomplete(short_bag):
    data = read_run(str(short_bag))
    assert completeness_warnings(str(short_bag), data) == []
    # the plant's last state: K = ceil((0.5 s reference + 0.5 s settle) / 1 ms) -> 1.0 s
    assert data.time[-1] == pytest.approx(1.0)
    (text,) = completeness_warnings(str(short_bag), _cut(data, 0.6))
    assert text.startswith('incomplete run: the plant states end at t = 0.600 s, before '
                           "the run's last step at 1.000 s (60 % of it)")


def test_report_warns_on_a_killed_then_repaired_recording(short_bag, tmp_path, capsys):
    bag = tmp_path / short_bag.name
    shutil.copytree(short_bag, bag)
    mcap = bag / ('%s_0.mcap' % short_bag.name)
    size = mcap.stat().st_size
    with open(mcap, 'r+b') as stream:                   # what SIGKILL of the recorder leaves
        stream.truncate(int(size * 0.6))
    (bag / 'metadata.yaml').unlink()
    code, _, err = _tool(capsys, 'repair', bag)
    assert code == 0, err
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert 'repaired_by_bag_tool' in meta['custom_data']
    code, printed, err = _tool(capsys, 'report', bag, '--brief')
    assert code == 0, err
    assert 'bag_tool report: warning: repaired by `bag_tool repair`' in err
    assert 'bag_tool report: warning: incomplete run' in err
    assert printed.startswith('arc ff_ccc: max contour error')
    code, printed, err = _tool(capsys, 'report', bag, '--json')
    assert any(w.startswith('repaired') for w in json.loads(printed)['warnings'])


def _matrix_run(path, strategy='pid', **overrides):
    """What paper_warnings reads of a run: path, strategy and the task reference."""
    from ompr_contour_ctrl.core.trajectories import plan_trajectory
    from ompr_experiments.paper import default_config_file, load_paper_config
    planner = dict(load_paper_config(default_config_file())['paths'][path]['planner'])
    planner.update(overrides)
    return types.SimpleNamespace(path=path, strategy=strategy,
                                 task=plan_trajectory(path, **planner).samples)


def test_compare_warns_on_runs_that_are_not_the_papers_experiment(short_bag, tmp_path,
                                                                 capsys):
    from ompr_experiments.paper import default_config_file, load_paper_config
    config = load_paper_config(default_config_file())
    paper = [('b%d' % i, _matrix_run(p, s)) for i, (p, s) in
             enumerate([('line', 'pid'), ('arc', 'ff_ccc'), ('spiral', 'ccc')])]
    assert paper_warnings(paper, config) == []
    constant = _matrix_run('arc', time_scaling='constant')
    (text,) = paper_warnings([('c', constant)], config)
    assert "time_scaling constant (the paper's smooth)" in text
    assert paper_warnings([('e', _matrix_run('arc', duration=10.0))],
                          config)[0].startswith("e (arc pid) is not the paper's experiment: "
                                                "duration 10.0 s (the paper's 20.0 s)")
    code, table, err = _tool(capsys, 'compare', short_bag, '--json', tmp_path / 'r.json')
    assert code == 0, err
    assert "is not the paper's experiment: duration 0.5 s (the paper's 20.0 s)" in err
    assert '- warning: %s (arc ff_ccc) is not the paper' % short_bag in table
    assert json.loads((tmp_path / 'r.json').read_text())['warnings']


def test_compare_warns_on_runs_of_one_path_with_different_durations():
    from ompr_experiments.paper import default_config_file, load_paper_config
    config = load_paper_config(default_config_file())
    texts = paper_warnings([('a', _matrix_run('arc')), ('b', _matrix_run('arc', duration=5.0))],
                           config)
    assert texts[-1] == 'arc: runs of different durations side by side (5, 20 s)'
