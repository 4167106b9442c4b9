"""The numba decorators used by every kernel: compiled once, cached on disk.

No fastmath: results are bitwise reproducible. `pjit` kernels run numba's parallel
loops over fixed ranges; they take no parallel reductions of floating-point sums, so
their numbers do not depend on the thread count.
"""

from functools import partial

from numba import njit

jit = partial(njit, cache=True, nogil=True)
pjit = partial(njit, cache=True, nogil=True, parallel=True)
# a law shared by several loops, inlined into each at numba's IR level (no call)
inline = partial(njit, inline="always", nogil=True)
