#!/usr/bin/env python3
"""Benchmark of reading a long bag back (issue 7, memory): peak RSS and wall time of
`bag_reader.read_run`, `bag_tool report` and `bag_tool export`.

Makes a long bag with the batch mode (`batch --path arc --strategy ff_ccc --duration S`:
the graph's bag format, one message per step on each of the five stream topics), or takes
`--bag DIR`. Each measurement runs in a fresh Python process; its peak RSS is the child's
ru_maxrss (os.wait4), its wall time the child's own around the call (imports excluded;
`import_rss_mb`: the RSS of a child that only imports the reader). With `--old` (default)
read_run of the reader before streaming (git revision OLD_REVISION) is measured on the
same bag as the reference; `--old-export` also the old export (it holds every message).

Prints one JSON line per figure (bench_common.emit):
  bag_read_run_rss_mb, bag_read_run_s, bag_report_rss_mb, bag_report_s,
  bag_export_rss_mb, bag_export_s, and the old_ ones (reference).

Usage: benchmarks/bench_bag_report.py [--duration 120] [--bag DIR] [--keep DIR]
       [--no-old] [--old-export] [--skip-export]
(Source scripts/env.sh first.)
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_common  # noqa: E402

REPO = str(bench_common.REPO)
READER = 'ompr_ws/src/ompr_experiments/ompr_experiments/bag_reader.py'
ANALYSIS = 'ompr_ws/src/ompr_experiments/ompr_experiments/cli/bag_analysis.py'
OLD_REVISION = '8191b03e9e7ef9749a2f0f7ab0822ac80b00a2be'   # the last reader holding all

CHILD = r'''
import argparse, contextlib, io, json, sys, time
sys.path.insert(0, sys.argv[1])
what, bag, out = sys.argv[2], sys.argv[3], sys.argv[4]
if what in ('read_run', 'import'):
    from ompr_experiments.bag_reader import read_run
elif what == 'old_read_run':
    from old_bag_reader import read_run
elif what in ('report', 'export'):
    from ompr_experiments.cli import bag_analysis as analysis
elif what == 'old_export':
    import old_bag_analysis as analysis
start = time.perf_counter()
result = {}
with contextlib.redirect_stdout(io.StringIO()):
    if what in ('read_run', 'old_read_run'):
        result['states'] = int(read_run(bag).time.size)
    elif what == 'report':
        result['code'] = analysis.report(argparse.Namespace(bag=bag, json=True, brief=False))
    elif what in ('export', 'old_export'):
        result['code'] = analysis.export(argparse.Namespace(bag=bag, out=out, topics=None))
result['wall_s'] = time.perf_counter() - start
print(json.dumps(result))
'''


def measure(what, bag, folder, out=''):
    """(peak RSS MB, child's result dict) of one child process doing `what`."""
    with tempfile.TemporaryFile() as errors:
        child = subprocess.Popen([sys.executable, '-c', CHILD, folder, what, bag, out],
                                 stdout=subprocess.PIPE, stderr=errors)
        stdout = child.stdout.read()
        child.stdout.close()
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0:
            errors.seek(0)
            raise RuntimeError('%s failed (%d): %s' % (what, child.returncode,
                                                       errors.read().decode()[-2000:]))
    return usage.ru_maxrss / 1024.0, json.loads(stdout.decode().strip().splitlines()[-1])


def old_modules(folder):
    """The reader and bag_analysis of OLD_REVISION as importable modules in `folder`."""
    def show(path):
        return subprocess.run(['git', '-C', REPO, 'show', '%s:%s' % (OLD_REVISION, path)],
                              capture_output=True, text=True, check=True).stdout
    reader = show(READER).replace('from .core.run_data', 'from ompr_experiments.core.run_data')
    analysis = show(ANALYSIS).replace('from ompr_experiments.bag_reader import',
                                      'from old_bag_reader import')
    with open(os.path.join(folder, 'old_bag_reader.py'), 'w') as stream:
        stream.write(reader)
    with open(os.path.join(folder, 'old_bag_analysis.py'), 'w') as stream:
        stream.write(analysis)


def make_bag(bag, duration):
    bench_common.log('batch run: arc ff_ccc, %g s simulated -> %s' % (duration, bag))
    subprocess.run(['ros2', 'run', 'ompr_experiments', 'batch', '--path', 'arc', '--strategy',
                    'ff_ccc', '--duration', str(duration), '--out', bag, '--quiet'],
                   check=True, stdout=subprocess.DEVNULL)


def bag_facts(bag):
    import yaml
    meta = yaml.safe_load(open(os.path.join(bag, 'metadata.yaml')))
    info = meta['rosbag2_bagfile_information']
    size = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag)
               if f.endswith('.mcap'))
    per_topic = {t['topic_metadata']['name']: t['message_count']
                 for t in info['topics_with_message_count']}
    return size / 2 ** 20, info['message_count'], per_topic.get('/joint_states', 0)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=120.0,
                        help='s simulated of the batch run (default 120)')
    parser.add_argument('--bag', help='measure this bag instead of making one')
    parser.add_argument('--keep', help='directory to keep the bag and the CSV files in')
    parser.add_argument('--no-old', action='store_true', help='skip the old reader')
    parser.add_argument('--old-export', action='store_true',
                        help='also the old export (holds every message: GBs on long bags)')
    parser.add_argument('--skip-export', action='store_true')
    args = parser.parse_args(argv)
    work = args.keep or tempfile.mkdtemp(prefix='bench_bag_report_')
    os.makedirs(work, exist_ok=True)
    try:
        bag = args.bag or os.path.join(work, 'arc_ff_ccc')
        if not args.bag:
            make_bag(bag, args.duration)
        bag_mb, messages, steps = bag_facts(bag)
        facts = {'bag_mb': round(bag_mb, 1), 'messages': messages, 'steps': steps,
                 'load_average': bench_common.load_average()}
        old_modules(work)
        base_mb, _ = measure('import', bag, work)
        facts['import_rss_mb'] = round(base_mb, 1)

        def emit(name, rss, result):
            bench_common.emit('%s_rss_mb' % name, round(rss, 1), 'MB',
                              rss_per_bag_size=round(rss / bag_mb, 3),
                              above_import_mb=round(rss - base_mb, 1),
                              above_import_per_bag_size=round((rss - base_mb) / bag_mb, 3),
                              **facts)
            bench_common.emit('%s_s' % name, round(result['wall_s'], 2), 's',
                              us_per_message=round(result['wall_s'] / messages * 1e6, 1),
                              **facts)

        runs = [('bag_read_run', 'read_run'), ('bag_report', 'report')]
        if not args.skip_export:
            runs.append(('bag_export', 'export'))
        if not args.no_old:
            runs.append(('bag_read_run_old', 'old_read_run'))
        if args.old_export and not args.skip_export:
            runs.append(('bag_export_old', 'old_export'))
        for name, what in runs:
            bench_common.log('%s on %s (%.0f MB, %d messages)' % (what, bag, bag_mb,
                                                                 messages))
            out = os.path.join(work, 'csv_' + what)
            rss, result = measure(what, bag, work, out)
            emit(name, rss, result)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
