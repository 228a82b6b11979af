"""Point-cloud readers: ``.xyz``/``.txt``/``.csv`` text, ``.npy`` and vertex-only ``.ply``.

Every reader returns a :class:`thickwall.mesh.Cloud` (coordinates in the file's
units, taken as millimetres) and raises :class:`thickwall.errors.InputError`
with one sentence naming the file when the file is missing, empty, truncated
or not what was expected.

The PLY parser here (:func:`read_ply`) is shared with :mod:`thickwall.io.surfaces`,
which reads PLY files that have faces.
"""

from __future__ import annotations

import io
import logging
import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..mesh import Cloud

__all__ = ["POINT_SUFFIXES", "read_points", "read_text_points", "read_text_rows", "read_npy_points",
           "read_ply_points", "read_ply", "ply_has_faces", "ply_cloud", "check_file"]

log = logging.getLogger(__name__)

POINT_SUFFIXES = (".xyz", ".txt", ".csv", ".npy", ".ply")

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_SPLIT = re.compile(r"[,;\s]+")


def check_file(path) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path` after checking it is a non-empty file.

    Raises
    ------
    InputError
        If the file does not exist, is a directory or is empty.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: is not a regular file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: the file is empty")
    return path


def _cloud(path: Path, data: np.ndarray) -> Cloud:
    """Build a Cloud from an (n, 3) or (n, 6) float array, checking values."""
    if data.ndim != 2 or data.shape[1] not in (3, 6) or len(data) == 0:
        raise InputError(f"{path}: expected an (n, 3) or (n, 6) array of points "
                         f"(x y z [nx ny nz]), got shape {data.shape}")
    if not np.all(np.isfinite(data)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(data), axis=1))[0])
        raise InputError(f"{path}: point {bad} has a NaN or infinite coordinate")
    normals = data[:, 3:6] if data.shape[1] == 6 else None
    if normals is not None:
        length = np.linalg.norm(normals, axis=1)
        if np.any(length == 0):
            raise InputError(f"{path}: some normals (columns 4-6) are zero vectors")
        normals = normals / length[:, None]
    log.info("read %d points%s from %s", len(data), " with normals" if normals is not None else "", path)
    return Cloud(data[:, :3], normals)


def read_text_rows(path, widths: tuple, columns: str, expected: str) -> np.ndarray:
    """Rows of numbers from a whitespace-, comma- or semicolon-separated text file.

    Blank lines and lines starting with ``#`` are ignored; the first remaining line may
    be a header (skipped when it is not numeric). Every row must have the same number
    of values, one of ``widths``.

    Parameters
    ----------
    path : str or Path
    widths : tuple of int
        Allowed numbers of columns.
    columns : str
        What the columns are, for messages (``"x y z t"``).
    expected : str
        The allowed widths in words, for messages (``"4 (x y z t)"``).

    Returns
    -------
    (n, w) float array
    """
    path = check_file(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: expected a text file of {columns} columns, found binary data") from err
    fast = _parsed_rows(text, widths)
    if fast is not None:
        return fast
    rows, width = [], None
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f for f in _SPLIT.split(line) if f]
        try:
            values = [float(f) for f in fields]
        except ValueError as err:
            if not rows and width is None:  # a header line
                width = -1
                continue
            raise InputError(f"{path}: line {number} is not a row of numbers: {line[:60]!r}") from err
        if len(values) not in widths:
            raise InputError(f"{path}: line {number} has {len(values)} columns, expected {expected}")
        if rows and len(values) != len(rows[0]):
            raise InputError(f"{path}: line {number} has {len(values)} columns "
                             f"but earlier lines have {len(rows[0])}")
        rows.append(values)
    if not rows:
        raise InputError(f"{path}: expected rows of {columns} numbers, found none")
    return np.asarray(rows, dtype=np.float64)


def _parsed_rows(text: str, widths: tuple) -> np.ndarray | None:
    """The rows of ``text`` by numpy's compiled reader (7 times faster on a 40K-point cloud
    than the line-by-line reader), where it holds only rows of one allowed width, separated
    by whitespace or by one of ``,`` and ``;``; ``None`` otherwise (a header, mixed
    separators, a bad line), which the line-by-line reader then reads or explains."""
    separators = [s for s in ",;" if s in text]
    if len(separators) > 1:
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # an empty text warns
            data = np.loadtxt(io.StringIO(text), dtype=np.float64, comments="#",
                              delimiter=separators[0] if separators else None, ndmin=2)
    except ValueError:
        return None
    return data if data.size and data.shape[1] in widths else None


def read_text_points(path) -> Cloud:
    """Read a whitespace-, comma- or semicolon-separated point file.

    Blank lines and lines starting with ``#`` are ignored; the first remaining
    line may be a header (it is skipped when it is not numeric).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Cloud
        ``points`` (n, 3); ``normals`` (n, 3), normalised, if the file has 6 columns.
    """
    data = read_text_rows(path, (3, 6), "x y z [nx ny nz]", "3 (x y z) or 6 (x y z nx ny nz)")
    return _cloud(Path(path), data)


def read_npy_points(path) -> Cloud:
    """Read a ``.npy`` array of shape (n, 3) or (n, 6) (points, then normals).

    Pickled object arrays are refused.
    """
    path = check_file(path)
    _check_npy_length(path)
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as err:  # numpy raises ValueError, OSError, EOFError...
        raise InputError(f"{path}: not a readable .npy array ({err})") from err
    if not isinstance(data, np.ndarray) or data.dtype.kind not in "fiu":
        raise InputError(f"{path}: expected a numeric .npy array, got dtype {getattr(data, 'dtype', None)}")
    return _cloud(path, data.astype(np.float64))


def _check_npy_length(path: Path) -> None:
    """InputError if a ``.npy`` file holds fewer bytes than its header promises."""
    with open(path, "rb") as handle:
        try:
            version = np.lib.format.read_magic(handle)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, _, dtype = read_header(handle)
        except Exception:  # not an npy header: np.load says why
            return
        start = handle.tell()
    if dtype.hasobject:
        return
    expected = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    held = path.stat().st_size - start
    if held < expected:
        raise InputError(f"{path}: the .npy data is truncated ({held} of {expected} bytes for an array of "
                         f"shape {tuple(shape)})")


def _ply_header(path: Path, raw: bytes):
    """Parse a PLY header: (format, elements, data offset).

    ``elements`` is a list of ``(name, count, properties)`` where each property
    is ``(name, dtype)`` or ``(name, (count_dtype, item_dtype))`` for lists.
    """
    if not raw.startswith(b"ply"):
        raise InputError(f"{path}: not a PLY file (it does not start with 'ply')")
    end = raw.find(b"end_header")
    if end < 0:
        raise InputError(f"{path}: PLY header has no 'end_header' line")
    offset = raw.find(b"\n", end) + 1 or len(raw)
    fmt, elements = None, []
    try:
        lines = raw[:end].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: the PLY header is not ASCII text") from err
    for line in lines:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        try:
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property" and words[1] == "list":
                elements[-1][2].append((words[4], (_PLY_TYPES[words[2]], _PLY_TYPES[words[3]])))
            elif words[0] == "property":
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
        except (IndexError, KeyError, ValueError) as err:
            raise InputError(f"{path}: bad PLY header line {line!r}") from err
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"{path}: unknown PLY format {fmt!r}, expected ascii or binary_*_endian")
    return fmt, elements, offset


def _read_binary_element(raw, pos, count, props, order):
    """Read one binary PLY element block; returns (dict of arrays or lists, new position)."""
    if all(isinstance(t, str) for _, t in props):
        dtype = np.dtype([(name, order + t) for name, t in props])
        block = np.frombuffer(raw, dtype=dtype, count=count, offset=pos)
        return {name: block[name] for name, _ in props}, pos + count * dtype.itemsize
    # Lists: try the common case of one list length in every row (checked below).
    fixed = np.dtype([(n, order + t) for n, t in props[:[isinstance(t, str) for _, t in props].index(False)]])
    first_len_type = next(t for _, t in props if not isinstance(t, str))[0]
    k = int(np.frombuffer(raw, dtype=order + first_len_type, count=1, offset=pos + fixed.itemsize)[0])
    fields = []
    for name, t in props:
        if isinstance(t, str):
            fields.append((name, order + t))
        else:
            fields += [(name + "#n", order + t[0]), (name, order + t[1], (k,))]
    dtype = np.dtype(fields)
    if pos + count * dtype.itemsize <= len(raw):
        block = np.frombuffer(raw, dtype=dtype, count=count, offset=pos)
        if all(np.all(block[n + "#n"] == k) for n, t in props if not isinstance(t, str)):
            return {name: block[name] for name, _ in props}, pos + count * dtype.itemsize
    # Mixed lengths: walk row by row (rare: polygon soups).
    out = {name: [] for name, _ in props}
    for _ in range(count):
        for name, t in props:
            if isinstance(t, str):
                v = np.frombuffer(raw, dtype=order + t, count=1, offset=pos)[0]
                pos += np.dtype(t).itemsize
            else:
                n = int(np.frombuffer(raw, dtype=order + t[0], count=1, offset=pos)[0])
                pos += np.dtype(t[0]).itemsize
                v = np.frombuffer(raw, dtype=order + t[1], count=n, offset=pos)
                pos += n * np.dtype(t[1]).itemsize
            out[name].append(v)
    return out, pos


def _ascii_block(tokens, t, count, props):
    """Vectorised read of an ASCII PLY element whose rows all have the same length, else None."""
    lists = [i for i, (_, typ) in enumerate(props) if not isinstance(typ, str)]
    if len(lists) > 1 or (lists and lists[0] != len(props) - 1):
        return None
    width = len(props) if not lists else len(props) + (int(tokens[t + len(props) - 1]) if count else 0)
    block = tokens[t:t + count * width]
    if len(block) < count * width:
        return None  # truncated, or rows of several lengths: the row-by-row reader tells
    table = np.array(block, dtype=np.float64).reshape(count, width)
    if lists and not np.all(table[:, len(props) - 1] == width - len(props)):
        return None
    out = {name: table[:, i] for i, (name, _) in enumerate(props[:len(props) - len(lists)])}
    if lists:
        out[props[-1][0]] = table[:, len(props):].astype(np.int64)
    return out, t + count * width


def read_ply(path) -> tuple[dict, list | None]:
    """Read the vertices and faces of a PLY file (ASCII or binary).

    Returns
    -------
    vertex : dict of str to (n,) arrays
        The vertex properties (``x``, ``y``, ``z`` and maybe ``nx``, ``ny``, ``nz``).
    faces : list of int sequences, or (m, k) int array, or None
        The ``vertex_indices`` (or ``vertex_index``) lists of the face element,
        ``None`` when the file has no face element or zero faces.
    """
    path = check_file(path)
    raw = path.read_bytes()
    fmt, elements, pos = _ply_header(path, raw)
    data = {}
    try:
        if fmt == "ascii":
            tokens = raw[pos:].split()
            t = 0
            for name, count, props in elements:
                fast = _ascii_block(tokens, t, count, props)
                if fast is not None:
                    data[name], t = fast
                    continue
                values = {p: [] for p, _ in props}
                for _ in range(count):
                    for p, typ in props:
                        if isinstance(typ, str):
                            values[p].append(float(tokens[t]))
                            t += 1
                        else:
                            n = int(tokens[t])
                            values[p].append([int(v) for v in tokens[t + 1:t + 1 + n]])
                            if len(values[p][-1]) != n:
                                raise IndexError("list cut short")
                            t += 1 + n
                data[name] = values
        else:
            order = "<" if fmt == "binary_little_endian" else ">"
            for name, count, props in elements:
                data[name], pos = _read_binary_element(raw, pos, count, props, order)
    except (IndexError, ValueError) as err:
        raise InputError(f"{path}: the PLY data is truncated or does not match its header") from err
    vertex = data.get("vertex")
    if not vertex or not all(k in vertex for k in "xyz"):
        raise InputError(f"{path}: expected a PLY 'vertex' element with x, y, z properties")
    vertex = {k: np.asarray(v, dtype=np.float64) for k, v in vertex.items()
              if not isinstance(v, list) or not v or np.ndim(v[0]) == 0}
    face = data.get("face") or {}
    faces = face.get("vertex_indices", face.get("vertex_index"))
    return vertex, (faces if faces is not None and len(faces) else None)


def ply_has_faces(path) -> bool:
    """Whether the PLY header of ``path`` declares at least one face."""
    path = check_file(path)
    with open(path, "rb") as f:
        head = f.read(65536)
    _, elements, _ = _ply_header(path, head)
    return any(name == "face" and count > 0 for name, count, _ in elements)


def read_ply_points(path) -> Cloud:
    """Read the vertices (and ``nx ny nz`` normals if present) of a PLY file as a Cloud."""
    path = check_file(path)
    return ply_cloud(path, read_ply(path)[0])


def ply_cloud(path, vertex: dict) -> Cloud:
    """A Cloud of PLY ``vertex`` properties (``x y z`` and, when all three are there, ``nx ny nz``)."""
    columns = ["x", "y", "z"] + (["nx", "ny", "nz"] if all(k in vertex for k in ("nx", "ny", "nz")) else [])
    return _cloud(path, np.column_stack([vertex[c] for c in columns]))


def read_points(path) -> Cloud:
    """Read a point cloud, choosing the reader by extension (see ``POINT_SUFFIXES``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".xyz", ".txt", ".csv"):
        return read_text_points(path)
    if suffix == ".npy":
        return read_npy_points(path)
    if suffix == ".ply":
        return read_ply_points(path)
    raise InputError(f"{path}: not a point-cloud file, expected one of {', '.join(POINT_SUFFIXES)}")
