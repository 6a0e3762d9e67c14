#!/usr/bin/env python3
"""The strategy leaderboard of docs/results.md: every registered strategy on the paper's
paths (line, arc, spiral with the matrix's timing, config/paper_experiments.yaml) and the
Fig. 4 raster tool path, in the batch mode (equal to the graph, tests/e2e/test_determinism).

    python benchmarks/strategy_leaderboard.py --out DIR [--strategies all|a,b] [--paths ...]
        [--quick]

Writes DIR/leaderboard.json (one entry per run: core.metrics.run_metrics plus the peak
leg forces and the loop's wall time per period) and DIR/leaderboard.md (the table), and
prints one JSON line per run. --quick runs the matrix's quick variants (a quarter of each
path; the raster over its first 20 s).
"""

import argparse
import json
import os
import sys
import time

import numpy as np
import yaml


def _planner(config, path, quick):
    spec = config['paths'].get(path)
    if spec is None:                      # the raster: its preset's own timing
        return {'path': path, **({'duration': 20.0} if quick else {})}
    planner = dict(spec.get('planner', {}))
    if quick:
        planner.update(spec.get('quick', {}))
    return dict(path=path, **planner)


def run_one(path, strategy, planner):
    from ompr_experiments.core.batch import run_batch_parameters
    from ompr_experiments.core.metrics import run_metrics
    started = time.monotonic()
    data, extras = run_batch_parameters({'trajectory_planner': planner,
                                         'contour_controller': {'strategy': strategy}},
                                        full=True)
    entry = run_metrics(data)
    steps = data.time.size - 1
    entry.update(
        peak_leg_force_n=float(np.abs(data.effort[:, :3]).max()),
        loop_us_per_period=round(extras['wall_time_s'] / steps * 1e6, 1),
        wall_s=round(time.monotonic() - started, 1), steps=steps)
    return entry


COLUMNS = (('max_contour_error_mm', 'max mm', '%.4f'),
           ('rms_contour_error_mm', 'RMS mm', '%.4f'),
           ('max_velocity_error_x_mm_s', 'v err X mm/s', '%.3f'),
           ('max_velocity_error_y_mm_s', 'v err Y mm/s', '%.3f'),
           ('peak_leg_force_n', 'peak leg force N', '%.0f'),
           ('loop_us_per_period', 'loop us/period', '%.0f'))


def markdown(entries):
    """The leaderboard table: per path, strategies by max contour error."""
    head = '| path | strategy | ' + ' | '.join(c[1] for c in COLUMNS) + ' |'
    lines = [head, '|' + '---|' * (len(COLUMNS) + 2)]
    for path in dict.fromkeys(e['path'] for e in entries):
        rows = sorted((e for e in entries if e['path'] == path),
                      key=lambda e: e.get('max_contour_error_mm', np.inf))
        for e in rows:
            cells = [(fmt % e[key]) if isinstance(e.get(key), (int, float)) else '-'
                     for key, _, fmt in COLUMNS]
            lines.append('| %s | %s | %s |' % (path, e['strategy'], ' | '.join(cells)))
    return '\n'.join(lines) + '\n'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', required=True)
    parser.add_argument('--strategies', default='all')
    parser.add_argument('--paths', nargs='+', default=['line', 'arc', 'spiral', 'raster'])
    parser.add_argument('--quick', action='store_true')
    args = parser.parse_args(argv)
    from ompr_contour_ctrl.core.strategies import strategy_names
    from ompr_experiments.paper import default_config_file
    with open(default_config_file(), encoding='utf-8') as stream:
        config = yaml.safe_load(stream)
    strategies = [s for s in strategy_names() if s != 'ff_ccc_ilc'] \
        if args.strategies == 'all' else args.strategies.split(',')
    os.makedirs(args.out, exist_ok=True)
    entries = []
    for path in args.paths:
        for strategy in strategies:
            entry = run_one(path, strategy, _planner(config, path, args.quick))
            entries.append(entry)
            print(json.dumps({k: entry.get(k) for k in ('path', 'strategy', 'steps', 'wall_s')
                              + tuple(c[0] for c in COLUMNS)}), flush=True)
    with open(os.path.join(args.out, 'leaderboard.json'), 'w', encoding='utf-8') as stream:
        json.dump(entries, stream, indent=1, default=str)
    with open(os.path.join(args.out, 'leaderboard.md'), 'w', encoding='utf-8') as stream:
        stream.write(markdown(entries))
    print(markdown(entries))
    return 0


if __name__ == '__main__':
    sys.exit(main())
