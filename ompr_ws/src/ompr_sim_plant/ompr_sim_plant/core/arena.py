"""Named arrays packed into one flat float (or int) buffer, for the compiled kernels.

An `Arena` holds its arrays as views into one 1-D buffer `data`, with a header of
(offset, rows, cols) per array, so that a kernel gets all of them in two arguments and
finds each by its index in the layout (`arena_vector` / `arena_matrix` of
_servo_kernels.py). The Python side uses the same memory through `views[name]`. An alias
is a second name for part of an earlier array (e.g. the velocity block of a state vector).
"""

import numpy as np

__all__ = ['Arena']


class Arena:
    """A flat buffer of named arrays.

    Parameters
    ----------
    spec : sequence of (name, shape) or (name, shape, parent, start)
        The arrays in layout order; the four-element form is an alias: `shape` elements
        of the earlier array `parent` from its flat offset `start` on.
    names : tuple of str, optional
        The layout the kernels index (checked against the spec's names).
    dtype : numpy dtype
        float64 (default) or int64.
    """

    def __init__(self, spec, names=None, dtype=float):
        spec = [tuple(item) for item in spec]
        if names is not None and tuple(item[0] for item in spec) != tuple(names):
            raise AssertionError('arena layout out of sync with its kernel indices')
        sizes = [int(np.prod(item[1])) for item in spec]
        owned = sum(size for item, size in zip(spec, sizes) if len(item) == 2)
        self.data = np.zeros(max(1, owned), dtype=dtype)
        self.header = np.zeros((len(spec), 3), dtype=np.int64)
        offsets = {}
        offset = 0
        for i, (item, size) in enumerate(zip(spec, sizes)):
            name, shape = item[0], item[1]
            if len(item) == 2:
                start = offset
                offset += size
            else:
                start = offsets[item[2]] + int(item[3])
            offsets[name] = start
            rows, cols = (shape[0], 1) if len(shape) == 1 else shape
            self.header[i] = (start, rows, cols)
        self._shapes = [(item[0], tuple(item[1])) for item in spec]
        self._bind()

    def _bind(self):
        self.views = {name: self.data[o:o + int(np.prod(shape))].reshape(shape)
                      for (name, shape), (o, _, _) in zip(self._shapes, self.header)}

    def __getstate__(self):
        return {'data': self.data, 'header': self.header, 'shapes': self._shapes}

    def __setstate__(self, state):
        self.data, self.header, self._shapes = state['data'], state['header'], state['shapes']
        self._bind()

    @classmethod
    def packed(cls, arrays, names=None):
        """An arena holding copies of the given (name, array) pairs."""
        arrays = [(name, np.asarray(a, dtype=float)) for name, a in arrays]
        arena = cls([(name, a.shape) for name, a in arrays], names)
        for name, a in arrays:
            arena.views[name][...] = a
        return arena
