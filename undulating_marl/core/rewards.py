"""Reward terms by name, and their weights.

Each step every robot gets one float per term; the reward is ``sum(weight * term)``.
The names here are the names in ``info["reward_terms"]``, in ``RewardWeights``, in the
evaluation tables and in the plots.

==============  ==============================================================  ==============
term            meaning (per robot, per step)                                   default weight
==============  ==============================================================  ==============
``formation``   distance to its target slot (m); the leader's is the            -0.02
                mean of the followers' (the team's formation error)
``progress``    decrease of its distance still to go (m): the change            1.0
                of :func:`~undulating_marl.core.guidance.progress_potential`
``tilt``        the paper's theta in [0, 1]                                     -0.5
``collision``   1 if closer than 2 body radii to another robot                  -1.0
``toppled``     1 when its stability margin falls below 0 (see below)           -10.0
``control``     effort, (a_v^2 + a_omega^2) / 2 of the scaled action            -0.01
``success``     1 on the step the task is completed                             10.0
``climb``       height gained (m, 0 when descending): the work against          0.0
                gravity per unit of m g, for energy-aware rewards
==============  ==============================================================  ==============

``toppled`` is paid once, on the step of toppling, with ``topple="terminate"``; with
``topple="penalty"`` it is paid on every step the robot is past its tipping point.

**Why these weights.** ``progress`` (1.0) is the dense signal: it is potential-based
(Ng et al. 1999), the change of the distance still to go, with slot motion and
reallocation included, so an episode's sum is the start distance minus the end distance
(about 20-60 m on the default field) whatever the policy does: it shapes without
changing which policies are best, and a goal that moves (a spinning leader) cannot be
farmed. The leader's distance to go is its route to the last waypoint in the mission
and 0 when gathering; its ``formation`` term, the team's mean slot distance, is its
objective when it is an agent (it gains by keeping still while the team forms, like
the paper's leader). ``success`` (10) is the sparse goal, worth a few progress-metres
per robot so that finishing matters more than the last metre. ``formation`` (-0.02 per
metre per step) keeps a gradient once a robot is near its slot and makes slow
gathering cost: 300 steps 5 m off cost 30, about a missed success. ``tilt`` (-0.5 per
step at theta 1) and ``toppled`` (-10, a lost robot is as bad as a missed success) make
terrain matter; a robot on the default field at theta 0.1 pays 0.05 a step.
``collision`` (-1 a step) outweighs a step's progress at full speed (1.2 m), so
barging through a neighbour does not pay. ``control`` (-0.01) is a tie-breaker against
jitter. ``climb`` is reported but weighs nothing by default (reweight it with
``reward_weights`` or :class:`~undulating_marl.envs.wrappers.ReweightTerms`).

``formation_v2`` measured ``progress`` against the goal at the start of each step, so a
goal that moved paid: in ``gathering_all`` a learned leader that spun in place let its
followers farm it (episode sum 220 against about 21 for a policy that solves the task).

Adding a term is one function and one weight: decorate a function of
:class:`TermInputs` with ``@reward_term("name")`` below and add a field ``name`` to
:class:`RewardWeights`. The module checks at import that the two lists agree, in order.
Terms are multiplied by the robot's alive mask (a finished robot earns 0). The first
:data:`COMPILED_TERMS` are also computed by the compiled route
(``_step_kernels.reward_terms``, bit-identical); terms after them run as numpy on
either route.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from undulating_marl.core._validation import check_real, from_mapping, set_field

__all__ = ["REWARD_TERMS", "COMPILED_TERMS", "TERM_FUNCTIONS", "TermInputs", "RewardWeights", "reward_term",
           "compute_terms", "combine", "formation_term"]


@dataclasses.dataclass(frozen=True)
class TermInputs:
    """What a reward term may read about one step of B environments of n robots.
    Arrays are (B, n) unless said; positions in metres, in the simulation's frame."""

    goals_before: np.ndarray
    """(B, n, 2) each robot's steering goal at the start of the step."""
    pos_before: np.ndarray
    """(B, n, 2) positions at the start of the step."""
    pos_after: np.ndarray
    """(B, n, 2) positions at the end of the step."""
    z_before: np.ndarray
    """Heights at the start of the step (m)."""
    z_after: np.ndarray
    """Heights at the end of the step (m)."""
    slot_distance: np.ndarray
    """Distance to the allocated slot after the step (m); 0 for the leader."""
    potential_before: np.ndarray
    """Distance still to go at the start of the step (m, see ``guidance.progress_potential``)."""
    potential_after: np.ndarray
    """Distance still to go at the end of the step (m), against the goals of the new state."""
    theta: np.ndarray
    """The paper's tilt after the step."""
    margin: np.ndarray
    """Stability margin after the step (1 flat, 0 tipping)."""
    toppled_before: np.ndarray
    """bool: the robot had toppled before the step."""
    topple_ends: bool
    """Whether a topple ends the robot's episode (``topple="terminate"``)."""
    phase_before: np.ndarray
    """(B,) task phase at the start of the step."""
    phase_after: np.ndarray
    """(B,) task phase at the end of the step."""
    done_phase: int
    """The phase code of a completed task."""
    collision: np.ndarray
    """bool: within two body radii of another robot after the step."""
    effort: np.ndarray
    """Half the squared norm of the clipped action."""


#: name -> function of :class:`TermInputs` returning (B, n), in registration order.
TERM_FUNCTIONS: dict[str, Callable[[TermInputs], Any]] = {}


def reward_term(name: str) -> Callable[[Callable[[TermInputs], Any]], Callable[[TermInputs], Any]]:
    """Register ``fn(inputs) -> (B, n)`` as the reward term ``name`` (see the module docstring)."""
    def register(fn: Callable[[TermInputs], Any]) -> Callable[[TermInputs], Any]:
        if name in TERM_FUNCTIONS:
            raise ValueError(f"reward term {name!r} is registered twice")
        TERM_FUNCTIONS[name] = fn
        return fn

    return register


def formation_term(slot_distance: np.ndarray) -> np.ndarray:
    """The ``formation`` term from slot distances (B, n): the followers' own; the
    leader's (column 0, slot distance 0) the mean of the followers'."""
    out = slot_distance.copy()
    out[:, 0] = slot_distance[:, 1:].mean(axis=1)
    return out


@reward_term("formation")
def _formation(x: TermInputs) -> Any:
    return formation_term(x.slot_distance)


@reward_term("progress")
def _progress(x: TermInputs) -> Any:
    return x.potential_before - x.potential_after


@reward_term("tilt")
def _tilt(x: TermInputs) -> Any:
    return x.theta


@reward_term("collision")
def _collision(x: TermInputs) -> Any:
    return x.collision


@reward_term("toppled")
def _toppled(x: TermInputs) -> Any:
    now = x.margin < 0
    return now & ~x.toppled_before if x.topple_ends else now


@reward_term("control")
def _control(x: TermInputs) -> Any:
    return x.effort


@reward_term("success")
def _success(x: TermInputs) -> Any:
    return ((x.phase_after == x.done_phase) & (x.phase_before != x.done_phase))[:, None]


@reward_term("climb")
def _climb(x: TermInputs) -> Any:
    return np.maximum(x.z_after - x.z_before, 0.0)


REWARD_TERMS = tuple(TERM_FUNCTIONS)
#: The terms the compiled route computes in one kernel, in this order.
COMPILED_TERMS = ("formation", "progress", "tilt", "collision", "toppled", "control", "success")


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
    climb: float = 0.0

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


def _check_registry() -> None:
    fields = tuple(f.name for f in dataclasses.fields(RewardWeights))
    if fields != REWARD_TERMS:
        raise ImportError(f"undulating_marl.core.rewards: RewardWeights fields {fields} must be the registered reward "
                          f"terms {REWARD_TERMS}, in order: a term is one @reward_term function and one weight")
    if REWARD_TERMS[:len(COMPILED_TERMS)] != COMPILED_TERMS:
        raise ImportError(f"undulating_marl.core.rewards: the first terms must be the compiled ones {COMPILED_TERMS}")


_check_registry()


def compute_terms(inputs: TermInputs, alive: np.ndarray | np.floating, out: np.ndarray,
                  names: tuple[str, ...] = REWARD_TERMS) -> None:
    """Write each term of ``names`` times ``alive`` into the rows of ``out`` (len(names),
    B, n) float32, computed in the state's dtype and rounded once to float32."""
    for row, name in zip(out, names, strict=True):
        np.multiply(TERM_FUNCTIONS[name](inputs), alive, out=row)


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
