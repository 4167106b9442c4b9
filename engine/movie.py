"""The old path of `engine.viz.movie` (the README's `python -m engine.movie` and
`engine.movie.still`): this module is that one, and `python -m engine.movie` runs it.
"""

import sys

from engine.viz import movie as _moved

if __name__ == "__main__":
    sys.exit(_moved.main())
sys.modules[__name__] = _moved
