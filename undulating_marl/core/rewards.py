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

**Your own term, from your own code** (no package edit): decorate a function of
:class:`TermInputs` with ``@reward_term("name")`` and give its weight in ``reward_weights``
(``{"name": -0.1}``); an env computes the user terms its weights name, after the
built-in ones (:attr:`RewardWeights.names`), on every entry point.

**A built-in term** is one function and one weight in this module: decorate a function
with ``@reward_term("name")`` below and add a field ``name`` to :class:`RewardWeights`.
Give it its compiled form beside it, a ``@numba.njit`` function of one robot's
:data:`COMPILED_INPUTS` (``reward_term("name", compiled=_name_q)``): the step runs every
term that has one in one kernel written from the registry
(``_step_kernels.reward_terms``), and the numpy function is the term's readable
definition, which ``tests/core/test_rewards.py`` holds the compiled form to. The module
checks at import that the two lists agree, in order, and that every built-in term has a
compiled form. Terms are multiplied by the robot's alive mask (a finished robot earns 0).
A user term without a compiled form runs as numpy after the kernel.

``progress`` of a robot that topples and leaves (``topple="terminate"``): on the step it
falls, the term gives back what progress paid it, so that its episode's progress is
``min(0, start - now)`` (``formation_v3``; in v2 a robot that fell kept the credit of
where it fell, and on a 40-degree field a robot that fell at step 2 scored +1.03).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from undulating_marl.core import _kernels
from undulating_marl.core._validation import check_real, from_mapping, set_field

__all__ = ["REWARD_TERMS", "COMPILED_TERMS", "COMPILED_FORMS", "COMPILED_INPUTS", "TERM_FUNCTIONS", "TermInputs", "RewardWeights", "reward_term",
           "user_terms", "compute_terms", "combine", "formation_term"]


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
    potential_start: np.ndarray
    """Distance still to go at the start of the robot's episode (m)."""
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


#: name -> function of :class:`TermInputs` returning (B, n), in registration order: the
#: built-in terms (:data:`REWARD_TERMS`), then any registered from user code.
TERM_FUNCTIONS: dict[str, Callable[[TermInputs], Any]] = {}

#: name -> the term's compiled form (``reward_term(name, compiled=...)``), where it has one.
COMPILED_FORMS: dict[str, Any] = {}

#: The scalars a compiled term form takes, in this order, for one robot after one step:
#: its slot distance (m, 0 for the leader), the team's formation error (the followers'
#: mean slot distance, m), whether it is the leader (robot 0), its distance still to go
#: before and after the step and at the start of its episode (m), theta, the stability
#: margin, whether it had toppled before the step, whether a topple ends its episode,
#: whether the task was completed on this step, whether it is within two body radii of
#: another robot, its control effort, and its height before and after (m). The fields of
#: :class:`TermInputs` of the same names, one robot's values.
COMPILED_INPUTS = ("slot_distance", "team_error", "is_leader", "potential_before", "potential_after",
                   "potential_start", "theta", "margin", "toppled_before", "topple_ends", "completed",
                   "collision", "effort", "z_before", "z_after")

_BUILTIN_DONE = False  # set once the package's own terms are registered (end of this module)


def reward_term(name: str, compiled: Any = None) -> Callable[[Callable[[TermInputs], Any]], Callable[[TermInputs], Any]]:
    """Register ``fn(inputs) -> (B, n)`` as the reward term ``name``.

    ``compiled``, optional, is the same term as a numba-compiled function of one robot
    (``@numba.njit``), taking the scalars :data:`COMPILED_INPUTS` in that order and
    returning one number. Where a term has one, the step computes it inside the compiled
    term kernel, with the other compiled terms, in parallel over environments; without
    one, ``fn`` runs in numpy after the kernel (the cost of a few array operations per
    step). The two must agree (the package's tests check its own terms; check yours).

    From your own code (no package edit), this adds a **user term**: an env computes it
    when its ``reward_weights`` names it (weight 0 reports it without paying it), e.g.
    ``um.parallel_env(reward_weights={"speed": -0.1})``; it then appears in the infos'
    ``reward_terms``, the batched envs' term blocks, the evaluation tables and the
    TorchRL info keys, after the built-in terms. The training scripts import the module
    that registers it with ``--import``. Registering a user term again under the same
    name replaces its function (a notebook cell run twice); a built-in name is refused.
    Names are Python identifiers.
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a reward term's name must be a Python identifier, got {name!r}")
    if _BUILTIN_DONE and name in REWARD_TERMS:
        raise ValueError(f"{name!r} is a built-in reward term; give your term another name "
                         f"(built-in: {list(REWARD_TERMS)})")
    if _BUILTIN_DONE and (name in _RESERVED or name.startswith("_")):
        raise ValueError(f"{name!r} cannot name a reward term: it is a name of RewardWeights itself (or private); "
                         "choose another")

    if compiled is not None and not (callable(compiled) and hasattr(compiled, "py_func")):
        raise ValueError(f"reward_term({name!r}, compiled=...) takes a numba-compiled function (@numba.njit) of "
                         f"the scalars {COMPILED_INPUTS}, got {compiled!r}")

    def register(fn: Callable[[TermInputs], Any]) -> Callable[[TermInputs], Any]:
        if not callable(fn):
            raise ValueError(f"@reward_term({name!r}) decorates a function of TermInputs, got {fn!r}")
        if not _BUILTIN_DONE and name in TERM_FUNCTIONS:
            raise ValueError(f"reward term {name!r} is registered twice")
        TERM_FUNCTIONS[name] = fn
        if compiled is None:
            COMPILED_FORMS.pop(name, None)
        else:
            COMPILED_FORMS[name] = compiled
        return fn

    return register


def user_terms() -> tuple[str, ...]:
    """The names of the reward terms registered from user code, in registration order."""
    return tuple(k for k in TERM_FUNCTIONS if k not in REWARD_TERMS)


def _compiled(fn: Callable[..., Any]) -> Any:
    """A built-in term's compiled form (``reward_term(..., compiled=)``)."""
    return _kernels._jit(fn)


def formation_term(slot_distance: np.ndarray) -> np.ndarray:
    """The ``formation`` term from slot distances (B, n): the followers' own; the
    leader's (column 0, slot distance 0) the mean of the followers'."""
    out = slot_distance.copy()
    out[:, 0] = slot_distance[:, 1:].mean(axis=1)
    return out


@_compiled
def _formation_q(slot_distance: Any, team_error: Any, is_leader: Any, *_: Any) -> Any:  # pragma: no cover
    return team_error if is_leader else slot_distance


@reward_term("formation", compiled=_formation_q)
def _formation(x: TermInputs) -> Any:
    return formation_term(x.slot_distance)


@_compiled
def _progress_q(slot_distance: Any, team_error: Any, is_leader: Any, potential_before: Any, potential_after: Any,
                potential_start: Any, theta: Any, margin: Any, toppled_before: Any, topple_ends: Any,
                *_: Any) -> Any:  # pragma: no cover
    if topple_ends and margin < 0 and not toppled_before:  # falling gives back what progress paid
        return min(potential_start - potential_after, 0.0) - (potential_start - potential_before)
    return potential_before - potential_after


@reward_term("progress", compiled=_progress_q)
def _progress(x: TermInputs) -> Any:
    step = x.potential_before - x.potential_after
    if not x.topple_ends:
        return step
    # On the step a robot topples (and leaves), it gives back what progress paid it: its
    # episode's progress becomes min(0, start - now), so falling never keeps credit.
    fell = (x.margin < 0) & ~x.toppled_before
    kept = np.minimum(x.potential_start - x.potential_after, 0.0) - (x.potential_start - x.potential_before)
    return np.where(fell, kept, step)


@_compiled
def _tilt_q(slot_distance: Any, team_error: Any, is_leader: Any, potential_before: Any, potential_after: Any,
            potential_start: Any, theta: Any, *_: Any) -> Any:  # pragma: no cover
    return theta


@reward_term("tilt", compiled=_tilt_q)
def _tilt(x: TermInputs) -> Any:
    return x.theta


@_compiled
def _collision_q(slot_distance: Any, team_error: Any, is_leader: Any, potential_before: Any, potential_after: Any,
                 potential_start: Any, theta: Any, margin: Any, toppled_before: Any, topple_ends: Any,
                 completed: Any, collision: Any, *_: Any) -> Any:  # pragma: no cover
    return 1.0 if collision else 0.0


@reward_term("collision", compiled=_collision_q)
def _collision(x: TermInputs) -> Any:
    return x.collision


@_compiled
def _toppled_q(slot_distance: Any, team_error: Any, is_leader: Any, potential_before: Any, potential_after: Any,
               potential_start: Any, theta: Any, margin: Any, toppled_before: Any, topple_ends: Any,
               *_: Any) -> Any:  # pragma: no cover
    return 1.0 if margin < 0 and not (topple_ends and toppled_before) else 0.0


@reward_term("toppled", compiled=_toppled_q)
def _toppled(x: TermInputs) -> Any:
    now = x.margin < 0
    return now & ~x.toppled_before if x.topple_ends else now


@_compiled
def _control_q(slot_distance: Any, team_error: Any, is_leader: Any, potential_before: Any, potential_after: Any,
               potential_start: Any, theta: Any, margin: Any, toppled_before: Any, topple_ends: Any,
               completed: Any, collision: Any, effort: Any, *_: Any) -> Any:  # pragma: no cover
    return effort


@reward_term("control", compiled=_control_q)
def _control(x: TermInputs) -> Any:
    return x.effort


@_compiled
def _success_q(slot_distance: Any, team_error: Any, is_leader: Any, potential_before: Any, potential_after: Any,
               potential_start: Any, theta: Any, margin: Any, toppled_before: Any, topple_ends: Any,
               completed: Any, *_: Any) -> Any:  # pragma: no cover
    return 1.0 if completed else 0.0


@reward_term("success", compiled=_success_q)
def _success(x: TermInputs) -> Any:
    return ((x.phase_after == x.done_phase) & (x.phase_before != x.done_phase))[:, None]


@_compiled
def _climb_q(slot_distance: Any, team_error: Any, is_leader: Any, potential_before: Any, potential_after: Any,
             potential_start: Any, theta: Any, margin: Any, toppled_before: Any, topple_ends: Any,
             completed: Any, collision: Any, effort: Any, z_before: Any, z_after: Any) -> Any:  # pragma: no cover
    return max(z_after - z_before, 0.0)


@reward_term("climb", compiled=_climb_q)
def _climb(x: TermInputs) -> Any:
    return np.maximum(x.z_after - x.z_before, 0.0)


#: The built-in terms, in order: every env computes these.
REWARD_TERMS = tuple(TERM_FUNCTIONS)
#: The built-in terms with a compiled form (every one of them): the step computes these,
#: and user terms registered with ``compiled=``, in one kernel.
COMPILED_TERMS = tuple(k for k in REWARD_TERMS if k in COMPILED_FORMS)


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
    extra: tuple[tuple[str, float], ...] = ()
    """Weights of user terms (``@reward_term`` from your own code), as ``(name, weight)``
    pairs in the order given: the env computes exactly these user terms. A mapping given
    to :meth:`from_any` puts its user-term keys here."""

    def __post_init__(self) -> None:
        for name in REWARD_TERMS:
            set_field(self, name, check_real("RewardWeights", name, getattr(self, name)))
        extra = self.extra.items() if isinstance(self.extra, Mapping) else self.extra
        try:
            pairs = [(k, w) for k, w in extra]
        except (TypeError, ValueError):
            raise ValueError(f"RewardWeights.extra must be (name, weight) pairs, got {self.extra!r}") from None
        seen: set[str] = set()
        out = []
        for name, w in pairs:
            if name in REWARD_TERMS or name in seen:
                raise ValueError(f"RewardWeights.extra names {name!r} twice or as a built-in term")
            _check_user_term(name)
            seen.add(name)
            out.append((name, check_real("RewardWeights", name, w)))
        set_field(self, "extra", tuple(out))

    @classmethod
    def from_any(cls, value: Any) -> RewardWeights:
        """From None (the defaults), a RewardWeights, or a mapping of term name to weight
        (built-in terms and registered user terms alike)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            values = dict(value)
            extra = [(k, values.pop(k)) for k in list(values) if k not in REWARD_TERMS and k != "extra"]
            if "extra" in values:  # the dataclass's own field, as dataclasses.asdict writes it
                extra = [*(tuple(p) for p in values.pop("extra")), *extra]
            for k, _ in extra:
                _check_user_term(k)
            return from_mapping(cls, values, extra=tuple(extra))
        raise ValueError(f"reward_weights must be a RewardWeights or a mapping, got {value!r}")

    @property
    def names(self) -> tuple[str, ...]:
        """The terms an env with these weights computes: the built-in ones, then the user
        terms of :attr:`extra`."""
        return REWARD_TERMS + tuple(k for k, _ in self.extra)

    def as_dict(self) -> dict[str, float]:
        """Every term's weight by name, in :attr:`names` order."""
        return {**{name: getattr(self, name) for name in REWARD_TERMS}, **dict(self.extra)}


def _check_user_term(name: Any) -> None:
    if not isinstance(name, str) or name not in TERM_FUNCTIONS or name in REWARD_TERMS:
        raise ValueError(
            f"unknown reward term {name!r}; built-in terms: {list(REWARD_TERMS)}; registered user terms: "
            f"{list(user_terms())}. Register your own with @undulating_marl.core.rewards.reward_term({name!r}) "
            "before building the env (the training scripts and the evaluation import its module with --import)")


def _check_registry() -> None:
    fields = tuple(f.name for f in dataclasses.fields(RewardWeights) if f.name != "extra")
    if fields != REWARD_TERMS:
        raise ImportError(f"undulating_marl.core.rewards: RewardWeights fields {fields} must be the registered reward "
                          f"terms {REWARD_TERMS}, in order: a term is one @reward_term function and one weight")
    if COMPILED_TERMS != REWARD_TERMS:
        raise ImportError("undulating_marl.core.rewards: every built-in term needs its compiled form "
                          f"(reward_term(name, compiled=...)); missing: {set(REWARD_TERMS) - set(COMPILED_TERMS)}")


_check_registry()
#: Names a user term cannot take: RewardWeights' own attributes (``extra``, ``names``, ...).
_RESERVED = frozenset(n for n in dir(RewardWeights) if not n.startswith("_"))
_BUILTIN_DONE = True


def compute_terms(inputs: TermInputs, alive: np.ndarray | np.floating, out: np.ndarray,
                  names: tuple[str, ...] = REWARD_TERMS) -> None:
    """Write each term of ``names`` times ``alive`` into the rows of ``out`` (len(names),
    B, n) float32, computed in the state's dtype and rounded once to float32."""
    frozen: TermInputs | None = None
    for row, name in zip(out, names, strict=True):
        if name in REWARD_TERMS:
            value = TERM_FUNCTIONS[name](inputs)
        else:  # a user term: it reads read-only views, and its shape and values are checked and named
            frozen = frozen or _read_only(inputs)
            try:
                raw = TERM_FUNCTIONS[name](frozen)
            except ValueError as exc:
                if "read-only" not in str(exc):
                    raise
                raise ValueError(f"user reward term {name!r} wrote into its inputs, which are read-only (a term "
                                 "must not change the state): compute into a new array instead") from exc
            value = _checked_user_value(name, raw, row.shape)
        np.multiply(value, alive, out=row)


def _read_only(inputs: TermInputs) -> TermInputs:
    """``inputs`` with every array a read-only view: a user term cannot move the robots."""
    def view(a: Any) -> Any:
        if isinstance(a, np.ndarray):
            a = a.view()
            a.flags.writeable = False
        return a

    return TermInputs(**{f.name: view(getattr(inputs, f.name)) for f in dataclasses.fields(TermInputs)})


_F32_MAX = float(np.finfo(np.float32).max)


def _checked_user_value(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """A user term's value as float64, refused by name unless it is numbers (bool, int or
    float), of shape (B, n), (B, 1) or () for one value everywhere, and finite in float32."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged lists and the like
        raise ValueError(f"user reward term {name!r} must return numbers of shape (B, n) = {shape}: {exc}") from exc
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"user reward term {name!r} must return numbers (bool, int or float) of shape (B, n) = "
                         f"{shape}, got {type(value).__name__} of dtype {raw.dtype}")
    if raw.shape not in (shape, (shape[0], 1), ()):
        hint = " (a per-environment value: return it as (B, 1))" if raw.shape == (shape[0],) else ""
        raise ValueError(f"user reward term {name!r} returned shape {raw.shape}; it must return (B, n) = {shape}, "
                         f"(B, 1) = {(shape[0], 1)} or a scalar{hint}")
    arr = raw.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        raise ValueError(f"user reward term {name!r} returned a NaN or an infinite value; a reward must be finite")
    if arr.size and np.abs(arr).max() > _F32_MAX:
        raise ValueError(f"user reward term {name!r} returned {np.abs(arr).max():.3g}, beyond float32's range "
                         f"({_F32_MAX:.3g}): the env's terms are float32")
    return arr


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
