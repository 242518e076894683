"""Retired: ``formation_v2`` became ``formation_v3`` in undulating_marl 0.11.0.

The same seed and actions give other results in v3: the compiled step runs in parallel
with its own transcendental functions (numbers move by float32 rounding, about 1e-6
relative per step, and grow along an episode as any perturbation does), and a robot that
topples gives back the ``progress`` it was paid; see ``CHANGELOG.md`` and the version
history in :mod:`undulating_marl.envs.parallel_env`. Importing this module raises, as
PettingZoo does for a retired environment version, so that no result is silently
compared across versions.
"""

raise ImportError("undulating_marl.envs.formation_v2 was replaced by formation_v3 (undulating_marl 0.11.0); "
                  "results differ between the versions, see CHANGELOG.md. Use "
                  "`from undulating_marl.envs import formation_v3`.")
