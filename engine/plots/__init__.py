"""The old path of `engine.viz.plots` (the README's `engine.plots`): this module is that
one.
"""

import sys

from engine.viz import plots as _moved

sys.modules[__name__] = _moved
