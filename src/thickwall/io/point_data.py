"""Named point-data arrays of VTK surfaces: ``.vtp`` PointData and legacy POLYDATA POINT_DATA.

meshio reads neither (legacy POLYDATA and VTK XML PolyData are outside its formats), so
these walk the files with the same decoders as :mod:`.surfaces` (:mod:`.vtk_formats`): the points of the file
and one array, by name (a thickness map's ``thickness``).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .points import check_file
from .vtk_formats import CELL_KEYS, VTK_TYPES, Cursor, legacy_vtk_cursor, vtk_cells, vtp_document

__all__ = ["read_vtp_point_array", "read_vtk_point_array"]


def read_vtp_point_array(path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The points of every Piece of a ``.vtp`` file and their PointData array ``name``.

    Returns
    -------
    points : (n, 3) float array
    values : (n, k) float array
    """
    path = check_file(path)
    points, values = [], []
    try:
        root, decoder = vtp_document(path)
        for piece in root.iter("Piece"):
            xyz = decoder.read_data(piece.find("Points/DataArray")).reshape(-1, 3)
            arrays = [a for a in piece.findall("PointData/DataArray") if a.get("Name") == name]
            if not arrays:
                found = ", ".join(a.get("Name", "?") for a in piece.findall("PointData/DataArray")) or "none"
                raise InputError(f"{path}: no point data array {name!r} (found: {found})")
            data = decoder.read_data(arrays[0]).astype(np.float64)
            points.append(xyz.astype(np.float64))
            values.append(data.reshape(len(xyz), -1))
    except InputError:
        raise
    except Exception as err:  # ParseError, ReadError, KeyError, ValueError, binascii.Error...
        raise InputError(f"{path}: could not be read as a .vtp file ({type(err).__name__}: {err})") from err
    if not points:
        raise InputError(f"{path}: the VTP file has no Piece with Points")
    return np.concatenate(points), np.concatenate(values)


def _named_point_array(cur: Cursor, n: int, name: str):
    """Walk a POINT_DATA section for the array ``name``: (n, k) float array, or None."""
    while (words := cur.line()) is not None:
        key = words[0].upper()
        if key == b"CELL_DATA":
            return None
        if key == b"SCALARS":
            components = int(words[3]) if len(words) > 3 else 1
            save = cur.pos
            table = cur.line()
            if not table or table[0].upper() != b"LOOKUP_TABLE":
                cur.pos = save
            values = cur.values(n * components, VTK_TYPES[words[2].decode().lower()])
            found = words[1].decode(errors="replace")
        elif key == b"FIELD":
            for _ in range(int(words[2])):
                head = cur.line()
                components, tuples = int(head[1]), int(head[2])
                values = cur.values(components * tuples, VTK_TYPES[head[3].decode().lower()])
                if head[0].decode(errors="replace") == name:
                    return values.astype(np.float64).reshape(tuples, components)
            continue
        elif key in (b"VECTORS", b"NORMALS"):
            components, found = 3, words[1].decode(errors="replace")
            values = cur.values(3 * n, VTK_TYPES[words[2].decode().lower()])
        elif key == b"TEXTURE_COORDINATES":
            components, found = int(words[2]), words[1].decode(errors="replace")
            values = cur.values(components * n, VTK_TYPES[words[3].decode().lower()])
        elif key in (b"METADATA", b"INFORMATION", b"NAME", b"DATA"):
            continue
        else:
            raise InputError(f"{cur.path}: unexpected keyword {words[0][:30].decode(errors='replace')!r} in POINT_DATA")
        if found == name:
            return values.astype(np.float64).reshape(n, components)
    return None


def read_vtk_point_array(path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The POINTS of a legacy VTK POLYDATA file and their POINT_DATA array ``name`` (SCALARS,
    VECTORS, NORMALS, TEXTURE_COORDINATES or a FIELD array).

    Returns
    -------
    points : (n, 3) float array
    values : (n, k) float array
    """
    path = check_file(path)
    cur, dataset = legacy_vtk_cursor(path)
    if dataset != "POLYDATA":
        raise InputError(f"{path}: expected DATASET POLYDATA, got {dataset}")
    points = values = None
    try:
        while (words := cur.line()) is not None:
            key = words[0].upper()
            if key == b"POINTS":
                points = cur.values(3 * int(words[1]), VTK_TYPES[words[2].decode().lower()])
                points = points.astype(np.float64).reshape(-1, 3)
            elif key in CELL_KEYS:
                vtk_cells(cur, words)
            elif key == b"POINT_DATA":
                if points is None or int(words[1]) != len(points):
                    raise InputError(f"{path}: POINT_DATA does not match the POINTS")
                values = _named_point_array(cur, len(points), name)
                break
            elif key in (b"CELL_DATA", b"FIELD", b"METADATA", b"INFORMATION", b"NAME", b"DATA"):
                continue
            else:
                raise InputError(f"{path}: unexpected keyword {words[0][:30].decode(errors='replace')!r}")
    except (IndexError, KeyError, ValueError) as err:
        raise InputError(f"{path}: malformed legacy VTK section ({err})") from err
    if values is None:
        raise InputError(f"{path}: no point data array {name!r}")
    return points, values
