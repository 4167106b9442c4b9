"""The old path of `engine.analysis.replicates` (the README's `engine.replicates`): this
module is that one.
"""

import sys

from engine.analysis import replicates as _moved

sys.modules[__name__] = _moved
