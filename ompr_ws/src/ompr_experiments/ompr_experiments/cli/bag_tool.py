"""bag_tool: inspect and maintain the OMPR bags (rosbag2 MCAP directories).

    ros2 run ompr_experiments bag_tool info <bag>          # = `ros2 bag info` (Jazzy)
    ros2 run ompr_experiments bag_tool repair <bag_dir>    # recover a killed recording
    ros2 run ompr_experiments bag_tool report <bag> [--json|--brief]
    ros2 run ompr_experiments bag_tool plot <bag>... --out DIR
    ros2 run ompr_experiments bag_tool compare <bag>... [--json F] [--markdown F] [--figures D]
    ros2 run ompr_experiments bag_tool export <bag> --out DIR [--topics T...]
    ros2 run ompr_experiments bag_tool surface <bag> [--fwhm M] [--figure PNG] [--json]

report and compare warn on stderr when a bag does not hold a whole run (interrupted, a
node failed, a killed or repaired recording), compare also when a run beside the paper's
figures is not the paper's experiment (cli/bag_warnings.py); export writes every topic of
the bag (cli/bag_export.py).

Subcommands are registered in SUBCOMMANDS: each is a module-level (name, help,
add_arguments(parser), run(args) -> exit code) entry, so further ones (report, plot,
compare, export) plug in with one line. Exit codes: 0 success, 1 the command failed on
its input (message on stderr), 2 usage error.
"""

import argparse
import json
import sys

from ompr_experiments.cli import bag_analysis
from ompr_experiments.cli import bag_viewers      # annotate, html
from ompr_experiments.core import bag_info, repair


# ------------------------------------------------------------------------------- info
def _info_arguments(parser):
    bag_info.add_info_arguments(parser)


def _info(args):
    return bag_info.run_info(args, prog='bag_tool info')


# ------------------------------------------------------------------------------- repair
def _repair_arguments(parser):
    parser.add_argument('bag_dir', help='bag directory whose MCAP file lacks its summary '
                        '(a recorder killed by SIGKILL, a full disk, a power cut)')
    parser.add_argument('--no-backup', action='store_true',
                        help='do not keep the damaged file as <file>.orig (and the old '
                             'metadata.yaml as metadata.yaml.orig)')
    parser.add_argument('--force', action='store_true',
                        help='rewrite the bag even when it is complete')
    parser.add_argument('--json', action='store_true', help='print the report as JSON')


def _repair(args):
    try:
        report = repair.repair_bag(args.bag_dir, backup=not args.no_backup, force=args.force)
    except (repair.RepairError, OSError) as error:
        print('bag_tool repair: error: %s' % error, file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(report.to_dict(), indent=2, sort_keys=True))
    else:
        print('\n'.join(report.summary_lines()))
    return 0


SUBCOMMANDS = [
    ('info', 'print what `ros2 bag info` prints (from metadata.yaml)', _info_arguments, _info),
    ('repair', 'rewrite a valid MCAP + metadata.yaml from the complete chunks of a '
     'damaged recording', _repair_arguments, _repair),
]
SUBCOMMANDS += bag_analysis.SUBCOMMANDS
SUBCOMMANDS += bag_viewers.SUBCOMMANDS


def strip_ros_args(argv):
    """argv without the ROS arguments (`--ros-args ... [--]`) `ros2 run` may pass."""
    out = []
    skipping = False
    for arg in argv:
        if arg == '--ros-args':
            skipping = True
            continue
        if skipping and arg == '--':
            skipping = False
            continue
        if not skipping:
            out.append(arg)
    return out


def build_parser():
    parser = argparse.ArgumentParser(prog='bag_tool', description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest='command', metavar='command')
    for name, help_text, add_arguments, run in SUBCOMMANDS:
        sub = commands.add_parser(name, help=help_text, description=help_text)
        add_arguments(sub)
        sub.set_defaults(run=run)
    return parser


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(strip_ros_args(argv))
    if getattr(args, 'run', None) is None:
        parser.print_help()
        return 2
    return args.run(args)


if __name__ == '__main__':
    sys.exit(main())
