"""The old path of `engine.io.spec` (kept importable for good: scripts use it): this module
is that one.
"""

import sys

from engine.io import spec as _moved

sys.modules[__name__] = _moved
