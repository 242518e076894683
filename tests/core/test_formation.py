"""Formation geometry, eq. (2) targets, eq. (4) allocation and the measures P, Q."""

import math

import numpy as np
import pytest

from undulating_marl.core.formation import (
    FORMATION_KINDS,
    PAPER_FORMATION,
    allocate,
    allocate_optimal,
    allocate_pairwise_swap,
    assigned_targets,
    collision_pairs,
    formation_error,
    formation_targets,
    make_formation,
    min_pairwise_distance,
    target_distances,
)


def test_paper_formation_is_read_as_model_md_says():
    f = make_formation("paper")
    assert f.n == 10
    np.testing.assert_array_equal(f.offsets[:, 0], [0, 10, -10, 20, 10, 0, -10, -20, 10, -10])
    np.testing.assert_array_equal(f.offsets[:, 1], [0, 0, 0, -10, -10, -10, -10, -10, -20, -20])
    assert f.min_spacing == 10.0
    np.testing.assert_array_equal(PAPER_FORMATION, f.offsets)


@pytest.mark.parametrize("kind", sorted(set(FORMATION_KINDS) - {"paper"}))
@pytest.mark.parametrize("n", [1, 2, 5, 10, 17])
def test_library_formations_have_leader_at_origin_and_spacing(kind, n):
    f = make_formation(kind, n, spacing=8.0)
    assert f.offsets.shape == (n, 2)
    np.testing.assert_array_equal(f.offsets[0], [0.0, 0.0])
    if n > 1:
        assert f.min_spacing >= 8.0 - 1e-9


def test_bad_formations_are_refused():
    with pytest.raises(ValueError, match="unknown formation"):
        make_formation("triangle", 3)
    with pytest.raises(ValueError, match="leader"):
        make_formation(np.array([[1.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="equal slots"):
        make_formation(np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]]))
    with pytest.raises(ValueError, match="10 robots"):
        make_formation("paper", 5)


def test_targets_rotate_with_the_leader():
    off = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 5.0]])
    lp = np.array([[2.0, 3.0], [2.0, 3.0]])
    psi = np.array([0.0, math.pi / 2])
    d = formation_targets(lp, psi, off)
    # heading +x: forward is +x, right is -y
    np.testing.assert_allclose(d[0], [[2, 3], [12, 3], [2, -2]], atol=1e-12)
    # heading +y: forward is +y, right is +x
    np.testing.assert_allclose(d[1], [[2, 3], [2, 13], [7, 3]], atol=1e-12)
    # distances to the leader do not depend on the heading
    for p in np.linspace(-3, 3, 7):
        dd = formation_targets(lp[:1], np.array([p]), off)
        np.testing.assert_allclose(np.linalg.norm(dd[0] - dd[0, 0], axis=1), [0, 10, 5], atol=1e-12)


def _random_case(seed, b=64, n=10):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-50, 50, (b, n, 2))
    slots = formation_targets(rng.uniform(-20, 20, (b, 2)), rng.uniform(-3, 3, b), PAPER_FORMATION[:n])
    return pos, slots


def test_swap_never_increases_and_optimal_le_swap_le_fixed():
    for seed in range(5):
        pos, slots = _random_case(seed)
        fixed = np.tile(np.arange(pos.shape[1]), (pos.shape[0], 1))
        swap = allocate_pairwise_swap(pos, slots, fixed)
        opt = allocate_optimal(pos, slots)
        total = {
            k: target_distances(pos, assigned_targets(slots, a)).sum(-1)
            for k, a in [("fixed", fixed), ("swap", swap), ("optimal", opt)]
        }
        assert np.all(total["swap"] <= total["fixed"] + 1e-9)
        assert np.all(total["optimal"] <= total["swap"] + 1e-9)
        assert np.any(total["swap"] < total["fixed"])
        for a in (swap, opt):  # a permutation with the leader on slot 0
            assert np.all(a[:, 0] == 0)
            np.testing.assert_array_equal(np.sort(a, axis=1), fixed)
        # a second pass from the swap result never makes it worse
        again = allocate_pairwise_swap(pos, slots, swap)
        assert np.all(target_distances(pos, assigned_targets(slots, again)).sum(-1) <= total["swap"] + 1e-9)


def test_swap_fixes_an_obvious_crossing():
    slots = np.array([[[0.0, 0.0], [10.0, 0.0], [-10.0, 0.0]]])
    pos = np.array([[[0.0, 0.0], [-9.0, 0.0], [9.0, 0.0]]])
    asg = allocate("swap", pos, slots, np.array([[0, 1, 2]]))
    np.testing.assert_array_equal(asg, [[0, 2, 1]])
    np.testing.assert_array_equal(allocate("fixed", pos, slots, np.array([[0, 1, 2]])), [[0, 1, 2]])
    with pytest.raises(ValueError, match="kind"):
        allocate("greedy", pos, slots, np.array([[0, 1, 2]]))


def test_measures():
    pos = np.array([[[0.0, 0.0], [3.0, 4.0], [10.0, 0.0]]])
    tgt = np.array([[[0.0, 0.0], [0.0, 0.0], [10.0, 1.0]]])
    assert formation_error(pos, tgt)[0] == pytest.approx(6.0)
    assert min_pairwise_distance(pos)[0] == pytest.approx(5.0)
    c = collision_pairs(pos, body_radius=2.6)
    assert c[0, 0, 1] and c[0, 1, 0] and not c[0, 0, 2] and not c[0, 0, 0]


def test_swap_list_route_equals_vectorised_route():
    # B=64 takes the vectorised route; one environment at a time takes the list route.
    pos, slots = _random_case(7, b=64)
    start = np.tile(np.arange(pos.shape[1]), (pos.shape[0], 1))
    start[:, 1:] = np.random.default_rng(1).permuted(start[:, 1:], axis=1)
    batched = allocate_pairwise_swap(pos, slots, start)
    looped = np.concatenate([allocate_pairwise_swap(pos[b:b + 1], slots[b:b + 1], start[b:b + 1])
                             for b in range(pos.shape[0])])
    np.testing.assert_array_equal(batched, looped)
    assert np.any(batched != start)


def test_neighbour_restricted_swap():
    rng = np.random.default_rng(11)
    pos = rng.uniform(-50, 50, (3, 40, 2))
    slots = rng.uniform(-50, 50, (3, 40, 2))
    start = np.tile(np.arange(40), (3, 1))
    full = allocate_pairwise_swap(pos, slots, start)
    np.testing.assert_array_equal(allocate_pairwise_swap(pos, slots, start, neighbours=39), full)
    near = allocate_pairwise_swap(pos, slots, start, neighbours=6)
    total = {k: target_distances(pos, assigned_targets(slots, a)).sum(-1)
             for k, a in (("fixed", start), ("near", near), ("full", full))}
    assert np.all(total["near"] < total["fixed"])  # it still untangles
    assert np.all(near[:, 0] == 0)
    np.testing.assert_array_equal(np.sort(near, axis=1), start)


@pytest.mark.parametrize("spread", [2.0, 60.0])
def test_pass_for_many_robots_matches_the_plain_sequential_pass(spread):
    rng = np.random.default_rng(3)
    n = 60
    slots = rng.uniform(-50, 50, (2, n, 2))
    pos = slots + rng.normal(0, spread, (2, n, 2))
    start = np.stack([np.concatenate([[0], 1 + rng.permutation(n - 1)]) for _ in range(2)])
    d = pos[:, :, None, :] - slots[:, None, :, :]
    dm = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
    want = start.copy()
    for b in range(2):  # the plain sequential pass, written out
        a = want[b]
        for i in range(1, n):
            for j in range(i + 1, n):
                ai, aj = a[i], a[j]
                if dm[b, i, aj] + dm[b, j, ai] < dm[b, i, ai] + dm[b, j, aj]:
                    a[i], a[j] = aj, ai
    np.testing.assert_array_equal(allocate_pairwise_swap(pos, slots, start), want)
    from tests.reference.numpy_routes import swap_pass_pairs

    pi, pj = np.triu_indices(n, 1)
    keep = pi >= 1
    got = [swap_pass_pairs(pos[b], slots[b], start[b], pi[keep], pj[keep]) for b in range(2)]
    np.testing.assert_array_equal(np.stack(got), want)  # the reference's pair pass of the neighbour pass


def _plain_pass(pos, slots, start):
    """Eq. (4) written out: the sequential pass over follower pairs, float64."""
    d = pos[:, :, None, :] - slots[:, None, :, :]
    dm = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
    want = start.copy()
    n = start.shape[1]
    for b in range(len(want)):
        a = want[b]
        for i in range(1, n):
            for j in range(i + 1, n):
                ai, aj = a[i], a[j]
                if dm[b, i, aj] + dm[b, j, ai] < dm[b, i, ai] + dm[b, j, aj]:
                    a[i], a[j] = aj, ai
    return want


@pytest.mark.parametrize("n", [3, 4, 10, 24, 25, 40])
@pytest.mark.parametrize("b", [1, 7, 40, 130])
def test_every_swap_route_equals_the_plain_pass(n, b):
    # Small batches run the serial kernel, large ones the parallel one (over environments).
    rng = np.random.default_rng(100 * n + b)
    slots = rng.uniform(-50, 50, (b, n, 2))
    spread = rng.choice([0.3, 3.0, 40.0], size=(b, 1, 1))  # few, some and many swaps
    pos = slots + rng.normal(0, 1, (b, n, 2)) * spread
    start = np.stack([np.concatenate([[0], 1 + rng.permutation(n - 1)]) for _ in range(b)])
    start[: b // 3] = np.arange(n)  # some environments already sorted
    got = allocate_pairwise_swap(pos, slots, start)
    np.testing.assert_array_equal(got, _plain_pass(pos, slots, start))
    # a second pass from a settled assignment changes nothing in most environments
    np.testing.assert_array_equal(allocate_pairwise_swap(pos, slots, got), _plain_pass(pos, slots, got))
