"""The old path of `engine.viz.export` (the README's `python -m engine.export`): this module
is that one, and `python -m engine.export` runs it.
"""

import sys

from engine.viz import export as _moved

if __name__ == "__main__":
    sys.exit(_moved.main())
sys.modules[__name__] = _moved
