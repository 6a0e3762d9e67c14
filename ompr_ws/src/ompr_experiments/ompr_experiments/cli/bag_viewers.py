"""bag_tool's viewer subcommands: annotate (the Foxglove / RViz scene into a copy of a bag)
and html (one self-contained, interactive HTML report of several runs).

    ros2 run ompr_experiments bag_tool annotate BAG --out NEW [--rate HZ] [--error-gain G]
        [--color-range M] [--robot FILE] [--force]
    ros2 run ompr_experiments bag_tool html RUN... --out report.html [--config YAML]
        [--magnify G] [--title TEXT]

docs/visualising.md says how to open the bags and the report.
"""

import os
import sys

from ompr_experiments.bag_reader import BagReadError, read_run
from ompr_experiments.core import markers as markers_core
from ompr_experiments.core.bag_writer import BagWriterError


def _fail(command, error):
    print('bag_tool %s: error: %s' % (command, error), file=sys.stderr)
    return 1


# ----------------------------------------------------------------------------- annotate
def annotate_arguments(parser):
    defaults = markers_core.MarkerOptions()
    parser.add_argument('bag', help='bag directory (or .mcap file) of one run; only read')
    parser.add_argument('--out', required=True, help='new bag directory (must not exist, or '
                        'be empty; not inside the source)')
    parser.add_argument('--rate', type=float, default=defaults.rate,
                        help='Hz of sim time between drawn joint states (default %(default)s)')
    parser.add_argument('--error-gain', type=float, default=defaults.error_gain,
                        help='magnification of the contour error arrow (default %(default)s)')
    parser.add_argument('--color-range', type=float, default=defaults.color_range,
                        help='m of contour error at the red end of the trace colours '
                             '(default %(default)s)')
    parser.add_argument('--robot', help='robot description YAML (default: the robot text the '
                        "bag's run description holds)")
    parser.add_argument('--force', action='store_true', help='replace /ompr/markers and '
                        '/ompr/velocity_error when the bag has them')


def annotate(args):
    from ompr_experiments.bag_annotate import AnnotateError, annotate_bag
    try:
        options = markers_core.MarkerOptions(rate=args.rate, error_gain=args.error_gain,
                                             color_range=args.color_range)
    except ValueError as error:
        print('bag_tool annotate: error: %s' % error, file=sys.stderr)
        return 2
    try:
        metadata, drawn, robot = annotate_bag(args.bag, args.out, options, args.robot,
                                              args.force)
    except (AnnotateError, BagReadError, BagWriterError) as error:
        return _fail('annotate', error)
    print('%s: %d messages (%d marker arrays at %g Hz, robot from %s); %s unchanged'
          % (os.path.abspath(args.out), metadata.message_count, drawn, options.rate, robot,
             args.bag))
    return 0


# --------------------------------------------------------------------------------- html
def html_arguments(parser):
    parser.add_argument('bags', nargs='+', metavar='RUN', help='bag directories of the runs')
    parser.add_argument('--out', required=True, help='the HTML file to write')
    parser.add_argument('--config', help="experiment matrix YAML with the paper's figures "
                        "(default: the package's paper_experiments.yaml)")
    parser.add_argument('--magnify', type=float, default=None,
                        help='magnification of the deviation in the X-Y views (default: per '
                             'path, about 5 %% of the path size for the largest error)')
    parser.add_argument('--title', default='OMPR contour control report')


def html_report(args):
    from ompr_experiments.core import html_report as report, metrics, paper_results
    from ompr_experiments.paper import default_config_file
    if args.magnify is not None and not args.magnify > 0:
        print('bag_tool html: error: --magnify must be positive', file=sys.stderr)
        return 2
    try:
        config = paper_results.load_paper_config(args.config or default_config_file())
    except paper_results.PaperConfigError as error:
        return _fail('html', error)
    runs, entries = [], []
    for bag in args.bags:
        try:
            run = read_run(bag)
        except BagReadError as error:
            return _fail('html', error)
        runs.append(run)
        entries.append(metrics.run_metrics(run, os.path.abspath(bag)))
    page, figures = report.build_report(runs, entries, config['paper'], title=args.title,
                                        magnify=args.magnify)
    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    tmp = out + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as stream:
        stream.write(page)
    os.replace(tmp, out)
    print('%s: %d runs, %d figures, %.1f MB' % (out, len(runs), len(figures),
                                                os.path.getsize(out) / 1e6))
    return 0


SUBCOMMANDS = [
    ('annotate', 'a copy of a bag with the viewer scene (/ompr/markers, /ompr/velocity_error) '
     'for Foxglove and RViz', annotate_arguments, annotate),
    ('html', 'one self-contained interactive HTML report of several runs', html_arguments,
     html_report),
]
