"""Named seed sets, and the ``--seeds`` syntax every command line shares.

==============  =====================  ==================================================
name            seeds                  used by
==============  =====================  ==================================================
``quick``       10000 ... 10009        ``undulating-marl evaluate`` (the default; ``make
                                       demo``)
``full``        10000 ... 10099        ``evaluate --full``
``paper``       20000 ... 20099        ``baselines/reproduce_paper.py`` (first 10 by
                                       default)
``heldout``     900000 ... 900099      nothing in the repository is tuned on these: they
                                       are for claims about behaviour on unseen seeds
==============  =====================  ==================================================

Training uses seeds from 0 on, so none of these sets meets a training seed.

``parse_seeds(spec, default)`` reads a comma-separated list whose items are a set name
(``heldout``), the first K of a set (``heldout:20``), an inclusive range
(``888000-888019``) or one seed (``7``, in a list of two or more items). A lone integer
``K`` keeps the meaning it always had on the command line: the first K seeds of the
command's default set; write one explicit seed as the range ``7-7``. Duplicates are
refused, so that no seed counts twice in a mean.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

__all__ = ["SEED_SETS", "QUICK_SEEDS", "EVAL_SEEDS", "PAPER_SEEDS", "HELDOUT_SEEDS", "parse_seeds"]

EVAL_SEEDS = tuple(range(10_000, 10_100))
QUICK_SEEDS = EVAL_SEEDS[:10]
PAPER_SEEDS = tuple(range(20_000, 20_100))
HELDOUT_SEEDS = tuple(range(900_000, 900_100))

SEED_SETS: dict[str, tuple[int, ...]] = {
    "quick": QUICK_SEEDS,
    "full": EVAL_SEEDS,
    "paper": PAPER_SEEDS,
    "heldout": HELDOUT_SEEDS,
}

#: Largest number of seeds one spec may name (a typo like 1-10000000 fails fast).
MAX_SEEDS = 100_000


def _int(text: str, spec: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"--seeds: {text!r} in {spec!r} is not an integer, a range a-b or a set name "
                         f"({', '.join(SEED_SETS)})") from None
    if value < 0:
        raise ValueError(f"--seeds: seeds must be >= 0, got {value} in {spec!r}")
    return value


def parse_seeds(spec: str | int | Sequence[int], default: Sequence[int] = QUICK_SEEDS) -> tuple[int, ...]:
    """The seeds named by ``spec`` (see the module docstring); ``ValueError`` says what
    is wrong with a bad one."""
    if isinstance(spec, int) and not isinstance(spec, bool):
        spec = str(spec)
    if not isinstance(spec, str):
        seeds = tuple(int(s) for s in spec)
        spec = ",".join(map(str, seeds))
    text = spec.strip()
    if not text:
        raise ValueError("--seeds: empty seed list")
    items = [i.strip() for i in text.split(",")]
    if len(items) == 1 and items[0].isdigit():  # a lone K: the first K of the default set
        k = int(items[0])
        if not 1 <= k <= len(default):
            raise ValueError(f"--seeds {k}: a lone number is a count of the default set's seeds, 1 to "
                             f"{len(default)}; name one seed as the range {k}-{k}, or use a list or a set name")
        return tuple(default[:k])
    out: list[int] = []
    for item in items:
        if not item:
            continue
        name, colon, count = item.partition(":")
        if name in SEED_SETS:
            seeds = SEED_SETS[name]
            if colon:
                k = _int(count, spec)
                if not 1 <= k <= len(seeds):
                    raise ValueError(f"--seeds: {item!r} asks for {k} seeds; set {name!r} has {len(seeds)}")
                seeds = seeds[:k]
            out.extend(seeds)
        elif "-" in item[1:]:
            a, _, b = item.partition("-")
            lo, hi = _int(a, spec), _int(b, spec)
            if hi < lo:
                raise ValueError(f"--seeds: range {item!r} ends before it starts")
            if hi - lo + 1 > MAX_SEEDS:
                raise ValueError(f"--seeds: range {item!r} holds more than {MAX_SEEDS} seeds")
            out.extend(range(lo, hi + 1))
        else:
            out.append(_int(item, spec))
        if len(out) > MAX_SEEDS:
            raise ValueError(f"--seeds: {spec!r} names more than {MAX_SEEDS} seeds")
    if not out:
        raise ValueError(f"--seeds: {spec!r} names no seed")
    dup = sorted(s for s, c in Counter(out).items() if c > 1)
    if dup:
        raise ValueError(f"--seeds: seed(s) {dup[:10]} named twice in {spec!r}")
    return tuple(out)
