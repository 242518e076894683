"""Terrain: smooth height fields h(x, y) with their gradients, batched over any shape.

Every terrain answers, for arrays of horizontal points ``x`` and ``y`` of any (equal)
shape, the height ``h``, the gradient ``(h_x, h_y)`` and the unit normal
``n = normalize(-h_x, -h_y, 1)``. All kinds are frozen dataclasses that validate their
parameters and pickle. Results keep the floating dtype of the query (float32 in,
float32 out), so a float32 simulation never silently upcasts.

Kinds, one file each in this package, by the name ``terrain=`` takes
----------------------------------------------------------------------
==============  ========================  =====================================================
``flat``        ``FlatTerrain``           constant height
``slope``       ``SlopeTerrain``          a plane, h = h0 + s_x x + s_y y
``hills``       ``GaussianHillsTerrain``  sum of Gaussian hills (closed-form gradient)
``sinusoid``    ``SinusoidalTerrain``     h = A sin(2 pi x / l_x + p_x) cos(2 pi y / l_y + p_y)
``heightmap``   ``HeightmapTerrain``      any 2-D grid (e.g. a DEM), Catmull-Rom bicubic
                                          interpolation whose gradient is continuous and is
                                          the exact derivative
``procedural``  ``ProceduralTerrain``     a seeded random field (spectral synthesis) on a heightmap
``terraces``    ``TerracesTerrain``       flat benches joined by smooth risers (closed-form gradient)
==============  ========================  =====================================================

Beside them: ``base.py`` (:class:`Bounds`, the :class:`Terrain` base class, the float64
:class:`ShiftedTerrain` wrapper, :func:`local_frame` and the registry),
``interpolation.py`` (the bicubic interpolation that heightmaps and banks of fields
share) and ``io.py`` (``.npy`` / ``.npz`` / GeoTIFF files).

A new kind is one file: subclass :class:`Terrain` as a frozen dataclass that validates
its fields, implement ``bounds`` and ``evaluate`` (and ``shifted`` for an exact move,
else the float64 wrapper is used), and register it with ``@terrain_kind("name")``: it
is then in :data:`~undulating_marl.core.terrain.base.TERRAIN_KINDS`, and ``terrain="name"`` with ``terrain_params`` its
fields builds it. A kind of the package is a module here (this package imports every
module beside it) whose class is re-exported below; a kind of your own is registered
the same way from your own module (``--import`` names it on the command lines, see
:mod:`undulating_marl.tools.plugins`).

Bounds: every terrain has a rectangle ``bounds``; what a robot does at its border is
decided by the simulation config (``SimConfig.boundary``), not by the terrain. Analytic
kinds can be evaluated anywhere; a heightmap clamps queries outside its rectangle to
the nearest border point.

Units are metres; gradients are dimensionless (metres per metre).
"""

from __future__ import annotations

import importlib
import os
import pkgutil
from collections.abc import Mapping
from typing import Any

import numpy as np

from undulating_marl.core._validation import from_mapping
from undulating_marl.core.terrain.base import (
    DEFAULT_BOUNDS,
    TERRAIN_KINDS,
    Bounds,
    ShiftedTerrain,
    Terrain,
    local_frame,
    terrain_kind,
)
from undulating_marl.core.terrain.base import _prepare as _prepare  # private: importable as from terrain.py
from undulating_marl.core.terrain.flat import FlatTerrain
from undulating_marl.core.terrain.heightmap import HeightmapTerrain
from undulating_marl.core.terrain.heightmap import _surface_slopes as _surface_slopes  # private, likewise
from undulating_marl.core.terrain.hills import GaussianHillsTerrain
from undulating_marl.core.terrain.interpolation import _pad_linear as _pad_linear  # private, likewise
from undulating_marl.core.terrain.interpolation import bicubic
from undulating_marl.core.terrain.io import MAX_GEOTIFF_CELLS
from undulating_marl.core.terrain.procedural import DEFAULT_STEEPNESS_DEG, ProceduralTerrain
from undulating_marl.core.terrain.sinusoid import SinusoidalTerrain
from undulating_marl.core.terrain.slope import SlopeTerrain
from undulating_marl.core.terrain.terraces import MIN_TERRACE_RISER, TerracesTerrain

__all__ = [
    "Bounds",
    "DEFAULT_BOUNDS",
    "Terrain",
    "FlatTerrain",
    "SlopeTerrain",
    "GaussianHillsTerrain",
    "SinusoidalTerrain",
    "HeightmapTerrain",
    "ProceduralTerrain",
    "TerracesTerrain",
    "ShiftedTerrain",
    "local_frame",
    "bicubic",
    "TERRAIN_KINDS",
    "terrain_kind",
    "make_terrain",
    "MAX_GEOTIFF_CELLS",
    "DEFAULT_STEEPNESS_DEG",
    "MIN_TERRACE_RISER",
]

for _module in pkgutil.iter_modules(__path__):  # a kind added as a file here registers itself
    importlib.import_module(f"{__name__}.{_module.name}")


def make_terrain(spec: Any = "procedural", params: Mapping[str, Any] | None = None) -> Terrain:
    """Build a terrain from a kind name and parameters, an array, a file or an object.

    ``spec`` may be a :class:`Terrain` (returned as is), one of :data:`~undulating_marl.core.terrain.base.TERRAIN_KINDS`
    (``params`` are its fields; unknown names raise ``ValueError``), a 2-D array
    (a heightmap with ``params`` ``cell_size``/``origin``), a path to a
    ``.npy``/``.npz`` heightmap file, or a path to a GeoTIFF DEM (``.tif``/``.tiff``,
    ``params`` those of :meth:`HeightmapTerrain.from_geotiff`; extra ``geo``).
    """
    params = dict(params or {})
    if isinstance(spec, Terrain):
        if params:
            raise ValueError(f"terrain params {sorted(params)} given with a terrain object")
        return spec
    for suffixes, load, accepted in (((".npy", ".npz"), HeightmapTerrain.from_file, ("cell_size", "origin")),
                                     ((".tif", ".tiff"), HeightmapTerrain.from_geotiff,
                                      ("band", "scale", "vertical_scale"))):
        if isinstance(spec, (str, os.PathLike)) and os.fspath(spec).lower().endswith(suffixes):
            unknown = sorted(set(params) - set(accepted))
            if unknown:
                raise ValueError(f"terrain params {unknown} do not apply to a {suffixes[0]} file (it takes "
                                 f"{list(accepted)}); a file's terrain is one field, not a split with difficulties")
            return load(spec, **params)  # type: ignore[operator]
    if isinstance(spec, str):
        if spec not in TERRAIN_KINDS:
            raise ValueError(f"unknown terrain kind {spec!r}; known: {sorted(TERRAIN_KINDS)}")
        return from_mapping(TERRAIN_KINDS[spec], params)
    if isinstance(spec, np.ndarray) or isinstance(spec, (list, tuple)):
        return from_mapping(HeightmapTerrain, params, heights=spec)
    raise ValueError(f"cannot build a terrain from {type(spec).__name__}: {spec!r}")
