"""A ROS domain id of this process's own, so that test sessions, benchmarks and study
workers on one machine never share a DDS domain.

Convention: an exclusive, non-blocking flock on /tmp/ompr_ros_domain_<ID>.lock for every
id held; the lock goes with the process (the kernel releases it at exit, even on a
crash). scripts/run_paper_experiments.sh takes its domain with the same lock files.
Used by tests/conftest.py (the session's domain and `fresh_domain_id`),
benchmarks/bench_common.py and the study workers' graph cells (study.cell_run).
"""

import fcntl
import os

DEFAULT_DOMAIN_ID = 77          # scripts/env.sh's default: never taken here
DOMAIN_RANGE = range(1, 102)    # 0..101 is the portable range for Fast DDS on Linux
LOCK_FILE = '/tmp/ompr_ros_domain_%d.lock'
_held_locks = []                # open lock files: held until this process exits


def allocate_domain_id(stride=1):
    """Return a ROS domain id in DOMAIN_RANGE (not DEFAULT_DOMAIN_ID) that no other
    process of this machine holds, and hold it until this process exits.

    Parameters: stride, the search starts at (pid * stride) mod the range's size (callers
    of different kinds use different strides so that their first tries differ).
    Raises RuntimeError when every id is held.
    """
    start = (os.getpid() * stride) % len(DOMAIN_RANGE)
    for offset in range(len(DOMAIN_RANGE)):
        domain = DOMAIN_RANGE[(start + offset) % len(DOMAIN_RANGE)]
        if domain == DEFAULT_DOMAIN_ID:
            continue
        stream = open(LOCK_FILE % domain, 'w')
        try:
            fcntl.flock(stream, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            stream.close()
            continue
        _held_locks.append(stream)
        return domain
    raise RuntimeError('no free ROS domain id in %d..%d' % (DOMAIN_RANGE[0],
                                                            DOMAIN_RANGE[-1]))
