"""Threads of one specimen: the count an advance() uses, and the parallel step's scratch.

One thread runs kernels/stepper.py and nothing else. More than one imports, compiles
(or loads from numba's cache) and runs kernels/parallel.py, which gives bitwise the same
numbers; numba's threading layer is started only then.
"""

import contextlib
import weakref

import numpy as np

_default = [1]
_scratch = weakref.WeakKeyDictionary()  # ContactState → _Scratch of its sizes


def count(threads):
    """The thread count for a call: `threads`, or the default (1; see using_threads)."""
    if threads is None:
        return _default[-1]
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) \
            or threads < 1:
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    return int(threads)


@contextlib.contextmanager
def using_threads(threads):
    """Within the block, advance() without `threads` uses this many (engine.run's
    numerics.threads)."""
    _default.append(count(threads))
    try:
        yield
    finally:
        _default.pop()


class _Scratch:
    """What the ranges keep back (one entry per pair or disk) and their plan."""

    def __init__(self, threads, cap, n, rolling):
        self.key = (threads, cap, n, rolling)
        self.bounds = np.zeros(threads + 1, np.int64)
        self.hlims = np.full(threads, -1, np.int64)
        self.counts = np.zeros(threads, np.int64)
        self.maxd = np.zeros(threads)
        self.pair_fx = np.zeros(cap)
        self.pair_fy = np.zeros(cap)
        # rolling resistance: the moments on j kept back, two dissipations a pair
        self.pair_mq = np.zeros(cap if rolling else 1)
        self.slide = np.zeros(2 * cap if rolling else cap)
        self.row_def = np.zeros((n, 3))

    def args(self):
        return (self.bounds, self.hlims, self.counts, self.pair_fx, self.pair_fy,
                self.pair_mq, self.row_def, self.slide, self.maxd)


def _scratch_for(st, threads, rolling):
    key = (threads, st.pair_j.shape[0], st.row_start.shape[0] - 1, rolling)
    s = _scratch.get(st)
    if s is None or s.key != key:  # first call, or the buffers grew
        s = _scratch[st] = _Scratch(*key)
    return s


@contextlib.contextmanager
def numba_threads(threads):
    """numba's thread count for the block (at most NUMBA_NUM_THREADS), restored after."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(before)


def run_steps(threads, st, args, rolling=False):
    """kernels.stepper.run_steps(*args) on `threads` threads (> 1), for contact state
    st (`rolling`: args has rolling resistance); the same return value and numbers."""
    from .kernels.parallel import run_steps_parallel

    return run_steps_parallel(*args, threads,
                              *_scratch_for(st, threads, rolling).args())
