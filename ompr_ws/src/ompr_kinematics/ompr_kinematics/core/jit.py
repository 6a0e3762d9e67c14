"""Compilation of the single-sample kernels of the 1 ms loop (internal helper).

    from ompr_kinematics.core.jit import kernel, HAVE_JIT, python_function
    @kernel
    def f(...): ...          # plain Python on scalars and preallocated float64 arrays

`kernel(fn)` compiles `fn` with numba (nopython, `cache=True`: the machine code is stored
next to the source in __pycache__ and reloaded by later processes; `nogil`;
`error_model='numpy'`: a float division by zero gives inf/nan like numpy instead of
raising; no fast-math, so IEEE arithmetic is kept operation by operation and the results
are deterministic) when numba is importable and the environment does not set
OMPR_DISABLE_JIT=1; otherwise `fn` is returned unchanged and runs as plain Python (same
results, ~100x slower: the callers then prefer their numpy reference paths, see HAVE_JIT).

numba's cache checks the time stamp of a kernel's own source file only, so a kernel that
calls kernels (or reads constants) of another module would keep a stale copy of them after
an edit there. Such a kernel closes over `source_stamp(those modules)`: numba hashes a
kernel's closure values into its cache key, so an edit there compiles it again:

    _STAMP = source_stamp(fast)

    def _make_f(stamp):
        @kernel
        def f(...):
            if len(stamp) == 0:          # never: uses the cell (the cache key)
                return ...
            ... fast.inv3_kernel(...) ...
        return f

    f = _make_f(_STAMP)

Every kernel that calls such a kernel is made the same way (its cache holds a copy).

`python_function(k)` gives the uncompiled function of a kernel (tests run both).
"""

import hashlib
import os

try:                                            # numba is optional (requirements/python.txt)
    if os.environ.get('OMPR_DISABLE_JIT', '') == '1':
        raise ImportError('disabled by OMPR_DISABLE_JIT=1')
    import numba as _numba
except ImportError:                             # pragma: no cover - depends on the machine
    _numba = None

HAVE_JIT = _numba is not None

__all__ = ['HAVE_JIT', 'kernel', 'python_function', 'source_stamp']


def kernel(fn):
    """Compile `fn` (nopython, cached) when numba is there; else return it unchanged."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, nogil=True, error_model='numpy')(fn)


def python_function(k):
    """The plain Python function behind a kernel (itself when nothing was compiled)."""
    return getattr(k, 'py_func', k)


def source_stamp(*modules) -> str:
    """SHA-256 of the modules' source files: the closure value that makes numba compile a
    kernel again when a module whose kernels it calls changes (module doc)."""
    digest = hashlib.sha256()
    for module in modules:
        with open(module.__file__, 'rb') as f:
            digest.update(f.read())
    return digest.hexdigest()
