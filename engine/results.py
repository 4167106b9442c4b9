"""The old path of `engine.io.results` (kept importable for good: scripts use it): this
module is that one.
"""

import sys

from engine.io import results as _moved

sys.modules[__name__] = _moved
