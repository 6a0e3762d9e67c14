"""The one ROS-domain allocator (ompr_experiments.ros_domain) that test sessions,
benchmarks and study workers share: two processes never hold the same id, the default
id 77 is never taken, and an id is held (its lock file locked) while its process lives."""

import fcntl
import subprocess
import sys

import pytest

from ompr_experiments import ros_domain
from ompr_experiments.study import cell_run

_OTHER = ('import sys; from ompr_experiments.ros_domain import allocate_domain_id; '
          'print(allocate_domain_id(stride=int(sys.argv[1])), flush=True); sys.stdin.read()')


def test_a_held_domain_is_locked_and_another_process_gets_a_different_one():
    mine = ros_domain.allocate_domain_id()
    assert mine in ros_domain.DOMAIN_RANGE and mine != ros_domain.DEFAULT_DOMAIN_ID
    with open(ros_domain.LOCK_FILE % mine, 'w') as stream:
        with pytest.raises(BlockingIOError):         # held by this process's lock
            fcntl.flock(stream, fcntl.LOCK_EX | fcntl.LOCK_NB)
    others = [subprocess.Popen([sys.executable, '-c', _OTHER, str(stride)],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
              for stride in (1, 7, 13)]
    try:
        ids = [int(p.stdout.readline()) for p in others]     # all three alive: all held
    finally:
        for p in others:
            p.communicate('', timeout=30)
    assert len(set(ids + [mine])) == 4
    assert ros_domain.DEFAULT_DOMAIN_ID not in ids


def test_the_study_worker_takes_its_domain_from_the_shared_allocator():
    domain = cell_run.worker_domain()
    assert cell_run.worker_domain() == domain                # once per process
    assert any(s.name == ros_domain.LOCK_FILE % domain for s in ros_domain._held_locks)
