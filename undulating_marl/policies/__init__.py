"""The baseline policies: the paper's scripted controller and its variants, and the
policy classes (scripted, random, SB3 models) that drive an env through its interface.

=================  =======================================================================
``registry.py``    ``ControllerConfig``, the control laws and the named variants: every
                   lookup of a scripted policy by name
``controller.py``  the paper's law, eqs. (1), (3), (5), and its variants (``paper``,
                   ``paper_no_tilt``, ``lookahead``, ``lookahead_pf``, ``safe_lookahead``)
``safe.py``        the ``safe`` law and its variant
``policies.py``    ``Policy`` and ``ScriptedPolicy``, ``RandomPolicy``, ``SB3Policy``
=================  =======================================================================

This package imports every law, so the registry is full once any part of it is
imported; the names most users need are here: ``from undulating_marl.policies import
ScriptedPolicy``. It was ``undulating_marl.baselines`` until 0.10 (an alias that warns
is kept until 1.0): the name is the repository's ``baselines/`` scripts' now.
"""

from undulating_marl.policies import controller, registry, safe  # noqa: F401  (each law registers itself)
from undulating_marl.policies.policies import (
    TRUST_WARNING,
    Policy,
    RandomPolicy,
    SB3Policy,
    ScriptedPolicy,
    commands_to_actions,
)
from undulating_marl.policies.registry import (
    CONTROLLER_VARIANTS,
    ControllerConfig,
    control,
    controller_variant,
    register_variant,
)

__all__ = ["Policy", "ScriptedPolicy", "RandomPolicy", "SB3Policy", "commands_to_actions", "TRUST_WARNING",
           "ControllerConfig", "CONTROLLER_VARIANTS", "controller_variant", "register_variant", "control"]
