"""The old path of `engine.protocol.stage_cache` (kept importable for good: scripts use it):
this module is that one.
"""

import sys

from engine.protocol import stage_cache as _moved

sys.modules[__name__] = _moved
