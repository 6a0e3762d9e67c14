"""The output directory of a run (`--out` of run_experiment.sh and of the batch mode).

Checked before anything starts (`check_output`): a new directory must be creatable (its
nearest existing parent a writable directory), an existing one must be empty, or, with
`--force`, the output of a previous run (`previous_run_entries`: its bag, logs and
results, nothing else), which is then removed. `create_output` makes the directory (and
`logs/` for the graph's node logs) once every other check has passed, so a refused run
writes nothing; `remove_created` takes back what a run created when it stops before
writing anything worth keeping.
"""

import fnmatch
import os
import shutil
import tempfile

LOGS_DIR = 'logs'
# What a run leaves in its --out: the bag (metadata.yaml, <name>_0.mcap; a killed
# recording's snapshot metadata.yaml.partial), the node logs, the batch mode's
# results.json, and what `bag_tool repair` adds (*.orig backups, its temporary folder).
RUN_OUTPUT_PATTERNS = ('metadata.yaml', 'metadata.yaml.orig*', 'metadata.yaml.partial*',
                       '*.mcap', '*.mcap.orig*', LOGS_DIR, 'results.json', '.repair-*')
_RUN_MARKERS = ('metadata.yaml', '*.mcap', LOGS_DIR)


class OutputError(ValueError):
    """--out cannot be used; the message names the directory and the reason."""


def previous_run_entries(out):
    """The entries of directory `out` when it holds a previous run's output (a bag or the
    run script's logs, and only what a run writes: RUN_OUTPUT_PATTERNS); raises
    OutputError naming what else it holds."""
    entries = sorted(os.listdir(out))
    foreign = [e for e in entries
               if not any(fnmatch.fnmatch(e, p) for p in RUN_OUTPUT_PATTERNS)]
    if foreign:
        raise OutputError('--out: %s holds %s, which no run writes: --force removes only a '
                          "previous run's output (%s); remove or move the others yourself"
                          % (out, ', '.join(foreign[:5]) + (', ...' if len(foreign) > 5
                                                             else ''),
                             ', '.join(RUN_OUTPUT_PATTERNS)))
    if not any(fnmatch.fnmatch(e, p) for e in entries for p in _RUN_MARKERS):
        raise OutputError('--out: %s holds no bag (metadata.yaml, *.mcap) and no logs/: not '
                          "a previous run's output" % out)
    return entries


def _nearest_existing(path):
    while not os.path.lexists(path):
        parent = os.path.dirname(path)
        if parent == path:
            break
        path = parent
    return path


def check_output(out, force=False):
    """(absolute path, entries --force will remove) of `out`, or OutputError.

    Rules: `out` does not exist and its nearest existing parent is a directory this user
    can create entries in; or it is an empty writable directory; or, with force, a
    previous run's output (previous_run_entries).
    """
    out = os.path.abspath(os.path.expanduser(out))
    removals = []
    if os.path.lexists(out):
        if not os.path.isdir(out):
            raise OutputError('--out: %s exists and is not a directory' % out)
        if os.listdir(out):
            if not force:
                raise OutputError('--out: %s exists and is not empty (a previous run? '
                                  "--force removes a previous run's bag, logs and results "
                                  'first)' % out)
            removals = previous_run_entries(out)
        parent = out
    else:
        parent = _nearest_existing(os.path.dirname(out))
        if not os.path.isdir(parent):
            raise OutputError('--out: cannot create %s: %s is not a directory' % (out, parent))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError('--out: cannot create %s: %s is not writable' % (out, parent))
    return out, removals


def create_output(out, removals=(), logs=True):
    """Remove a previous run's entries (check_output with force), create `out` (and
    out/logs), check that a file can be written there; returns the directories this call
    created (for remove_created). OutputError when the file system refuses."""
    for entry in removals:
        path = os.path.join(out, entry)
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path)
        else:
            os.remove(path)
    created = []
    missing = out
    while not os.path.lexists(missing):
        created.append(missing)
        missing = os.path.dirname(missing)
    try:
        os.makedirs(out, exist_ok=True)
        if logs:
            os.makedirs(os.path.join(out, LOGS_DIR), exist_ok=True)
        handle, probe = tempfile.mkstemp(prefix='.write-test-', dir=out)
        os.close(handle)
        os.remove(probe)
    except OSError as error:
        remove_created(created)
        raise OutputError('--out: cannot create %s: %s' % (out, error.strerror or error))
    return created


def remove_created(created):
    """Remove the directories create_output made: the topmost one, with all under it."""
    if created:
        shutil.rmtree(created[-1], ignore_errors=True)
