"""The old path of `engine.viz.sweep_plots` (the README's `engine.sweep_plots`): this module
is that one.
"""

import sys

from engine.viz import sweep_plots as _moved

sys.modules[__name__] = _moved
