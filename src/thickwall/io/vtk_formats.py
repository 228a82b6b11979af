"""The VTK file formats beneath the surface and point-data readers.

meshio reads neither legacy VTK ``POLYDATA`` nor VTK XML PolyData (``.vtp``), so
thickwall walks them itself; :mod:`.surfaces` reads their triangles and
:mod:`.point_data` their named point arrays, both through this layer:

* legacy VTK: :func:`legacy_vtk_cursor` checks the header and returns a
  :class:`Cursor` on the body, which yields keyword lines and then ASCII numbers or
  big-endian binary blocks (:data:`VTK_TYPES` maps VTK type names to numpy codes);
  :func:`vtk_cells` reads one ``VERTICES``/``LINES``/``POLYGONS``/``TRIANGLE_STRIPS``
  section (:data:`CELL_KEYS`), classic layout or VTK 5.1 ``OFFSETS``/``CONNECTIVITY``;
* VTK XML PolyData: :func:`vtp_document` parses the file and gives meshio's VTU decoder
  for its DataArrays (ascii, base64, appended raw, zlib/lzma).

Malformed data raises :class:`thickwall.errors.InputError` naming the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["VTK_TYPES", "CELL_KEYS", "Cursor", "vtk_cells", "legacy_vtk_cursor", "vtp_document"]

#: VTK data type names (lower case) -> numpy type codes.
VTK_TYPES = {"bit": "u1", "unsigned_char": "u1", "char": "i1", "unsigned_short": "u2",
             "short": "i2", "unsigned_int": "u4", "int": "i4", "unsigned_long": "u8",
             "long": "i8", "float": "f4", "double": "f8", "vtktypeint64": "i8",
             "vtktypeint32": "i4", "vtkidtype": "i8"}
#: The cell sections of a legacy POLYDATA.
CELL_KEYS = (b"VERTICES", b"LINES", b"POLYGONS", b"TRIANGLE_STRIPS")


class Cursor:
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


def vtk_cells(cur: Cursor, words: list[bytes]):
    """Read one VERTICES/LINES/POLYGONS/TRIANGLE_STRIPS section.

    Returns an (n, k) array when every cell has k vertices, else a list of (k_i,) arrays.
    """
    n, size = int(words[1]), int(words[2])
    save = cur.pos
    nxt = cur.line()
    if nxt and nxt[0] == b"OFFSETS":  # VTK 5.1: n = offsets count, size = connectivity count
        offsets = cur.values(n, VTK_TYPES[nxt[1].decode().lower()]).astype(np.int64)
        conn_words = cur.line()
        if not conn_words or conn_words[0] != b"CONNECTIVITY":
            raise InputError(f"{cur.path}: OFFSETS is not followed by CONNECTIVITY")
        conn = cur.values(size, VTK_TYPES[conn_words[1].decode().lower()]).astype(np.int64)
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


def legacy_vtk_cursor(path: Path) -> tuple[Cursor, str]:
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
    cur = Cursor(path, raw, mode == b"BINARY")
    cur.pos = len(raw) - len(lines[4])
    return cur, dataset[1].upper().decode(errors="replace")


def vtp_document(path: Path):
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
