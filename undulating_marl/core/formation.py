"""Formation geometry: desired formations, their global targets (eq. 2), target-robot
allocation (eq. 4 and alternatives) and the paper's measures P(k) and Q(k).

All functions are batched over a leading batch axis: positions are (B, n, 2).
Distances are measured in the ground plane (x, y). MODEL.md fixes eq. (1) in the ground
plane; using the same metric for allocation, consensus and the error keeps them
consistent (target heights follow from the terrain and add nothing to steer by).

A formation is ``n`` offsets ``(forward, right)`` in the leader's frame, in metres;
offset 0 is the leader's and must be (0, 0).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core import _kernels
from undulating_marl.core._validation import check_array, check_choice, check_int, check_positive, set_field

__all__ = [
    "PAPER_FORMATION",
    "FORMATION_KINDS",
    "ALLOCATION_KINDS",
    "Formation",
    "make_formation",
    "formation_targets",
    "distance_matrix",
    "assigned_targets",
    "allocate",
    "allocate_pairwise_swap",
    "allocate_optimal",
    "target_distances",
    "formation_error",
    "pairwise_distances",
    "min_pairwise_distance",
    "collision_pairs",
]

#: The paper's 10-robot formation (Section 4): rows are (forward, right) offsets in m.
PAPER_FORMATION = np.array(
    [
        [0, 10, -10, 20, 10, 0, -10, -20, 10, -10],
        [0, 0, 0, -10, -10, -10, -10, -10, -20, -20],
    ],
    dtype=np.float64,
).T


@dataclasses.dataclass(frozen=True, eq=False)
class Formation:
    """A desired formation: ``offsets`` (n, 2) of (forward, right) in the leader frame."""

    offsets: Any
    name: str = "custom"

    def __post_init__(self) -> None:
        off = check_array("Formation", "offsets", self.offsets, ndim=2)
        if off.shape[1] != 2 or off.shape[0] < 1:
            raise ValueError(f"Formation.offsets must be (n, 2) with n >= 1, got {off.shape}")
        if not np.allclose(off[0], 0.0):
            raise ValueError(f"Formation.offsets[0] is the leader's and must be (0, 0), got {off[0]}")
        if off.shape[0] > 1:
            d = np.linalg.norm(off[:, None, :] - off[None, :, :], axis=-1)
            d[np.diag_indices_from(d)] = np.inf
            if np.min(d) <= 0:
                raise ValueError("Formation.offsets has two equal slots")
        set_field(self, "offsets", off)

    @property
    def n(self) -> int:
        return int(self.offsets.shape[0])

    @property
    def min_spacing(self) -> float:
        """Smallest distance between two slots (m); inf for one robot."""
        if self.n < 2:
            return float("inf")
        d = np.linalg.norm(self.offsets[:, None, :] - self.offsets[None, :, :], axis=-1)
        d[np.diag_indices_from(d)] = np.inf
        return float(np.min(d))


def _line(n: int, s: float) -> np.ndarray:
    k = np.arange(n)
    right = s * np.where(k % 2 == 1, (k + 1) // 2, -(k // 2))
    return np.column_stack([np.zeros(n), right])


def _column(n: int, s: float) -> np.ndarray:
    return np.column_stack([-s * np.arange(n), np.zeros(n)])


def _wedge(n: int, s: float) -> np.ndarray:
    k = np.arange(n)
    rank = (k + 1) // 2
    side = np.where(k % 2 == 1, 1.0, -1.0)
    h = s / np.sqrt(2.0)  # neighbours along each arm are s apart
    return np.column_stack([-h * rank, side * h * rank])


def _diamond(n: int, s: float) -> np.ndarray:
    # A square lattice turned by 45 degrees, leader at its front vertex, spacing s.
    m = int(np.ceil(np.sqrt(n)))
    h = s / np.sqrt(2.0)
    pts = sorted(
        ((i + j, i, j) for i in range(m) for j in range(m)), key=lambda t: (t[0], t[1])
    )[:n]
    return np.array([[-(i + j) * h, (i - j) * h] for _, i, j in pts], dtype=np.float64).reshape(n, 2)


def _grid(n: int, s: float) -> np.ndarray:
    m = int(np.ceil(np.sqrt(n)))
    c = (m - 1) // 2
    pts = [(0, c)] + [(i, j) for i in range(m) for j in range(m) if (i, j) != (0, c)]
    return np.array([[-i * s, (j - c) * s] for i, j in pts[:n]], dtype=np.float64).reshape(n, 2)


def _circle(n: int, s: float) -> np.ndarray:
    # Leader at the centre, followers evenly on a circle: chord spacing s, and at least
    # s from the leader.
    if n == 1:
        return np.zeros((1, 2))
    m = n - 1
    radius = s if m == 1 else max(s, s / (2.0 * np.sin(np.pi / m)))
    ang = 2.0 * np.pi * np.arange(m) / m
    ring = np.column_stack([radius * np.cos(ang), radius * np.sin(ang)])
    return np.vstack([np.zeros((1, 2)), ring])


#: Formation name -> its offsets (units of ``formation_spacing``).
FORMATION_KINDS = {
    "paper": None,
    "line": _line,
    "column": _column,
    "wedge": _wedge,
    "diamond": _diamond,
    "grid": _grid,
    "circle": _circle,
}


def make_formation(spec: Any = "paper", n: int | None = None, spacing: float = 10.0) -> Formation:
    """A formation by name (see :data:`FORMATION_KINDS`), from an (n, 2) array, or as is.

    ``"paper"`` is the paper's 10-robot formation (``n`` must be 10 or None). The other
    names build ``n`` slots ``spacing`` metres apart.
    """
    if isinstance(spec, Formation):
        if n is not None and spec.n != n:
            raise ValueError(f"formation has {spec.n} slots but n={n}")
        return spec
    if isinstance(spec, str):
        if spec not in FORMATION_KINDS:
            raise ValueError(f"unknown formation {spec!r}; known: {sorted(FORMATION_KINDS)}")
        if spec == "paper":
            if n not in (None, 10):
                raise ValueError(f"the paper's formation has 10 robots, got n={n}")
            return Formation(PAPER_FORMATION, name="paper")
        if n is None:
            raise ValueError(f"formation {spec!r} needs the number of robots n")
        check_int("make_formation", "n", n, minimum=1)
        spacing = check_positive("make_formation", "spacing", spacing)
        return Formation(FORMATION_KINDS[spec](int(n), spacing), name=spec)  # type: ignore[misc]
    f = Formation(spec)
    if n is not None and f.n != n:
        raise ValueError(f"formation has {f.n} slots but n={n}")
    return f


def formation_targets(leader_pos: np.ndarray, leader_psi: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Eq. (2): global slot positions D (B, n, 2).

    D_i = p_L + d_i,forward * u + d_i,right * u_r with u = (cos psi_L, sin psi_L) and
    u_r = (sin psi_L, -cos psi_L). ``leader_pos`` (B, 2), ``leader_psi`` (B,), ``offsets``
    (n, 2) or (B, n, 2).
    """
    dt = leader_pos.dtype
    off = np.asarray(offsets, dtype=dt)
    c = np.cos(leader_psi)[..., None]
    s = np.sin(leader_psi)[..., None]
    f, r = off[..., 0], off[..., 1]
    out = np.empty(np.broadcast_shapes(c.shape, f.shape) + (2,), dtype=dt)
    # written out (not a matrix product) so that it rounds as the compiled task update does
    out[..., 0] = leader_pos[..., None, 0] + (f * c + r * s)
    out[..., 1] = leader_pos[..., None, 1] + (f * s - r * c)
    return out


def distance_matrix(pos: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """(B, n, m) ground-plane distances from each robot to each slot."""
    dx = pos[..., :, None, 0] - slots[..., None, :, 0]
    dy = pos[..., :, None, 1] - slots[..., None, :, 1]
    return np.sqrt(dx * dx + dy * dy)


def assigned_targets(slots: np.ndarray, assignment: np.ndarray) -> np.ndarray:
    """Targets T (B, n, 2): robot i's target is slot ``assignment[b, i]``."""
    if slots.ndim == 3 and assignment.ndim == 2:
        return slots[np.arange(slots.shape[0])[:, None], assignment]
    return np.take_along_axis(slots, assignment[..., None], axis=-2)


def target_distances(pos: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """``|T_i - x_i|`` (B, n) in the ground plane."""
    d = targets - pos
    return np.sqrt((d * d).sum(axis=-1))


def allocate_pairwise_swap(pos: np.ndarray, slots: np.ndarray, assignment: np.ndarray,
                           neighbours: int = 0) -> np.ndarray:
    """Eq. (4): one pass over follower pairs (i, j), i < j in a fixed order; swap their
    slots where that makes the sum of their two distances strictly smaller.

    Every swap strictly lowers the total distance, so the result is never worse than
    the input. The leader (robot 0) keeps slot 0. Batched over B. The pass is
    sequential (a swap changes the later comparisons), so it is O(n^2) per environment;
    it runs compiled, over all environments in one call (in parallel over environments
    for large batches, see :mod:`undulating_marl.core._kernels`). Distances are compared
    in float64.

    ``neighbours`` = k > 0 restricts the pass to pairs of robots among each other's k
    nearest (by ground distance, ties by lower index; from the cell-grid neighbour
    search), in the same lexicographic order: O(n k) instead of O(n^2), for swarms of
    hundreds. With k >= n - 1 it is the full pass. The readable reference of both passes
    is ``tests/reference/numpy_routes.py``.
    """
    asg = np.array(assignment, dtype=np.intp, copy=True)
    n = asg.shape[-1]
    if n < 3:
        return asg
    pos64 = np.ascontiguousarray(pos, dtype=np.float64)
    slots64 = np.ascontiguousarray(slots, dtype=np.float64)
    if 0 < neighbours < n - 1:
        _kernels.swap_pass_near(pos64, slots64, asg, neighbours)
    else:
        _kernels.swap_pass(pos64, slots64, asg)
    return asg


def allocate_optimal(pos: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Minimum-total-distance assignment of followers to slots 1..n-1 (Hungarian)."""
    from scipy.optimize import linear_sum_assignment

    dm = distance_matrix(pos, slots).astype(np.float64)
    bsz, n, _ = dm.shape
    asg = np.zeros((bsz, n), dtype=np.intp)
    if n < 2:
        return asg
    for b in range(bsz):
        r, c = linear_sum_assignment(dm[b, 1:, 1:])
        asg[b, 1 + r] = 1 + c
    return asg


ALLOCATION_KINDS = ("fixed", "swap", "optimal")


def allocate(kind: str, pos: np.ndarray, slots: np.ndarray, assignment: np.ndarray,
             neighbours: int = 0) -> np.ndarray:
    """New assignment by ``kind``: ``"fixed"`` (keep), ``"swap"`` (eq. 4; ``neighbours``
    as in :func:`allocate_pairwise_swap`), ``"optimal"``."""
    check_choice("allocate", "kind", kind, ALLOCATION_KINDS)
    if kind == "fixed":
        return np.array(assignment, dtype=np.intp, copy=True)
    if kind == "swap":
        return allocate_pairwise_swap(pos, slots, assignment, neighbours)
    return allocate_optimal(pos, slots)


def formation_error(pos: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """``P(k) = sum_i |x_i - T_i|`` per environment (B,), metres."""
    return target_distances(pos, targets).sum(axis=-1)


def pairwise_distances(pos: np.ndarray) -> np.ndarray:
    """(B, n, n) distances between robots; the diagonal is +inf."""
    d = distance_matrix(pos, pos)
    n = pos.shape[-2]
    idx = np.arange(n)
    d[..., idx, idx] = np.inf
    return d


def min_pairwise_distance(pos: np.ndarray) -> np.ndarray:
    """``Q(k) = min_{i != j} |x_i - x_j|`` per environment (B,); inf for one robot."""
    return pairwise_distances(pos).min(axis=(-2, -1))


def collision_pairs(pos: np.ndarray, body_radius: float) -> np.ndarray:
    """(B, n, n) bool: robots i and j closer than twice the body radius (symmetric)."""
    return pairwise_distances(pos) < 2.0 * body_radius
