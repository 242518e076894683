"""The observation layout: one table from which the observation's size, its bounds, the
code that fills it and the documentation all come.

Each robot observes a float32 vector, egocentric and bounded (``s`` is
``EnvConfig.obs_scale`` metres). :data:`FIELDS` lists its parts in order; the
neighbour block has ``3 * n_neighbours`` entries and the height patch
``heightmap_patch ** 2``. :func:`layout` resolves the slices for a config,
:func:`bounds` gives the space's low and high, and :func:`table` the text table below
(the same table the env's and the world's docstrings point to). The compiled
observation (``_step_kernels.observations``) writes each part at the start
:func:`index` gives it, and is tested against the numpy reference in
``tests/reference/numpy_routes.py`` (to float32 rounding), which writes the parts through
:func:`index` too.

With ``TaskConfig.self_allocation`` the env tells no follower its slot: its goal entries
read distance 0, and the ``slots`` block lists every follower slot instead (nearest
first), so that the agents must share the slots out among themselves.

The steering goal is the allocated slot for a follower, the current waypoint for the
leader in the mission task (its own position, i.e. distance 0, when gathering).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["ObsField", "FIELDS", "layout", "index", "size", "bounds", "table"]


@dataclasses.dataclass(frozen=True)
class ObsField:
    """One part of the observation: ``width`` entries (or a per-config block) in
    [low, high]."""

    name: str
    width: int | str
    """Entries, or ``"neighbours"`` (3 per neighbour) / ``"patch"`` (patch side squared) /
    ``"role"`` (1 where the leader is an agent, else none) / ``"slots"`` (2 per follower
    slot, with ``TaskConfig.self_allocation``; else none)."""
    low: float
    high: float
    meaning: str


_HALF_PI = math.pi / 2

#: The parts of one robot's observation, in order.
FIELDS: tuple[ObsField, ...] = (
    ObsField("speed", 1, -1.0, 1.0, "own speed v / v_max"),
    ObsField("yaw_rate", 1, -1.0, 1.0, "own yaw rate omega / omega_max"),
    ObsField("goal_direction", 2, -1.0, 1.0, "direction to own steering goal in the body frame (cos, sin; + left)"),
    ObsField("goal_distance", 1, 0.0, 1.0, "distance to own steering goal, tanh(d / s)"),
    ObsField("pitch", 1, -_HALF_PI, _HALF_PI, "pitch (rad, + nose up)"),
    ObsField("roll", 1, -_HALF_PI, _HALF_PI, "roll (rad, + right side down)"),
    ObsField("theta", 1, 0.0, 1.0, "theta, the paper's tilt"),
    ObsField("margin", 1, -1.0, 1.0, "stability margin (1 flat, 0 tipping)"),
    ObsField("slope", 2, -_HALF_PI, _HALF_PI, "terrain slope along the heading and to the right, atan (rad)"),
    ObsField("leader_position", 2, -1.0, 1.0, "leader position in the body frame, tanh(x / s)"),
    ObsField("leader_heading", 2, -1.0, 1.0, "leader heading relative to own (cos, sin)"),
    ObsField("phase", 3, 0.0, 1.0, "phase one-hot (gathering, path following, done)"),
    ObsField("neighbours", "neighbours", -1.0, 1.0,
             "k-th nearest neighbour: forward, right (tanh(. / s)), present (1, or 0 for padding)"),
    ObsField("patch", "patch", -1.0, 1.0, "egocentric height patch, tanh(dz / 2 m), row-major, rows ahead first"),
    ObsField("role", "role", 0.0, 1.0,
             "1 for the leader (robot 0), 0 for a follower; only where the leader is an agent (controlled=\"all\")"),
    ObsField("slots", "slots", -1.0, 1.0,
             "every follower slot, nearest first: forward, right (tanh(. / s)); only with self_allocation"),
)


def _width(field: ObsField, n_neighbours: int, heightmap_patch: int, n_slots: int, role: bool) -> int:
    if field.width == "neighbours":
        return 3 * n_neighbours
    if field.width == "patch":
        return heightmap_patch * heightmap_patch
    if field.width == "role":
        return 1 if role else 0
    if field.width == "slots":
        return 2 * n_slots
    return int(field.width)


def layout(n_neighbours: int = 4, heightmap_patch: int = 0, n_slots: int = 0,
           role: bool = False) -> dict[str, tuple[slice, ObsField]]:
    """``name -> (slice, field)`` for a config's neighbour count, patch side, observed
    slots (``EnvConfig.observed_slots``: the followers' count with self-allocation, else 0)
    and whether the role bit is observed (``EnvConfig.observes_role``: the leader is an
    agent)."""
    out: dict[str, tuple[slice, ObsField]] = {}
    start = 0
    for f in FIELDS:
        w = _width(f, n_neighbours, heightmap_patch, n_slots, role)
        out[f.name] = (slice(start, start + w), f)
        start += w
    return out


#: Start index of every fixed-width part (they do not depend on the config).
_START = {name: sl.start for name, (sl, f) in layout().items() if isinstance(f.width, int)}


def index(name: str) -> int:
    """Start index of a fixed-width part, e.g. ``index("pitch")`` is 5."""
    return _START[name]


#: Entries before the neighbour block (the fixed part).
FIXED = _START["phase"] + 3


def size(n_neighbours: int = 4, heightmap_patch: int = 0, n_slots: int = 0, role: bool = False) -> int:
    """Length of one robot's observation."""
    return FIXED + 3 * n_neighbours + heightmap_patch * heightmap_patch + int(bool(role)) + 2 * n_slots


def bounds(n_neighbours: int = 4, heightmap_patch: int = 0, n_slots: int = 0,
           role: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), float32, of the observation space."""
    lo = np.empty(size(n_neighbours, heightmap_patch, n_slots, role), dtype=np.float32)
    hi = np.empty_like(lo)
    for sl, f in layout(n_neighbours, heightmap_patch, n_slots, role).values():
        lo[sl], hi[sl] = f.low, f.high
    return lo, hi


def _fmt(v: float) -> str:
    return "pi/2" if v == _HALF_PI else "-pi/2" if v == -_HALF_PI else f"{v:g}"


def table(n_neighbours: int = 4, heightmap_patch: int = 0, n_slots: int = 0, role: bool = True) -> str:
    """The layout as a reStructuredText table (index, quantity, bounds)."""
    rows = []
    for sl, f in layout(n_neighbours, heightmap_patch, n_slots, role).values():
        if f.width == "neighbours":
            where = f"{sl.start} + 3k"
        elif f.width == "patch":
            where = "... (m x m)"
        elif f.width == "role":
            where = "... (1, or none)"
        elif f.width == "slots":
            where = "... (2 per slot)"
        else:
            where = str(sl.start) if sl.stop - sl.start == 1 else f"{sl.start} - {sl.stop - 1}"
        rows.append((where, f"``{f.name}``: {f.meaning}", f"[{_fmt(f.low)}, {_fmt(f.high)}]"))
    widths = [max(len(r[i]) for r in [*rows, ("index", "quantity", "bounds")]) for i in range(3)]
    rule = "  ".join("=" * w for w in widths)

    def line(r: tuple[str, str, str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()

    return "\n".join([rule, line(("index", "quantity", "bounds")), rule, *map(line, rows), rule])


if FIXED != 18 or layout()["neighbours"][0].start != FIXED:  # the compiled route writes 18 fixed entries
    raise ImportError("undulating_marl.core.observations: the fixed part must have 18 entries for the compiled route")

__doc__ = (__doc__ or "") + "\nThe layout (``n_neighbours`` = k, ``heightmap_patch`` = m):\n\n" + table() + "\n"
