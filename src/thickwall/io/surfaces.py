"""Triangle-surface readers: STL, PLY (with faces), OBJ, OFF, VTP, VTU and legacy VTK.

Every reader returns a :class:`thickwall.mesh.TriangleSurface` whose polygons
are fan-triangulated, duplicate STL vertices merged, degenerate triangles and
unreferenced vertices dropped. Bad files raise
:class:`thickwall.errors.InputError` with one sentence naming the file.

meshio reads STL and VTU. VTP (which meshio does not read) is parsed with
xml.etree, its DataArrays decoded by meshio's VTU decoder (ascii, base64,
appended raw, zlib/lzma). OBJ and OFF have small parsers of their own here
(meshio's do not take mixed polygons and negative OBJ indices), and so has
legacy VTK ``POLYDATA`` (ASCII and BINARY; ``POLYGONS`` and ``TRIANGLE_STRIPS``
in the classic layout and in the VTK 5.1 ``OFFSETS``/``CONNECTIVITY`` layout),
which meshio cannot read. A legacy ``.vtk`` ``UNSTRUCTURED_GRID`` goes to meshio.
The VTK files are walked by :mod:`.vtk_formats` (shared with :mod:`.point_data`);
here is what their cells make of a surface.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..mesh import Cloud, TriangleSurface
from .points import check_file, ply_cloud, read_ply
from .vtk_formats import CELL_KEYS, VTK_TYPES, legacy_vtk_cursor, vtk_cells, vtp_document

__all__ = ["SURFACE_SUFFIXES", "read_surface", "read_vtk_polydata", "read_obj", "read_off",
           "read_meshio_surface", "read_vtp", "read_ply_surface", "read_ply_any", "triangulate", "clean_surface",
           "legacy_vtk_cursor"]

log = logging.getLogger(__name__)

SURFACE_SUFFIXES = (".stl", ".ply", ".obj", ".off", ".vtp", ".vtu", ".vtk")


def triangulate(polygons) -> np.ndarray:
    """Fan-triangulate polygons ``(v0, v1, ..., vk-1) -> (v0, vi, vi+1)``.

    Parameters
    ----------
    polygons : (m, k) int array, or sequence of int sequences (mixed sizes)

    Returns
    -------
    (t, 3) int64 array
        Same orientation as the polygons; polygons with fewer than 3 vertices are dropped.
    """
    if isinstance(polygons, np.ndarray) and polygons.ndim == 2:
        groups = [polygons]
    else:
        by_size = {}
        for poly in polygons:
            by_size.setdefault(len(poly), []).append(poly)
        groups = [np.asarray(g, dtype=np.int64) for k, g in by_size.items() if k >= 3]
    out = [np.empty((0, 3), np.int64)]
    for g in groups:
        g = np.asarray(g, dtype=np.int64)
        for i in range(1, g.shape[1] - 1):
            out.append(g[:, [0, i, i + 1]])
    return np.concatenate(out)


def _strips(strips) -> np.ndarray:
    """Triangles of triangle strips, alternate ones flipped to keep one orientation."""
    out = [np.empty((0, 3), np.int64)]
    for s in strips:
        s = np.asarray(s, dtype=np.int64)
        if len(s) < 3:
            continue
        tri = np.column_stack([s[:-2], s[1:-1], s[2:]])
        tri[1::2, :2] = tri[1::2, 1::-1]
        out.append(tri)
    return np.concatenate(out)


def clean_surface(path, points, triangles, merge: bool = False) -> TriangleSurface:
    """Check and tidy a triangle soup into a :class:`TriangleSurface`.

    Parameters
    ----------
    path : str or Path
        For the messages.
    points : (n, 3) float array
    triangles : (m, 3) int array
    merge : bool
        Merge vertices with identical coordinates (STL stores each triangle alone).
    """
    points = np.asarray(points, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) == 0:
        raise InputError(f"{path}: expected a surface with triangles or polygons, found none")
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{path}: expected 3D vertex coordinates, got an array of shape {points.shape}")
    if triangles.min() < 0 or triangles.max() >= len(points):
        raise InputError(f"{path}: faces refer to vertices outside 0..{len(points) - 1}")
    if not np.all(np.isfinite(points[np.unique(triangles)])):
        raise InputError(f"{path}: some vertices have NaN or infinite coordinates")
    if merge:
        points, inverse = np.unique(points, axis=0, return_inverse=True)
        triangles = inverse.reshape(-1)[triangles]
    good = ((triangles[:, 0] != triangles[:, 1]) & (triangles[:, 1] != triangles[:, 2])
            & (triangles[:, 2] != triangles[:, 0]))
    if not np.all(good):
        log.info("%s: dropped %d degenerate triangles", path, int((~good).sum()))
        triangles = triangles[good]
        if len(triangles) == 0:
            raise InputError(f"{path}: every triangle is degenerate (repeated vertices)")
    used, triangles = np.unique(triangles, return_inverse=True)
    if len(used) < len(points):
        log.info("%s: dropped %d unreferenced vertices", path, len(points) - len(used))
    surface = TriangleSurface(points[used], triangles.reshape(-1, 3))
    log.info("read %d vertices, %d triangles from %s", len(surface.points), len(surface.triangles), path)
    return surface


def read_meshio_surface(path) -> TriangleSurface:
    """Read a surface with meshio (STL, VTU, legacy VTK unstructured grids).

    Triangle, quad and polygon cells are kept (quads and polygons fan-triangulated);
    lines, vertices and volume cells are ignored.
    """
    import meshio

    path = check_file(path)
    try:
        with np.errstate(all="ignore"):  # meshio's binary-STL size test overflows on garbage
            mesh = meshio.read(path)
    except Exception as err:  # meshio raises ReadError, ValueError, IndexError...
        raise InputError(f"{path}: could not be read as a {path.suffix.lower()} surface ({err})") from err
    polys = [b.data for b in mesh.cells if b.type in ("triangle", "quad") or b.type.startswith("polygon")]
    triangles = np.concatenate([triangulate(p) for p in polys] + [np.empty((0, 3), np.int64)])
    return clean_surface(path, mesh.points, triangles, merge=path.suffix.lower() == ".stl")


def read_vtp(path) -> TriangleSurface:
    """Read the Points, Polys and Strips of every Piece of a VTK XML PolyData (``.vtp``) file."""
    path = check_file(path)
    points, triangles = [], []
    try:
        root, decoder = vtp_document(path)
        for piece in root.iter("Piece"):
            base = sum(len(p) for p in points)
            points.append(decoder.read_data(piece.find("Points/DataArray")).reshape(-1, 3))
            for tag, convert in (("Polys", triangulate), ("Strips", _strips)):
                arrays = {a.get("Name"): decoder.read_data(a).astype(np.int64).ravel()
                          for a in piece.findall(f"{tag}/DataArray")}
                if arrays:
                    cells = np.split(arrays["connectivity"], arrays["offsets"][:-1])
                    triangles.append(convert(cells) + base)
    except InputError:
        raise
    except Exception as err:  # ParseError, ReadError, KeyError, ValueError, binascii.Error...
        raise InputError(f"{path}: could not be read as a .vtp surface ({type(err).__name__}: {err})") from err
    if not points:
        raise InputError(f"{path}: the VTP file has no Piece with Points")
    return clean_surface(path, np.concatenate(points), np.concatenate(triangles or [np.empty((0, 3))]))


def read_ply_any(path) -> TriangleSurface | Cloud:
    """Read a PLY file as a surface, or as a point cloud when no face has three vertices.

    meshio writes a point cloud as one ``vertex`` cell per point, which becomes a face
    element whose faces all have one vertex: that file is a cloud, not a surface.
    """
    path = check_file(path)
    vertex, faces = read_ply(path)
    longest = 0 if faces is None else (faces.shape[1] if isinstance(faces, np.ndarray) and faces.ndim == 2
                                       else max(len(f) for f in faces))
    if longest < 3:
        if faces is not None:
            log.info("%s: its %d faces have fewer than 3 vertices: read as a point cloud", path, len(faces))
        return ply_cloud(path, vertex)
    points = np.column_stack([vertex["x"], vertex["y"], vertex["z"]])
    return clean_surface(path, points, triangulate(faces))


def read_ply_surface(path) -> TriangleSurface:
    """Read the vertices and faces of a PLY file (ASCII or binary) as triangles."""
    path = check_file(path)
    vertex, faces = read_ply(path)
    if faces is None:
        raise InputError(f"{path}: expected a PLY mesh with faces, found vertices only")
    points = np.column_stack([vertex["x"], vertex["y"], vertex["z"]])
    return clean_surface(path, points, triangulate(faces))


def read_obj(path) -> TriangleSurface:
    """Read the ``v`` and ``f`` lines of a Wavefront OBJ file (``f v/vt/vn``, negative indices)."""
    path = check_file(path)
    points, faces, number = [], [], 0
    try:
        with open(path, encoding="utf-8", errors="strict") as f:
            for line in f:
                number += 1
                words = line.split()
                if not words:
                    continue
                if words[0] == "v":
                    points.append([float(w) for w in words[1:4]])
                    if len(points[-1]) != 3:
                        raise ValueError("a vertex needs 3 coordinates")
                elif words[0] == "f":
                    ids = [int(w.split("/")[0]) for w in words[1:]]
                    faces.append([i - 1 if i > 0 else len(points) + i for i in ids])
    except (ValueError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: line {max(number, 1)} is not valid OBJ "
                         "(expected 'v x y z' and 'f i j k ...' lines)") from err
    if not points:
        raise InputError(f"{path}: expected OBJ 'v x y z' vertex lines, found none")
    return clean_surface(path, np.asarray(points), triangulate(faces))


def read_off(path) -> TriangleSurface:
    """Read an OFF file (``OFF``, counts, vertices, then ``k i1 ... ik`` polygons)."""
    path = check_file(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: expected an ASCII OFF file, found binary data") from err
    lines = [line.split("#")[0].split() for line in text.splitlines()]
    tokens = [t for line in lines for t in line]
    if not tokens or not tokens[0].upper().endswith("OFF"):
        raise InputError(f"{path}: not an OFF file (it does not start with 'OFF')")
    try:
        n_v, n_f = int(tokens[1]), int(tokens[2])
        pos = 4
        points = np.array(tokens[pos:pos + 3 * n_v], dtype=np.float64).reshape(n_v, 3)
        pos += 3 * n_v
        faces = []
        for _ in range(n_f):
            k = int(tokens[pos])
            faces.append([int(t) for t in tokens[pos + 1:pos + 1 + k]])
            if len(faces[-1]) != k:
                raise ValueError("face cut short")
            pos += 1 + k
    except (IndexError, ValueError) as err:
        raise InputError(f"{path}: the OFF data is truncated or does not match its counts") from err
    return clean_surface(path, points, triangulate(faces))


def read_vtk_polydata(path) -> TriangleSurface:
    """Read a legacy VTK POLYDATA file (ASCII or BINARY) as triangles.

    POINTS plus POLYGONS (fan-triangulated) and TRIANGLE_STRIPS are read,
    VERTICES and LINES skipped, and reading stops at POINT_DATA/CELL_DATA.
    A legacy ``DATASET UNSTRUCTURED_GRID`` is handed to meshio.
    """
    path = check_file(path)
    cur, dataset = legacy_vtk_cursor(path)
    if dataset == "UNSTRUCTURED_GRID":
        return read_meshio_surface(path)
    if dataset != "POLYDATA":
        raise InputError(f"{path}: expected DATASET POLYDATA, got {dataset}")
    points, polys, strips = None, [], []
    try:
        while (words := cur.line()) is not None:
            key = words[0].upper()
            if key == b"POINTS":
                dtype = VTK_TYPES[words[2].decode().lower()]
                points = cur.values(3 * int(words[1]), dtype).astype(np.float64).reshape(-1, 3)
            elif key in CELL_KEYS:
                cells = vtk_cells(cur, words)
                if key == b"POLYGONS":
                    polys.append(cells)
                elif key == b"TRIANGLE_STRIPS":
                    strips.append(cells)
            elif key in (b"POINT_DATA", b"CELL_DATA", b"FIELD"):
                break
            elif key in (b"METADATA", b"INFORMATION", b"NAME", b"DATA"):
                continue  # VTK 5.1 metadata blocks: words only
            else:
                raise InputError(f"{path}: unexpected keyword {words[0][:30].decode(errors='replace')!r}")
    except (IndexError, KeyError, ValueError) as err:
        if isinstance(err, InputError):
            raise
        raise InputError(f"{path}: malformed legacy VTK section ({err})") from err
    if points is None:
        raise InputError(f"{path}: the VTK POLYDATA has no POINTS section")
    triangles = np.concatenate([triangulate(g) for g in polys] + [_strips(g) for g in strips]
                               + [np.empty((0, 3), np.int64)])
    return clean_surface(path, points, triangles)


def read_surface(path) -> TriangleSurface:
    """Read a triangle surface, choosing the reader by extension (see ``SURFACE_SUFFIXES``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    readers = {".stl": read_meshio_surface, ".vtp": read_vtp, ".vtu": read_meshio_surface,
               ".ply": read_ply_surface, ".obj": read_obj, ".off": read_off, ".vtk": read_vtk_polydata}
    if suffix not in readers:
        raise InputError(f"{path}: not a surface file, expected one of {', '.join(SURFACE_SUFFIXES)}")
    return readers[suffix](path)

