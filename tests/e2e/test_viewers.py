"""End to end, as a user sees it: a graph run through scripts/run_experiment.sh (composed)
records the viewer scene from its first state on, which Foxglove's libraries decode; and
`bag_tool html` of that run beside batch runs (one of two passes) opens in Debian's
headless chromium with no console error and no request but its own file, one plot per
figure with the expected traces, a table per pass, and a screenshot that is not blank."""

import os
import subprocess

import numpy as np
import pytest
import yaml

from ompr_experiments.cli import bag_tool
from support import REPO, node_script

pytestmark = pytest.mark.e2e
NS = 1_000_000_000


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    from ompr_experiments.cli.batch import main as batch_main
    root = tmp_path_factory.mktemp('viewers')
    params = root / 'short_arc.yaml'
    params.write_text(yaml.safe_dump({'trajectory_planner': {'ros__parameters': {
        'arc.sweep': 0.6283185307179586, 'duration': 1.0, 'time_scaling': 'smooth',
        'ramp_time': 0.3}}}))
    line = root / 'short_line.yaml'
    line.write_text(yaml.safe_dump({'trajectory_planner': {'ros__parameters': {
        'line.start_x': -0.05, 'line.end_x': 0.05, 'duration': 1.0, 'pass_dwell': 0.1}}}))
    graph = root / 'arc_ff_ccc'
    result = subprocess.run([str(REPO / 'scripts' / 'run_experiment.sh'), '--path', 'arc',
                             '--strategy', 'ff_ccc', '--out', str(graph), '--params',
                             str(params), '--compose', '--quiet'],
                            capture_output=True, text=True, timeout=600, env=dict(os.environ))
    assert result.returncode == 0, result.stdout + result.stderr
    for name, args in (('arc_pid', ['--path', 'arc', '--strategy', 'pid', '--params',
                                    str(params)]),
                       ('line_ccc', ['--path', 'line', '--strategy', 'ccc', '--params',
                                     str(line), '--passes', '2'])):
        assert batch_main(args + ['--out', str(root / name), '--quiet']) == 0
    return root, graph


def test_graph_run_records_the_scene_from_its_first_state(runs):
    _, bag = runs
    log = (bag / 'logs' / 'plant_and_controller.log').read_text()
    assert 'run complete' in log
    out = node_script('decode_bag.mjs', next(bag.glob('*.mcap')), '--topic', '/ompr/markers',
                      '--topic', '/joint_states')
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    expected = {t['topic_metadata']['name']: t['message_count']
                for t in meta['topics_with_message_count']}
    assert {topic: info['count'] for topic, info in out['topics'].items()} == expected
    states = {}
    for entry in out['decoded']['/joint_states']:
        stamp = entry['message']['header']['stamp']
        states.setdefault(stamp['sec'] * NS + stamp['nanosec'], entry['message'])
    arrays = out['decoded']['/ompr/markers']
    drawn = [m['message']['markers'][0]['header']['stamp'] for m in arrays]
    drawn = [s['sec'] * NS + s['nanosec'] for s in drawn]
    assert drawn[0] == 0                                     # from state 0 on
    ticks = [s * 30 // NS for s in drawn]                    # one per 1/30 s of sim time
    assert ticks == sorted(set(ticks))
    # a busy machine may starve the viewer (niceness 5) of a few states, never the graph
    assert len(ticks) >= 0.8 * (max(states) * 30 // NS + 1), ticks
    for entry in arrays:
        for m in entry['message']['markers']:
            if m['ns'] != 'legs':
                continue
            stamp = m['header']['stamp']
            state = states[stamp['sec'] * NS + stamp['nanosec']]
            a, b = (np.array([p['x'], p['y'], p['z']]) for p in m['points'])
            length = state['position'][state['name'].index('ups%d' % m['id'])]
            assert abs(np.linalg.norm(b - a) - length) < 1e-6


def test_html_report_in_headless_chromium(runs, tmp_path):
    import matplotlib.image
    root, graph = runs
    bags = [graph, root / 'arc_pid', root / 'line_ccc']
    report = tmp_path / 'report.html'
    assert bag_tool.main(['html', *map(str, bags), '--out', str(report)]) == 0
    text = report.read_text()
    shot = tmp_path / 'report.png'
    seen = node_script('check_report.mjs', report, shot, timeout=180)
    assert seen['ready'], seen
    assert seen['consoleErrors'] == []
    assert seen['requests'] == [report.as_uri()]                       # its own file only
    # per path: contour error (a trace per run), X and Y velocity errors (two), the three
    # leg forces (three), and the X-Y view (the reference path + one per run)
    expected = []
    for path, count in (('line', 1), ('arc', 2)):
        expected += [('fig-contour-' + path, count), ('fig-velocity-' + path, 2 * count),
                     ('fig-forces-' + path, 3 * count), ('fig-xy-' + path, 1 + count)]
    assert [(p['id'], p['traces']) for p in seen['plots']] == expected
    assert all(p['drawnTraces'] == p['traces'] for p in seen['plots'])
    assert seen['plotDivs'] == len(expected)                           # one plot per figure
    assert 'line / ccc: per pass' in text and seen['tables'] >= 3
    assert text.count('<details>') == 3                               # the run descriptions
    pixels = matplotlib.image.imread(str(shot))[..., :3]
    assert pixels.shape[:2] == (900, 1280)
    assert pixels.std() > 0.05 and (pixels.mean(axis=2) < 0.9).mean() > 0.02
