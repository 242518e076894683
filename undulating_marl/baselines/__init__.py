"""The baseline policies: the paper's scripted controller and its variants, and the policy classes (scripted, random, SB3 models) that drive an env through its interface.

The scripted variants are looked up by name in :mod:`~undulating_marl.baselines.registry`;
the laws register there when their modules are imported, which this package does.
"""

from undulating_marl.baselines import controller, registry, safe  # noqa: F401  (they fill the registry)
