"""Reward terms by name, and their weights.

Each step every robot gets one float per term; the reward is ``sum(weight * term)``.
The names here are the names in ``info["reward_terms"]``, in ``RewardWeights``, in the
evaluation tables and in the plots.

==============  ======================================================  ==============
term            meaning (per robot, per step)                           default weight
==============  ======================================================  ==============
``formation``   distance to its target slot (m); the leader's is 0      -0.02
``progress``    how much closer to its steering goal it got (m)         1.0
``tilt``        the paper's theta in [0, 1]                             -0.5
``collision``   1 if closer than 2 body radii to another robot          -1.0
``toppled``     1 when its stability margin falls below 0 (see below)   -10.0
``control``     effort, (a_v^2 + a_omega^2) / 2 of the scaled action    -0.01
``success``     1 on the step the task is completed                     10.0
==============  ======================================================  ==============

``toppled`` is paid once, on the step of toppling, with ``topple="terminate"``; with
``topple="penalty"`` it is paid on every step the robot is past its tipping point.

The defaults are dense enough for PPO to learn the gathering task: ``progress`` pays
for moving toward the slot, ``formation`` keeps a gradient once there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from undulating_marl._validation import check_real, from_mapping, set_field

__all__ = ["REWARD_TERMS", "RewardWeights", "combine"]

REWARD_TERMS = ("formation", "progress", "tilt", "collision", "toppled", "control", "success")


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weight of each named reward term (see module docstring)."""

    formation: float = -0.02
    progress: float = 1.0
    tilt: float = -0.5
    collision: float = -1.0
    toppled: float = -10.0
    control: float = -0.01
    success: float = 10.0

    def __post_init__(self) -> None:
        for name in REWARD_TERMS:
            set_field(self, name, check_real("RewardWeights", name, getattr(self, name)))

    @classmethod
    def from_any(cls, value: Any) -> RewardWeights:
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            return from_mapping(cls, value)
        raise ValueError(f"reward_weights must be a RewardWeights or a mapping, got {value!r}")

    def as_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in REWARD_TERMS}


def combine(terms: Mapping[str, np.ndarray], weights: Mapping[str, float]) -> np.ndarray:
    """``sum(weights[k] * terms[k])`` over the names in ``weights``."""
    total = None
    for name, w in weights.items():
        if name not in terms:
            raise ValueError(f"unknown reward term {name!r}; known: {sorted(terms)}")
        part = w * terms[name]
        total = part if total is None else total + part
    if total is None:
        return np.zeros_like(next(iter(terms.values())))
    return total
