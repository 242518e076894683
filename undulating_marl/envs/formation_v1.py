"""Retired: ``formation_v1`` became ``formation_v2`` in undulating_marl 0.4.0.

The same seed and actions give other rewards in v2: ``progress`` is potential-based
(the change of each robot's distance still to go, against the goals of the new state, so
a moving goal cannot be farmed) and the leader's ``formation`` term is the team's mean
slot distance; see ``CHANGELOG.md`` and the version history in
:mod:`undulating_marl.envs.parallel_env`. Importing this module raises, as PettingZoo does
for a retired environment version, so that no result is silently compared across versions.
"""

raise ImportError("undulating_marl.envs.formation_v1 was replaced by formation_v2 (undulating_marl 0.4.0); "
                  "the rewards differ between the versions, see CHANGELOG.md. Use "
                  "`from undulating_marl.envs import formation_v3` (formation_v2 became formation_v3 in 0.11.0).")
