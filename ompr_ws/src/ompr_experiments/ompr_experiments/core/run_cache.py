"""What consecutive runs in one process load again and again, loaded once.

A study worker runs many cells in one process; every cell's checks (prepare_run.prepare)
and its batch loop (core.batch.simulate) read the same robot, gains, path-preset and
experiment-matrix YAML files and, in a Monte Carlo of the plant, plan the same reference,
solve the same inverse kinematics and measure against the same exact path.
`RunCache(memo=True)` keeps each of those per process: files keyed by the name as given,
the resolved file's path, its mtime (ns) and size (an edited file is read again), plans,
joint trajectories and exact paths keyed by everything they are computed from, the most
recent PLANS_KEPT of each (a sweep of a planner parameter gives every cell a plan of its
own: a few MB each). `DIRECT` (memo=False) is the plain, uncached loading every other
caller gets. Cached objects are shared between runs:
the batch loop, the controller and the metrics only read them.
"""

import collections
import json
import os
import threading

from ompr_contour_ctrl.core.controller_config import default_gains_file, load_controller_config
from ompr_contour_ctrl.core.trajectories import (PathParameterError, path_from_parameters, plan,
                                                 resolve_spec)
from ompr_contour_ctrl.core.trajectories.builders import default_presets_file, load_presets
from ompr_kinematics.core.robot_model import default_robot_file, load_robot

PLANS_KEPT = 8          # plans, inverse solutions, exact paths kept (least recently used dropped)
_BOUNDED = ('plan', 'joints', 'path')


def file_key(name, default):
    """(name as given, resolved path, mtime_ns, size) of a file (None: `default()`);
    mtime and size None when it cannot be read (the loader then reports the problem)."""
    path = os.path.realpath(os.path.expanduser(str(name or default())))
    try:
        stat = os.stat(path)
        return (name, path, stat.st_mtime_ns, stat.st_size)
    except OSError:
        return (name, path, None, None)


def _canonical(value):
    return json.dumps(value, sort_keys=True, separators=(',', ':'), default=repr)


class RunCache:
    """Loaders of a run's inputs, memoised per process when memo=True (thread-safe)."""

    def __init__(self, memo=True, plans_kept=PLANS_KEPT):
        self.memo = memo
        self.plans_kept = plans_kept
        self._entries = collections.OrderedDict()
        self._lock = threading.Lock()
        self.hits = self.misses = 0

    def _get(self, key, make):
        if not self.memo:
            return make()
        with self._lock:
            if key in self._entries:
                self.hits += 1
                self._entries.move_to_end(key)
                return self._entries[key]
        value = make()                       # an exception stores nothing
        with self._lock:
            self.misses += 1
            value = self._entries.setdefault(key, value)
            if key[0] in _BOUNDED:
                kept = [k for k in self._entries if k[0] == key[0]]
                for old in kept[:max(0, len(kept) - self.plans_kept)]:
                    del self._entries[old]
            return value

    def _unreadable(self, key):
        return key[2] is None

    def robot(self, robot_file=None):
        """load_robot(robot_file) (RobotModel)."""
        key = file_key(robot_file, default_robot_file)
        if self._unreadable(key):
            return load_robot(robot_file)            # its error names the file
        return self._get(('robot',) + key, lambda: load_robot(robot_file))

    def controller_config(self, gains_file=None):
        """load_controller_config(gains_file) (ControllerConfig)."""
        key = file_key(gains_file, default_gains_file)
        if self._unreadable(key):
            return load_controller_config(gains_file)
        return self._get(('gains',) + key, lambda: load_controller_config(gains_file))

    def paper_config(self, config_file):
        """paper.load_paper_config(config_file)."""
        from ompr_experiments.paper import load_paper_config
        key = file_key(config_file, lambda: config_file)
        if self._unreadable(key):
            return load_paper_config(config_file)
        return self._get(('paper',) + key, lambda: load_paper_config(config_file))

    def resolve(self, path_name, overrides=None, presets_file=None):
        """resolve_spec(path_name, overrides, presets_file=presets_file) (PlanSpec), the
        presets file parsed once."""
        if not self.memo:
            return resolve_spec(path_name, overrides, presets_file=presets_file)
        key = file_key(presets_file, default_presets_file)
        try:
            presets = self._get(('presets',) + key, lambda: load_presets(presets_file))
        except PathParameterError:        # resolve_spec's own handling of a bad file
            return resolve_spec(path_name, overrides, presets_file=presets_file)
        return resolve_spec(path_name, overrides, presets=presets)

    def plan_key(self, path_name, overrides, presets_file):
        csv = path_name[4:] if str(path_name).startswith('csv:') else None
        return (str(path_name), _canonical(overrides or {}),
                file_key(presets_file, default_presets_file),
                file_key(csv, lambda: csv) if csv else None)

    def plan(self, path_name, overrides=None, presets_file=None):
        """plan(resolve_spec(...)): the reference as the planner samples it (Plan)."""
        return self._get(('plan',) + self.plan_key(path_name, overrides, presets_file),
                         lambda: plan(self.resolve(path_name, overrides, presets_file)))

    def path(self, path_name, parameters):
        """path_from_parameters(path_name, parameters): the exact path of a recorded
        reference (run_metrics), its nearest-point table (samples, k-d tree) built on first
        use and then kept with it."""
        return self._get(('path', str(path_name), _canonical(parameters)),
                         lambda: path_from_parameters(path_name, parameters))

    def joints(self, robot_file, plan_key, method, make):
        """make() (the inverse solution of a plan), once per robot file, plan and
        method."""
        return self._get(('joints', file_key(robot_file, default_robot_file), plan_key,
                          method), make)


DIRECT = RunCache(memo=False)
