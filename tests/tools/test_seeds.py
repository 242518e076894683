"""The shared --seeds syntax: sets, counts, ranges, lists, and clear refusals."""

import pytest

from undulating_marl.tools.seeds import (
    EVAL_SEEDS,
    HELDOUT_SEEDS,
    PAPER_SEEDS,
    QUICK_SEEDS,
    SEED_SETS,
    parse_seeds,
)


def test_sets_are_disjoint_and_named():
    sets = [set(EVAL_SEEDS), set(PAPER_SEEDS), set(HELDOUT_SEEDS)]
    assert all(not (a & b) for i, a in enumerate(sets) for b in sets[i + 1:])
    assert set(QUICK_SEEDS) <= set(EVAL_SEEDS) and len(QUICK_SEEDS) == 10
    assert min(min(s) for s in SEED_SETS.values()) >= 10_000  # training uses 0, 1, ...


@pytest.mark.parametrize("spec, want", [
    ("888000-888019", tuple(range(888000, 888020))),
    ("3", QUICK_SEEDS[:3]),                      # a lone K: the first K of the default set
    ("7-7", (7,)),
    ("1,5,9", (1, 5, 9)),
    ("heldout:3", HELDOUT_SEEDS[:3]),
    ("quick", QUICK_SEEDS),
    ("paper:2, 5-6", (*PAPER_SEEDS[:2], 5, 6)),
])
def test_specs(spec, want):
    assert parse_seeds(spec) == want


def test_a_lone_count_takes_the_commands_default_set():
    assert parse_seeds(12, EVAL_SEEDS) == EVAL_SEEDS[:12]
    assert parse_seeds("2", PAPER_SEEDS) == PAPER_SEEDS[:2]
    assert parse_seeds([4, 2]) == (4, 2)


@pytest.mark.parametrize("spec, message", [
    ("", "empty"),
    ("abc", "not an integer"),
    ("5-2", "ends before"),
    ("1,1", "named twice"),
    ("quick,10000", "named twice"),
    ("heldout:0", "asks for 0"),
    ("heldout:101", "has 100"),
    ("0-10000000", "more than"),
    ("200", "count of the default set"),
    ("-3,4", "must be >= 0"),
])
def test_bad_specs_say_what_is_wrong(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_seeds(spec)
