"""Triangle-surface readers: STL, PLY (with faces), OBJ, OFF, VTP, VTU and legacy VTK.

Every reader returns a :class:`thickwall.mesh.TriangleSurface` whose polygons
are fan-triangulated, duplicate STL vertices merged, degenerate triangles and
unreferenced vertices dropped. Bad files raise
:class:`thickwall.errors.InputError` with one sentence naming the file.

meshio reads STL and VTU. VTP (which meshio does not read) is parsed here with
xml.etree, its DataArrays decoded by meshio's VTU decoder (ascii, base64,
appended raw, zlib/lzma). OBJ and OFF have small parsers of their own here
(meshio's do not take mixed polygons and negative OBJ indices), and so has
legacy VTK ``POLYDATA`` (ASCII and BINARY; ``POLYGONS`` and ``TRIANGLE_STRIPS``
in the classic layout and in the VTK 5.1 ``OFFSETS``/``CONNECTIVITY`` layout),
which meshio cannot read. A legacy ``.vtk`` ``UNSTRUCTURED_GRID`` goes to meshio.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..mesh import Cloud, TriangleSurface
from .points import check_file, ply_cloud, read_ply

__all__ = ["SURFACE_SUFFIXES", "read_surface", "read_vtk_polydata", "read_obj", "read_off",
           "read_meshio_surface", "read_vtp", "read_ply_surface", "read_ply_any", "triangulate", "clean_surface",
           "legacy_vtk_cursor"]

log = logging.getLogger(__name__)

SURFACE_SUFFIXES = (".stl", ".ply", ".obj", ".off", ".vtp", ".vtu", ".vtk")

_VTK_TYPES = {"bit": "u1", "unsigned_char": "u1", "char": "i1", "unsigned_short": "u2",
              "short": "i2", "unsigned_int": "u4", "int": "i4", "unsigned_long": "u8",
              "long": "i8", "float": "f4", "double": "f8", "vtktypeint64": "i8",
              "vtktypeint32": "i4", "vtkidtype": "i8"}
_VTK_CELL_KEYS = (b"VERTICES", b"LINES", b"POLYGONS", b"TRIANGLE_STRIPS")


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


def _vtp_document(path: Path):
    """The root element of a ``.vtp`` file and a meshio decoder for its DataArrays."""
    from xml.etree import ElementTree as ET

    from meshio.vtu._vtu import VtuReader, _parse_raw_binary

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:
        root = _parse_raw_binary(str(path))  # appended raw binary: re-encoded as base64
    if root.tag != "VTKFile" or root.get("type") != "PolyData":
        raise InputError(f"{path}: expected a VTKFile of type PolyData, got {root.tag} {root.get('type')}")
    decoder = object.__new__(VtuReader)
    decoder.compression, decoder.byte_order = root.get("compressor"), root.get("byte_order")
    decoder.header_type = root.get("header_type", "UInt32")
    appended = root.find("AppendedData")
    decoder.appended_data = None if appended is None else appended.text.strip()[1:]
    return root, decoder


def read_vtp(path) -> TriangleSurface:
    """Read the Points, Polys and Strips of every Piece of a VTK XML PolyData (``.vtp``) file."""
    path = check_file(path)
    points, triangles = [], []
    try:
        root, decoder = _vtp_document(path)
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


class _Cursor:
    """Walks a legacy VTK file: keyword lines, then ASCII tokens or big-endian binary blocks."""

    def __init__(self, path, raw, binary):
        self.path, self.raw, self.binary, self.pos = path, raw, binary, 0

    def line(self) -> list[bytes] | None:
        """The next non-blank line split into words, or None at the end of the file."""
        while self.pos < len(self.raw):
            end = self.raw.find(b"\n", self.pos)
            end = len(self.raw) if end < 0 else end
            words, self.pos = self.raw[self.pos:end].split(), end + 1
            if words:
                return words
        return None

    def values(self, count: int, dtype: str) -> np.ndarray:
        """The next ``count`` numbers of type ``dtype`` (numpy code, e.g. 'f4')."""
        if self.binary:
            dt = np.dtype(">" + dtype)
            end = self.pos + count * dt.itemsize
            if end > len(self.raw):
                raise InputError(f"{self.path}: the binary data is truncated")
            out = np.frombuffer(self.raw, dtype=dt, count=count, offset=self.pos)
            self.pos = end
            return out.astype(dtype)
        parts = self.raw[self.pos:].split(None, count)
        if len(parts) < count:
            raise InputError(f"{self.path}: the data is truncated ({len(parts)} of {count} numbers)")
        self.pos = len(self.raw) - len(parts[count]) if len(parts) > count else len(self.raw)
        try:
            return np.array(parts[:count], dtype=np.float64).astype(dtype)
        except ValueError as err:
            raise InputError(f"{self.path}: expected {count} numbers, found text that is not numeric") from err


def _vtk_cells(cur: _Cursor, words: list[bytes]):
    """Read one VERTICES/LINES/POLYGONS/TRIANGLE_STRIPS section.

    Returns an (n, k) array when every cell has k vertices, else a list of (k_i,) arrays.
    """
    n, size = int(words[1]), int(words[2])
    save = cur.pos
    nxt = cur.line()
    if nxt and nxt[0] == b"OFFSETS":  # VTK 5.1: n = offsets count, size = connectivity count
        offsets = cur.values(n, _VTK_TYPES[nxt[1].decode().lower()]).astype(np.int64)
        conn_words = cur.line()
        if not conn_words or conn_words[0] != b"CONNECTIVITY":
            raise InputError(f"{cur.path}: OFFSETS is not followed by CONNECTIVITY")
        conn = cur.values(size, _VTK_TYPES[conn_words[1].decode().lower()]).astype(np.int64)
        if len(offsets) == 0 or offsets[-1] != size or np.any(np.diff(offsets) < 0):
            raise InputError(f"{cur.path}: the OFFSETS of {words[0].decode()} do not match CONNECTIVITY")
        sizes = np.diff(offsets)
        if len(sizes) and np.all(sizes == sizes[0]):
            return conn.reshape(len(sizes), sizes[0])
        return [conn[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
    cur.pos = save
    flat = cur.values(size, "i4").astype(np.int64)
    if n and size % n == 0 and np.all(flat[::size // n] == size // n - 1):
        return flat.reshape(n, size // n)[:, 1:]
    cells, i = [], 0
    for _ in range(n):
        if i >= size:
            raise InputError(f"{cur.path}: {words[0].decode()} has fewer entries than its size {size}")
        k = int(flat[i])
        cells.append(flat[i + 1:i + 1 + k])
        i += 1 + k
    if i != size:
        raise InputError(f"{cur.path}: {words[0].decode()} sizes do not add up to {size}")
    return cells


def legacy_vtk_cursor(path: Path) -> tuple[_Cursor, str]:
    """A cursor after the header of a legacy VTK file, and its DATASET type (upper case)."""
    raw = path.read_bytes()
    if not raw.startswith(b"# vtk DataFile"):
        raise InputError(f"{path}: not a legacy VTK file (it does not start with '# vtk DataFile')")
    lines = raw.split(b"\n", 4)
    if len(lines) < 5:
        raise InputError(f"{path}: the legacy VTK header is truncated")
    mode = lines[2].strip().upper()
    if mode not in (b"ASCII", b"BINARY"):
        raise InputError(f"{path}: third line must be ASCII or BINARY, got {lines[2][:20]!r}")
    dataset = lines[3].split()
    if len(dataset) != 2 or dataset[0].upper() != b"DATASET":
        raise InputError(f"{path}: fourth line must be 'DATASET <type>', got {lines[3][:40]!r}")
    cur = _Cursor(path, raw, mode == b"BINARY")
    cur.pos = len(raw) - len(lines[4])
    return cur, dataset[1].upper().decode(errors="replace")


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
                dtype = _VTK_TYPES[words[2].decode().lower()]
                points = cur.values(3 * int(words[1]), dtype).astype(np.float64).reshape(-1, 3)
            elif key in _VTK_CELL_KEYS:
                cells = _vtk_cells(cur, words)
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

