"""The old path of `engine.io.output_spec` (the README's `engine.output_spec.stage_key`):
this module is that one.
"""

import sys

from engine.io import output_spec as _moved

sys.modules[__name__] = _moved
