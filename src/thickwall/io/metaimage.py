"""MetaImage label volumes (``.mha`` with the data inside, ``.mhd`` beside a raw file).

The header is ``Key = Value`` lines up to ``ElementDataFile``; the voxel count it declares
is checked against the memory available (:func:`thickwall.io.labels.check_voxel_budget`)
before any data is read or decompressed. The affine is in ITK's LPS frame.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from ..errors import InputError
from .labels import as_labels, check_voxel_budget
from .points import check_file

__all__ = ["read_metaimage"]

_MET_TYPES = {"MET_CHAR": "i1", "MET_UCHAR": "u1", "MET_SHORT": "i2", "MET_USHORT": "u2",
              "MET_INT": "i4", "MET_UINT": "u4", "MET_LONG": "i4", "MET_ULONG": "u4",
              "MET_LONG_LONG": "i8", "MET_ULONG_LONG": "u8", "MET_FLOAT": "f4", "MET_DOUBLE": "f8"}


def _metaimage_header(path: Path, raw: bytes) -> tuple[dict, int]:
    """Parse ``Key = Value`` lines up to ElementDataFile; returns (header, data offset)."""
    header, pos = {}, 0
    while True:
        end = raw.find(b"\n", pos)
        end = len(raw) if end < 0 else end
        try:
            line = raw[pos:end].decode("ascii").strip()
            if not line.isprintable():
                raise UnicodeDecodeError("ascii", raw[pos:end], 0, 1, "control characters")
        except UnicodeDecodeError as err:
            raise InputError(f"{path}: not a MetaImage header (binary data before ElementDataFile)") from err
        pos = end + 1
        if line:
            key, sep, value = line.partition("=")
            if not sep:
                raise InputError(f"{path}: MetaImage header line {line[:40]!r} is not 'Key = Value'")
            header[key.strip().lower()] = value.strip()
            if key.strip().lower() == "elementdatafile":
                return header, pos
        if pos >= len(raw) or pos > 1 << 16:
            raise InputError(f"{path}: the MetaImage header has no ElementDataFile line")


def read_metaimage(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a MetaImage (``.mha`` with LOCAL data, or ``.mhd`` plus a raw file).

    Supports NDims 3, DimSize, ElementSpacing, Offset/Origin/Position,
    TransformMatrix/Rotation/Orientation (stored axis by axis: values 3i..3i+2
    are the world direction of axis i, as ITK reads them), ElementType,
    BinaryDataByteOrderMSB/ElementByteOrderMSB, CompressedData (zlib),
    HeaderSize and ASCII data (BinaryData = False). The affine is in ITK's LPS frame.
    """
    path = check_file(path)
    raw = path.read_bytes()
    h, pos = _metaimage_header(path, raw)

    def get(keys, default=None):
        return next((h[k.lower()] for k in keys if k.lower() in h), default)

    def floats(keys, n, default):
        text = get(keys)
        try:
            values = np.array(text.split(), dtype=np.float64) if text is not None else np.asarray(default, float)
        except ValueError as err:
            raise InputError(f"{path}: MetaImage field {keys[0]} is not numeric: {text!r}") from err
        if values.size != n:
            raise InputError(f"{path}: MetaImage field {keys[0]} must have {n} values, got {values.size}")
        return values

    def flag(keys):
        return get(keys, "False").lower() in ("true", "1", "yes")

    if get(["ObjectType"], "Image").lower() != "image":
        raise InputError(f"{path}: expected MetaImage ObjectType = Image, got {get(['ObjectType'])}")
    if get(["NDims"]) != "3":
        raise InputError(f"{path}: expected a 3D MetaImage (NDims = 3), got NDims = {get(['NDims'])}")
    if get(["DimSize"]) is None:
        raise InputError(f"{path}: the MetaImage header has no DimSize")
    dims = floats(["DimSize"], 3, None).astype(int)
    if np.any(dims <= 0):
        raise InputError(f"{path}: MetaImage DimSize must be positive, got {dims.tolist()}")
    spacing = floats(["ElementSpacing", "ElementSize"], 3, [1, 1, 1])
    origin = floats(["Offset", "Origin", "Position"], 3, [0, 0, 0])
    matrix = floats(["TransformMatrix", "Rotation", "Orientation"], 9, np.eye(3).ravel()).reshape(3, 3)
    etype = get(["ElementType"], "")
    if etype.upper() not in _MET_TYPES:
        raise InputError(f"{path}: unsupported MetaImage ElementType {etype!r}, expected one of "
                         f"{', '.join(_MET_TYPES)}")
    if int(float(get(["ElementNumberOfChannels"], "1"))) != 1:
        raise InputError(f"{path}: expected a single-channel label image (ElementNumberOfChannels = 1)")
    dtype = np.dtype((">" if flag(["BinaryDataByteOrderMSB", "ElementByteOrderMSB"]) else "<")
                     + _MET_TYPES[etype.upper()])
    check_voxel_budget(path, dims, dtype.itemsize)
    source = get(["ElementDataFile"])
    if source.upper() == "LOCAL":
        payload = raw[pos:]
    elif source.upper().startswith("LIST") or "%" in source or len(source.split()) > 1:
        raise InputError(f"{path}: MetaImage with several data files ({source!r}) is not supported")
    else:
        data_path = path.parent / source
        if not data_path.is_file():
            raise InputError(f"{path}: its data file {data_path} does not exist")
        payload = data_path.read_bytes()
    count = int(np.prod(dims))
    if flag(["CompressedData"]):
        try:
            payload = zlib.decompress(payload)
        except zlib.error as err:
            raise InputError(f"{path}: the zlib-compressed MetaImage data is corrupt or truncated") from err
    if not flag(["BinaryData"]) and "binarydata" in h:
        try:
            flat = np.array(payload.split()[:count], dtype=np.float64)
        except ValueError as err:
            raise InputError(f"{path}: the ASCII MetaImage data is not numeric") from err
    else:
        skip = int(float(get(["HeaderSize"], "0")))
        nbytes = count * dtype.itemsize
        payload = payload[len(payload) - nbytes:] if skip == -1 else payload[skip:]
        if len(payload) < nbytes:
            raise InputError(f"{path}: the MetaImage data is truncated ({len(payload)} of {nbytes} bytes)")
        flat = np.frombuffer(payload, dtype=dtype, count=count)
    if flat.size != count:
        raise InputError(f"{path}: the MetaImage data is truncated ({flat.size} of {count} values)")
    data = flat.reshape(dims[::-1]).transpose(2, 1, 0)  # x fastest on disk -> data[i, j, k]
    affine = np.eye(4)
    affine[:3, :3] = matrix.T * spacing[None, :]  # column i = spacing_i * direction of axis i
    affine[:3, 3] = origin
    return as_labels(path, data), affine
