"""The old path of `engine.protocol.budget` (the README's `engine.budget.Budget`): this
module is that one.
"""

import sys

from engine.protocol import budget as _moved

sys.modules[__name__] = _moved
