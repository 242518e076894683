"""Named terrain splits, disjoint by construction and frozen by version.

Each split is a :class:`~undulating_marl.core.terrain_bank.TerrainBank` on the default
field's square (200 m a side, 129 x 129 samples for the procedural ones):

==========  ==============================================================================
``train``   procedural fields (:class:`~undulating_marl.core.terrain.ProceduralTerrain`)
            of seeds drawn from [0, 1,000,000), ``size`` of them (default 128), their
            difficulties spread evenly over [0, 1]. Different ``seed`` values give
            different draws; any number of fields can be drawn.
``test``    200 frozen procedural fields, seeds 1,000,000 - 1,000,199, field i of
            difficulty i / 199. Never drawn for ``train``; evaluate on them only.
``real``    crops of a real DEM: the Jacksboro fault, Tennessee, 3 arc-second USGS
            elevation that matplotlib ships (``jacksboro_fault_dem.npz``, 344 x 403
            samples, 74.5 m by 92.8 m a cell, 236-1076 m high; checked by sha256),
            56 crops of 48 x 48 samples that do not overlap, every axis shrunk alike
            to fit the 200 m square (x, y and z by 1/21.8, so slopes stay the DEM's
            own: 21-33 degrees at the 99th percentile of a crop), then
            flattened to stay drivable: every crop is steeper than
            :data:`REAL_MAX_SLOPE` = 15 degrees at its 99th percentile, so each has
            its heights scaled down to that (the factor, 0.4-0.7, is in the field's
            name). Difficulty: 15 / 26.6 = 0.56 for all. Needs matplotlib
            (``pip install "undulating_marl[render]"``).
==========  ==============================================================================

**Difficulty** (:func:`difficulty_params`) maps a number d in [0, 1] to the procedural
field: 99th-percentile slope 3 + 21 d degrees (the default robot tips at 26.6), main
hill size 60 - 35 d metres, roughness 0.1 + 0.5 d. d = 0.33 is about the default
procedural field (10 degrees). The env's curriculum knob (``World.set_difficulty``)
draws each reset's field among those of difficulty at most the knob.

:data:`SPLITS_VERSION` names this definition; a change to any split's fields is a new
version (and a new env version). ``tests/core/test_splits.py`` pins checksums of the
fields so that no change goes unnoticed.
"""

from __future__ import annotations

import functools
import hashlib
from typing import Any

import numpy as np

from undulating_marl.core._validation import check_int, check_range
from undulating_marl.core.terrain import DEFAULT_BOUNDS, ProceduralTerrain
from undulating_marl.core.terrain_bank import TerrainBank

__all__ = ["SPLITS", "SPLITS_VERSION", "TRAIN_SEEDS", "TEST_SEEDS", "difficulty_params", "split_bank",
           "crops_of", "fingerprint"]

#: The splits' version: a change to any field of a split bumps it.
SPLITS_VERSION = 1
SPLITS = ("train", "test", "real")
#: Procedural seeds of each split: [start, stop). Disjoint.
TRAIN_SEEDS = (0, 1_000_000)
TEST_SEEDS = (1_000_000, 1_000_200)
#: Slope (99th percentile, degrees) above which a real crop is flattened.
REAL_MAX_SLOPE = 15.0
_TIP_DEG = 26.6
_REAL_CROP = 48
#: sha256 of the DEM's int16 elevation bytes: the 'real' split refuses another file.
_JACKSBORO_SHA256 = "0c7e9f894eb7c8d444ca4475e64249e060d96c90ab63fdf439a0381c590ed502"


def difficulty_params(d: float) -> dict[str, float]:
    """The procedural field's parameters at difficulty ``d`` in [0, 1]."""
    d = check_range("difficulty_params", "d", d, 0.0, 1.0)
    return {"steepness": 3.0 + 21.0 * d, "feature_size": 60.0 - 35.0 * d, "roughness": 0.1 + 0.5 * d}


def _procedural(seed: int, d: float) -> Any:
    return ProceduralTerrain(seed=int(seed), bounds=DEFAULT_BOUNDS, **difficulty_params(d)).heightmap


def _bank_of(seeds: list[int], diffs: np.ndarray, notes: str, prefix: str) -> TerrainBank:
    fields = [_procedural(s, float(d)) for s, d in zip(seeds, diffs, strict=True)]
    heights = np.stack([f.heights for f in fields])  # one grid: every field's cells and origin are the first's
    return TerrainBank(heights=heights, cell_size=fields[0].cell_size, origin=fields[0].origin,
                       names=[f"{prefix}_seed{s}_d{d:.2f}" for s, d in zip(seeds, diffs, strict=True)],
                       difficulty=diffs, notes=notes)


@functools.lru_cache(maxsize=16)
def _train(size: int, seed: int) -> TerrainBank:
    rng = np.random.default_rng([SPLITS_VERSION, seed])
    seeds = sorted(rng.choice(TRAIN_SEEDS[1] - TRAIN_SEEDS[0], size=size, replace=False) + TRAIN_SEEDS[0])
    diffs = np.linspace(0.0, 1.0, size) if size > 1 else np.zeros(1)
    return _bank_of([int(s) for s in seeds], diffs,
                    f"train split v{SPLITS_VERSION}: {size} procedural fields, draw {seed}", "train")


@functools.lru_cache(maxsize=4)
def _test(size: int) -> TerrainBank:
    count = TEST_SEEDS[1] - TEST_SEEDS[0]
    idx = np.arange(count)[:size] if size < count else np.arange(count)
    return _bank_of([TEST_SEEDS[0] + int(i) for i in idx], idx / (count - 1),
                    f"test split v{SPLITS_VERSION}: procedural seeds {TEST_SEEDS[0]}-{TEST_SEEDS[1] - 1}", "test")


def _dem() -> np.ndarray:
    try:
        from matplotlib import cbook
    except ImportError as exc:
        raise ImportError("the 'real' terrain split reads the DEM that matplotlib ships: "
                          "pip install 'undulating_marl[render]' (or matplotlib)") from exc
    with cbook.get_sample_data("jacksboro_fault_dem.npz") as data:
        raw = np.ascontiguousarray(data["elevation"])
        dx, dy = float(data["dx"]), float(data["dy"])
        lat = 0.5 * (float(data["ymin"]) + float(data["ymax"]))
    if hashlib.sha256(raw.astype(np.int16).tobytes()).hexdigest() != _JACKSBORO_SHA256:
        raise ValueError("matplotlib's jacksboro_fault_dem.npz is not the file the 'real' split was built on "
                         f"(split version {SPLITS_VERSION}): its fields would differ")
    # rows of the file run north to south; ours run along +y (north)
    return raw[::-1].astype(np.float64), dx, dy, lat


def _cells(cell_size: Any) -> tuple[float, float]:
    """``cell_size`` as (x, y) metres: one positive number or two (not bools, strings or
    anything else), ``ValueError`` naming it otherwise."""
    from undulating_marl.core._validation import check_positive

    values = (cell_size, cell_size) if np.ndim(cell_size) == 0 else tuple(np.asarray(cell_size, dtype=object).ravel())
    if np.ndim(cell_size) > 1 or len(values) != 2 or any(isinstance(v, (bool, np.bool_, str, bytes)) for v in values):
        raise ValueError(f"crops_of: cell_size must be a positive number of metres or two of them (x, y), got "
                         f"{cell_size!r}")
    return (check_positive("crops_of", "cell_size", values[0]), check_positive("crops_of", "cell_size", values[1]))


def crops_of(dem: Any, cell_size: Any = None, *, crop: int = _REAL_CROP, side: float | None = None,
             max_slope: float = REAL_MAX_SLOPE, name: str = "crop", notes: str | None = None) -> TerrainBank:
    """Cut a DEM of your own into a bank of crops, by the rules of the ``real`` split.

    ``dem``: a :class:`~undulating_marl.core.terrain.HeightmapTerrain` (its cells and
    heights as loaded, e.g. ``HeightmapTerrain.from_geotiff(path)``); the path of a
    GeoTIFF (``.tif``/``.tiff``, read unscaled with its own cells), a ``.npz`` (its
    ``cell_size``, or ``cell_size`` here) or a ``.npy`` (``cell_size`` required: the file
    holds none); or a 2-D array of heights in metres whose rows run south to north
    (``HeightmapTerrain``'s convention: a GeoTIFF's rows run north to south, so flip them)
    with ``cell_size`` (metres, one number or (x, y)).

    The crops are ``crop`` x ``crop`` samples that do not overlap, in rows from the south-
    west corner (names ``<name>_r<row>c<col>_flat<factor>``). Each has its mean height
    removed and every axis (x, y and z) scaled alike so that its longer side spans
    ``side`` metres (default: the default field's 200 m square): slopes stay the DEM's
    own. A crop steeper than ``max_slope`` degrees at its 99th percentile then has its
    heights scaled down to that (the factor is in its name). Its difficulty is that
    slope over the default robot's tipping angle (26.6 degrees), capped at 1. The bank
    is centred on (0, 0); pass it as ``terrain=`` to any env, or over a task with
    ``task_settings(name, "real", terrain=bank)``. ``split_bank("real")`` is this
    function on the Jacksboro DEM."""
    from undulating_marl.core._validation import check_positive
    from undulating_marl.core.terrain.heightmap import HeightmapTerrain, _surface_slopes

    if isinstance(dem, str) or hasattr(dem, "__fspath__"):
        import os

        path = os.fspath(dem)
        if path.lower().endswith((".tif", ".tiff")):
            if cell_size is not None:
                raise ValueError("crops_of: a GeoTIFF carries its own cell size; give cell_size only with an array, "
                                 "a .npy or a .npz")
            dem = HeightmapTerrain.from_geotiff(path)
        else:
            if path.endswith(".npy") and cell_size is None:
                raise ValueError(f"crops_of: {path!r} is a .npy, which holds no cell size: give cell_size (metres "
                                 "per sample)")
            dem = HeightmapTerrain.from_file(path, cell_size=None if cell_size is None else _cells(cell_size))
            cell_size = None
    if isinstance(dem, HeightmapTerrain):
        if cell_size is not None:
            raise ValueError("crops_of: a HeightmapTerrain carries its own cell size; give cell_size only with "
                             "an array")
        z, (cx, cy) = np.asarray(dem.heights, dtype=np.float64), dem.cell_size
    else:
        if cell_size is None:
            raise ValueError("crops_of: an array of heights needs cell_size (metres per sample, one number or "
                             "(x, y))")
        try:
            z = np.asarray(dem, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"crops_of: the heights must be a 2-D array of numbers: {exc}") from None
        if z.ndim != 2:
            raise ValueError(f"crops_of: the heights must be a 2-D array, got shape {z.shape}")
        cx, cy = _cells(cell_size)
    if not np.isfinite(z).all():
        raise ValueError("crops_of: the heights hold NaN or infinite values (nodata holes): fill them first")
    n = check_int("crops_of", "crop", crop, minimum=3)
    if z.shape[0] < n or z.shape[1] < n:
        raise ValueError(f"crops_of: the DEM is {z.shape[0]} x {z.shape[1]} samples, smaller than one crop of "
                         f"{n} x {n}")
    side = DEFAULT_BOUNDS.xmax - DEFAULT_BOUNDS.xmin if side is None else check_positive("crops_of", "side", side)
    max_slope = check_range("crops_of", "max_slope", max_slope, 0.0, 80.0)
    if max_slope <= 0.0:
        raise ValueError(f"crops_of.max_slope must be in (0, 80] degrees, got {max_slope}")
    scale = side / ((n - 1) * max(cx, cy))  # every axis alike: the longer side fits the square
    cell = (cx * scale, cy * scale)
    fields, names, diffs = [], [], []
    for j in range(0, z.shape[0] - n + 1, n):
        for i in range(0, z.shape[1] - n + 1, n):
            part = (z[j:j + n, i:i + n] - z[j:j + n, i:i + n].mean()) * scale
            hm = HeightmapTerrain(heights=part, cell_size=cell)
            p99 = float(np.degrees(np.arctan(np.percentile(_surface_slopes(hm), 99.0))))
            flat = 1.0
            if p99 > max_slope:
                flat = float(np.tan(np.radians(max_slope)) / np.tan(np.radians(p99)))
                part = part * flat
                p99 = max_slope
            fields.append(part)
            names.append(f"{name}_r{j // n}c{i // n}_flat{flat:.2f}")  # rows from the south
            diffs.append(min(p99 / _TIP_DEG, 1.0))
    origin = (-0.5 * (n - 1) * cell[0], -0.5 * (n - 1) * cell[1])
    if notes is None:
        notes = (f"{len(fields)} crops of {n} x {n} samples, every axis scaled by 1/{1 / scale:.1f}, flattened to "
                 f"a 99th-percentile slope of {max_slope:g} degrees where steeper")
    return TerrainBank(heights=np.stack(fields), cell_size=cell, origin=origin, names=names,
                       difficulty=np.array(diffs), notes=notes)


@functools.lru_cache(maxsize=1)
def _real() -> TerrainBank:
    z, dx_deg, dy_deg, lat = _dem()
    # cell size in metres (a degree of latitude is 111.32 km; of longitude, times cos(lat))
    cx = dx_deg * 111_320.0 * np.cos(np.radians(lat))
    cy = dy_deg * 111_320.0
    scale = (DEFAULT_BOUNDS.xmax - DEFAULT_BOUNDS.xmin) / ((_REAL_CROP - 1) * max(cx, cy))
    return crops_of(z, (cx, cy), crop=_REAL_CROP, max_slope=REAL_MAX_SLOPE, name="real",
                    notes=(f"real split v{SPLITS_VERSION}: 56 crops of {_REAL_CROP} x {_REAL_CROP} samples of the "
                           f"Jacksboro fault DEM (matplotlib), every axis scaled by 1/{1 / scale:.1f}, "
                           f"flattened to a 99th-percentile slope of {REAL_MAX_SLOPE:g} degrees where steeper"))


def split_bank(name: str, size: int | None = None, seed: int = 0) -> TerrainBank:
    """The bank of split ``name`` (see the module docstring). ``size``: fields of
    ``train`` (default 128) or the first ``size`` of ``test``; ``seed``: the ``train``
    draw."""
    if name not in SPLITS:
        raise ValueError(f"unknown terrain split {name!r}; known: {list(SPLITS)}")
    if name == "train":
        return _train(check_int("split_bank", "size", 128 if size is None else size, minimum=1, maximum=4096),
                      check_int("split_bank", "seed", seed, minimum=0))
    if seed:
        raise ValueError(f"the {name!r} split is frozen: it takes no seed")
    if name == "test":
        count = TEST_SEEDS[1] - TEST_SEEDS[0]
        return _test(check_int("split_bank", "size", count if size is None else size, minimum=1, maximum=count))
    if size is not None:
        raise ValueError("the 'real' split is frozen: it takes no size")
    return _real()


def fingerprint(bank: TerrainBank) -> str:
    """sha256 of a bank's heights rounded to millimetres (stable across platforms)."""
    return hashlib.sha256(np.round(bank.heights * 1000.0).astype(np.int64).tobytes()).hexdigest()
