"""Retired: ``formation_v0`` became ``formation_v1`` in undulating_marl 0.2.0, and that
became ``formation_v2`` in 0.4.0, and that ``formation_v3`` in 0.11.0.

The same seed and actions give other results in v1 (the bare env's defaults are the
default scenario, procedural fields are drivable by default, robots start only on stable
ground, maps far from the origin are simulated in a local frame) and again in v2 (the
``progress`` and ``formation`` terms); see ``CHANGELOG.md`` and the version history in
:mod:`undulating_marl.envs.parallel_env`. Importing this module raises, as PettingZoo does
for a retired environment version, so that no result is silently compared across versions.
"""

raise ImportError("undulating_marl.envs.formation_v0 was replaced by formation_v1 (undulating_marl 0.2.0) and that "
                  "by formation_v2 (0.4.0), and that by formation_v3 (0.11.0); results differ between the versions, "
                  "see CHANGELOG.md. Use `from undulating_marl.envs import formation_v3`.")
