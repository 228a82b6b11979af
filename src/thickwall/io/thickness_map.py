"""Thickness maps: one wall thickness per point, for ``--thickness-map FILE``.

* ``.csv .xyz .txt``: rows of ``x y z t`` (whitespace, comma or semicolon separated;
  blank lines and ``#`` comments skipped; a non-numeric first line is a header);
* ``.ply``: vertices with a ``thickness`` property (faces, if any, are ignored);
* ``.vtp`` (VTK XML PolyData), ``.vtu`` and legacy ``.vtk`` (POLYDATA or unstructured
  grid): the points and their point data array ``thickness``.

Coordinates are in the organ's frame and units (mm), thickness in mm. Every failure
raises :class:`~thickwall.errors.InputError` with one sentence naming the file.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .points import check_file, read_ply, read_text_rows
from .point_data import read_vtk_point_array, read_vtp_point_array
from .vtk_formats import legacy_vtk_cursor

__all__ = ["ThicknessMap", "read_thickness_map", "MAP_SUFFIXES", "FIELD"]

log = logging.getLogger(__name__)

MAP_SUFFIXES = (".csv", ".xyz", ".txt", ".ply", ".vtp", ".vtu", ".vtk")
#: Name of the point-data array holding the thickness in surface files.
FIELD = "thickness"


@dataclass(frozen=True)
class ThicknessMap:
    """Wall thickness sampled at points.

    Attributes
    ----------
    points : (k, 3) float array
        Where the thickness is known (mm).
    thickness : (k,) float array
        Positive wall thickness there (mm).
    source : str
        The file it came from, for messages.
    """

    points: np.ndarray
    thickness: np.ndarray
    source: str = ""

    def __post_init__(self):
        points = np.array(self.points, dtype=np.float64)
        thickness = np.array(self.thickness, dtype=np.float64).ravel()
        where = self.source or "thickness map"
        if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
            raise InputError(f"{where}: expected (k, 3) points, got shape {points.shape}")
        if len(thickness) != len(points):
            raise InputError(f"{where}: {len(thickness)} thickness values for {len(points)} points")
        finite = np.all(np.isfinite(points), axis=1) & np.isfinite(thickness)
        if not finite.all():
            raise InputError(f"{where}: point {int(np.flatnonzero(~finite)[0])} has a NaN or infinite value")
        if np.any(thickness <= 0):
            bad = int(np.flatnonzero(thickness <= 0)[0])
            raise InputError(f"{where}: the thickness must be positive, point {bad} has {thickness[bad]:g}")
        points.setflags(write=False)
        thickness.setflags(write=False)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "thickness", thickness)


def _read_meshio(path: Path) -> np.ndarray:
    import meshio

    try:
        mesh = meshio.read(path)
    except Exception as err:  # meshio raises ReadError, ValueError, KeyError...
        raise InputError(f"{path}: could not be read as a thickness map ({err})") from err
    if FIELD not in mesh.point_data:
        found = ", ".join(mesh.point_data) or "none"
        raise InputError(f"{path}: no point data array {FIELD!r} (found: {found})")
    return _columns(path, mesh.points[:, :3], mesh.point_data[FIELD])


def _columns(path: Path, points, values) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 and not (values.ndim == 2 and values.shape[1] == 1):
        raise InputError(f"{path}: point data {FIELD!r} must be one number per point, got shape {values.shape}")
    return np.column_stack([np.asarray(points, dtype=np.float64), values.ravel()])


def _read_ply(path: Path) -> np.ndarray:
    vertex, _ = read_ply(path)
    if FIELD not in vertex:
        found = ", ".join(k for k in vertex if k not in "xyz") or "none"
        raise InputError(f"{path}: the PLY vertices have no {FIELD!r} property (found: {found})")
    return np.column_stack([vertex["x"], vertex["y"], vertex["z"], vertex[FIELD]])


def read_thickness_map(path) -> ThicknessMap:
    """Read a thickness map, choosing the reader by extension (see ``MAP_SUFFIXES``).

    Returns
    -------
    ThicknessMap

    Raises
    ------
    InputError
        Missing, empty or malformed file, unknown extension, no ``thickness`` data,
        or a thickness that is not a positive number.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MAP_SUFFIXES:
        raise InputError(f"{path}: unknown thickness-map type {suffix or '(no extension)'!r}, "
                         f"expected one of {', '.join(MAP_SUFFIXES)}")
    path = check_file(path)
    if suffix in (".csv", ".xyz", ".txt"):
        data = read_text_rows(path, (4,), "x y z thickness", "4 (x y z thickness)")
    elif suffix == ".ply":
        data = _read_ply(path)
    elif suffix == ".vtp":
        data = _columns(path, *read_vtp_point_array(path, FIELD))
    elif suffix == ".vtk" and legacy_vtk_cursor(path)[1] == "POLYDATA":
        data = _columns(path, *read_vtk_point_array(path, FIELD))
    else:
        data = _read_meshio(path)
    result = ThicknessMap(data[:, :3], data[:, 3], str(path))
    log.info("read a thickness map of %d points (%.3g to %.3g mm) from %s", len(data), result.thickness.min(),
             result.thickness.max(), path)
    return result
