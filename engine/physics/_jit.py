"""The one numba decorator used by every kernel: compiled once, cached on disk.

No fastmath and no parallel reductions: results are bitwise reproducible.
"""

from functools import partial

from numba import njit

jit = partial(njit, cache=True, nogil=True)
