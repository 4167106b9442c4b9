"""The old path of `engine.io.snapshots` (the README's `engine.snapshots.read`): this module
is that one.
"""

import sys

from engine.io import snapshots as _moved

sys.modules[__name__] = _moved
