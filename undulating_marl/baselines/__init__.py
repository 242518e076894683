"""Deprecated alias of :mod:`undulating_marl.policies`, kept for one release: it goes in 1.0.

The folder was renamed so that it no longer shares its name with the repository's
``baselines/`` scripts. ``import undulating_marl.baselines`` and its modules
(``undulating_marl.baselines.controller``, ``.safe``, ``.policies``, ``.registry``) still
work, with a ``FutureWarning`` at the first of them: each is the same module object as
its ``undulating_marl.policies`` namesake, so its names, private ones included, and
anything set on it are shared.
"""

import sys
import warnings

from undulating_marl.core._validation import user_stacklevel
from undulating_marl.policies import controller, policies, registry, safe

__all__ = ["controller", "policies", "registry", "safe"]

warnings.warn("undulating_marl.baselines is renamed undulating_marl.policies, and the old name goes in 1.0: import "
              "undulating_marl.policies instead (from undulating_marl.policies import ScriptedPolicy; "
              "undulating_marl.baselines.<module> is undulating_marl.policies.<module>)", FutureWarning,
              stacklevel=user_stacklevel())

# `import undulating_marl.baselines.safe` finds the module here and imports nothing again
for _name in __all__:
    sys.modules[f"{__name__}.{_name}"] = sys.modules[f"undulating_marl.policies.{_name}"]
