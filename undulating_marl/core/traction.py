"""Deprecated alias of :mod:`undulating_marl.core.motion.traction`, kept for one release:
it goes in 1.0.

The traction model moved beside the other motion models (:mod:`undulating_marl.core.motion`).
``from undulating_marl.core.traction import Traction`` still works, with a
``FutureWarning``; this module is the same module object as its new namesake.
"""

import sys
import warnings

from undulating_marl.core._validation import user_stacklevel
from undulating_marl.core.motion import traction as _traction

warnings.warn("undulating_marl.core.traction moved to undulating_marl.core.motion.traction, and the old name goes "
              "in 1.0: from undulating_marl.core.motion.traction import Traction", FutureWarning,
              stacklevel=user_stacklevel())

sys.modules[__name__] = _traction
