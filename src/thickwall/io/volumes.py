"""Label-volume readers (NIfTI, NRRD, MetaImage) and the label-to-surface step.

World frames
------------
Each format keeps its native world frame; only spacing, direction and origin
are applied, in millimetres:

* NIfTI (``.nii``, ``.nii.gz``, nibabel): RAS+ through ``img.affine`` (+x
  towards the patient's Right, +y Anterior, +z Superior).
* NRRD (``.nrrd``, ``.nhdr``, pynrrd): ``space directions`` and
  ``space origin``, in the file's ``space`` (usually left-posterior-superior,
  LPS, as DICOM and ITK).
* MetaImage (``.mha``, ``.mhd``): ``ElementSpacing``, ``TransformMatrix`` and
  ``Offset``, in ITK's LPS frame.

So a NIfTI file and the NRRD of the same image give surfaces that differ by the
RAS/LPS flip ``diag(-1, -1, 1)``; convert explicitly if you mix them.
"""

from __future__ import annotations

import logging
import zlib
from pathlib import Path

import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp

from ..errors import InputError
from ..mesh import LabelSurface
from .points import check_file

__all__ = ["VOLUME_SUFFIXES", "read_volume", "read_nifti", "read_nrrd", "read_metaimage",
           "label_surface", "read_label_surface", "enclosed_volume", "taubin_smooth"]

log = logging.getLogger(__name__)

#: Voxels more than this many times longer along one axis than another (thick slices)
#: are meshed by shape-based interpolation between the slices.
ANISOTROPY = 1.5

VOLUME_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd")

_MET_TYPES = {"MET_CHAR": "i1", "MET_UCHAR": "u1", "MET_SHORT": "i2", "MET_USHORT": "u2",
              "MET_INT": "i4", "MET_UINT": "u4", "MET_LONG": "i4", "MET_ULONG": "u4",
              "MET_LONG_LONG": "i8", "MET_ULONG_LONG": "u8", "MET_FLOAT": "f4", "MET_DOUBLE": "f8"}


def _as_labels(path, data) -> np.ndarray:
    """Check a 3D volume of integer labels (trailing singleton axes dropped)."""
    data = np.asarray(data)
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise InputError(f"{path}: expected a 3D label volume, got an array of shape {data.shape}")
    if data.dtype.kind == "b":
        return data.astype(np.uint8)
    if data.dtype.kind == "f":
        if not np.all(np.isfinite(data)) or not np.array_equal(data, np.round(data)):
            raise InputError(f"{path}: expected a label volume of whole numbers, found fractional "
                             "or NaN values (a probability map? threshold it first)")
        return data.astype(np.int32)
    if data.dtype.kind not in "iu":
        raise InputError(f"{path}: expected a numeric label volume, got dtype {data.dtype}")
    return data


def read_nifti(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a NIfTI label volume with nibabel.

    Returns
    -------
    volume : (nx, ny, nz) int array
    affine : (4, 4) float array
        Voxel indices to RAS+ world millimetres (``img.affine``).
    """
    import nibabel as nib

    path = check_file(path)
    try:
        img = nib.load(str(path))
        data = np.asanyarray(img.dataobj)
        affine = np.asarray(img.affine, dtype=np.float64)
    except Exception as err:  # ImageFileError, EOFError, gzip/zlib errors, OSError...
        raise InputError(f"{path}: not a readable NIfTI image ({type(err).__name__}: {err})") from err
    return _as_labels(path, data), affine


def read_nrrd(path) -> tuple[np.ndarray, np.ndarray]:
    """Read an NRRD label volume with pynrrd; the affine is in the file's ``space`` (often LPS).

    ``space directions`` (rows = world vector of each axis) and ``space
    origin`` give the affine; without them ``spacings`` (or unit spacing) and a
    zero origin are used.
    """
    import nrrd

    path = check_file(path)
    try:
        data, header = nrrd.read(str(path))  # index order 'F': data[i, j, k], i fastest
    except Exception as err:  # NRRDError, ValueError, OSError, zlib errors...
        raise InputError(f"{path}: not a readable NRRD image ({type(err).__name__}: {err})") from err
    data = np.asarray(data)
    directions = header.get("space directions")
    if directions is not None:
        directions = np.array(directions, dtype=np.float64)
        spatial = np.all(np.isfinite(directions), axis=1)
        if spatial.sum() != 3 or not np.all(np.array(data.shape)[~spatial] == 1):
            raise InputError(f"{path}: expected 3 spatial axes in 'space directions', got {directions.tolist()}")
        data = data.reshape(tuple(np.array(data.shape)[spatial]))
        directions = directions[spatial]
    data = _as_labels(path, data)
    if directions is None:
        spacings = np.array(header.get("spacings", np.ones(3)), dtype=np.float64).ravel()[:3]
        directions = np.diag(np.where(np.isfinite(spacings), spacings, 1.0))
    affine = np.eye(4)
    affine[:3, :3] = directions.T
    affine[:3, 3] = np.asarray(header.get("space origin", np.zeros(3)), dtype=np.float64)[:3]
    log.info("%s: NRRD in space %r", path, header.get("space", "unspecified"))
    return data, affine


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
    return _as_labels(path, data), affine


def read_volume(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a label volume, choosing the reader by extension (see ``VOLUME_SUFFIXES``).

    Returns
    -------
    volume : (nx, ny, nz) int array
    affine : (4, 4) float array, voxel indices to world millimetres (frame: module docstring)
    """
    path = Path(path)
    name = path.name.lower()
    if name.endswith((".nii", ".nii.gz")):
        return read_nifti(path)
    if name.endswith((".nrrd", ".nhdr")):
        return read_nrrd(path)
    if name.endswith((".mha", ".mhd")):
        return read_metaimage(path)
    raise InputError(f"{path}: not a label-volume file, expected one of {', '.join(VOLUME_SUFFIXES)}")


def enclosed_volume(points: np.ndarray, triangles: np.ndarray) -> float:
    """Signed volume enclosed by a closed triangle mesh (divergence theorem), >0 if outward."""
    p = points[triangles]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


def _centroid(points, triangles) -> np.ndarray:
    """Centroid of the solid enclosed by a closed, outward-oriented triangle mesh."""
    p = points[triangles]
    w = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2]))
    return (w[:, None] * p.sum(axis=1)).sum(axis=0) / (4.0 * w.sum())


def taubin_smooth(points, triangles, iterations: int = 30, lam: float = 0.5, mu: float = -0.53):
    """Taubin lambda/mu smoothing with the uniform (umbrella) Laplacian.

    Parameters
    ----------
    points : (n, 3) float array
    triangles : (m, 3) int array
    iterations : int
        Number of lambda/mu pairs.

    Returns
    -------
    (n, 3) float array
    """
    n = len(points)
    i = triangles[:, [0, 1, 2, 1, 2, 0]].ravel()
    j = triangles[:, [1, 2, 0, 0, 1, 2]].ravel()
    adj = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    adj.data[:] = 1.0
    degree = np.asarray(adj.sum(axis=1)).ravel()
    walk = sp.diags(1.0 / np.maximum(degree, 1)) @ adj
    x = np.array(points, dtype=np.float64)
    for _ in range(iterations):
        x += lam * (walk @ x - x)
        x += mu * (walk @ x - x)
    return x


def label_surface(volume, affine, label=None, largest: bool = True, iterations: int = 30,
                  name: str = "the volume") -> LabelSurface:
    """Closed, smoothed outer surface of one label of a label volume.

    The binary mask of ``label`` (6-connected components; enclosed cavities
    filled) is padded by one voxel and meshed by marching cubes at 0.5, the
    vertices are mapped through ``affine``, the winding is made outward
    (skimage's index-space winding combined with the sign of
    ``det(affine[:3, :3])``: triangles are flipped whenever the enclosed volume
    by the divergence theorem comes out negative), the voxel staircase is removed by Taubin smoothing and the
    surface rescaled about its centroid so that it encloses the voxel-count
    volume ``n_voxels * |det(affine[:3, :3])|``.

    Parameters
    ----------
    volume : (nx, ny, nz) int array
    affine : (4, 4) float array
        Voxel indices to world millimetres.
    label : int or None
        The organ's label; by default the only non-zero label.
    largest : bool
        Keep only the largest connected component; if False, several
        components raise InputError.
    iterations : int
        Taubin lambda/mu pairs.
    name : str
        The source, for messages.

    Returns
    -------
    LabelSurface
        Counter-clockwise seen from outside, in the world frame of ``affine``.
    """
    from skimage.measure import marching_cubes

    volume = np.asarray(volume)
    affine = np.asarray(affine, dtype=np.float64)
    if volume.ndim != 3 or affine.shape != (4, 4):
        raise InputError(f"{name}: expected a 3D volume and a 4x4 affine, got {volume.shape} and {affine.shape}")
    present = np.unique(volume)
    present = [int(v) for v in present if v != 0]
    if not present:
        raise InputError(f"{name}: the label volume is empty (no non-zero voxel)")
    if label is None:
        if len(present) > 1:
            raise InputError(f"{name}: has several labels {_list(present)}; choose one with --label")
        label = present[0]
    elif int(label) not in present:
        raise InputError(f"{name}: label {label} is absent; labels present are {_list(present)}")
    mask = volume == label
    components, count = ndi.label(mask)
    if count > 1:
        sizes = np.bincount(components.ravel())[1:]
        order = np.argsort(sizes)[::-1]
        listed = _list([int(s) for s in sizes[order]])
        if not largest:
            raise InputError(f"{name}: label {label} has {count} separate components of {listed} voxels; "
                             "pass --largest (largest=True) to keep the largest, or clean the segmentation")
        log.warning("%s: label %d has %d components (%s voxels); keeping the largest", name, label, count, listed)
        mask = components == order[0] + 1
    filled = ndi.binary_fill_holes(mask)
    if filled.sum() > mask.sum():
        log.info("%s: filled %d voxels of enclosed cavities", name, int(filled.sum() - mask.sum()))
    mask = filled
    n_voxels = int(mask.sum())
    lo = np.array([np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != d)))[[0, -1]]
                   for d in range(3)])
    box = tuple(slice(a, b + 1) for a, b in lo)
    spacing = np.linalg.norm(affine[:3, :3], axis=0)
    if spacing.max() > ANISOTROPY * spacing.min():
        # Thick slices: a staircase of slice-high steps that smoothing cannot remove.
        # Interpolate the shape between slices instead (signed distances, resampled to the
        # in-plane spacing) and mesh its zero level.
        padded, step = _isotropic_distance(np.pad(mask[box], 2), spacing)
        verts, faces, _, _ = marching_cubes(padded, level=0.0, allow_degenerate=False)
        verts = verts * step - 2.0 + lo[:, 0]
        log.info("%s: voxels of %s mm resampled by shape-based interpolation", name,
                 " x ".join(f"{v:.3g}" for v in spacing))
    else:
        padded = np.pad(mask[box], 1).astype(np.float32)
        verts, faces, _, _ = marching_cubes(padded, level=0.5, allow_degenerate=False)
        verts = verts - 1.0 + lo[:, 0]
    points = verts @ affine[:3, :3].T + affine[:3, 3]
    faces = faces.astype(np.int64)
    if enclosed_volume(points, faces) < 0:  # index-space winding combined with det(affine)
        faces = faces[:, ::-1].copy()
        log.debug("%s: flipped triangle winding (affine determinant %.3g)", name, np.linalg.det(affine[:3, :3]))
    points = taubin_smooth(points, faces, iterations)
    target = n_voxels * abs(np.linalg.det(affine[:3, :3]))
    current = enclosed_volume(points, faces)
    if current <= 0:
        raise InputError(f"{name}: label {label} gives a degenerate surface (enclosed volume {current:.3g})")
    centre = _centroid(points, faces)
    points = centre + (points - centre) * (target / current) ** (1.0 / 3.0)
    log.info("%s: label %d -> %d vertices, %d triangles, %.1f mm^3 (%d voxels)", name, label,
             len(points), len(faces), target, n_voxels)
    return LabelSurface(points, faces)


def _isotropic_distance(mask: np.ndarray, spacing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (mm, negative inside) of ``mask``, resampled to its finest spacing.

    Returns the field on the new grid and ``step`` (3,): the old voxel index of new index
    ``i`` along each axis is ``i * step``.
    """
    inside = mask.astype(bool)
    distance = (ndi.distance_transform_edt(~inside, sampling=spacing)
                - ndi.distance_transform_edt(inside, sampling=spacing))
    step = spacing.min() / spacing
    field = distance.astype(np.float32)
    # Trilinear on a tensor grid is linear along one axis after the other (and needs no
    # coordinate arrays the size of the output).
    for axis, (n, st) in enumerate(zip(mask.shape, step)):
        if st == 1.0:
            continue
        x = np.minimum(np.arange(0.0, n - 1 + 1e-9, st), n - 1)
        low = np.minimum(np.floor(x).astype(np.int64), n - 2)
        shape = [1, 1, 1]
        shape[axis] = len(x)
        w = (x - low).astype(np.float32).reshape(shape)
        field = (1 - w) * np.take(field, low, axis=axis) + w * np.take(field, low + 1, axis=axis)
    return field, step


def _list(values, limit: int = 10) -> str:
    text = ", ".join(str(v) for v in values[:limit])
    return text + (f", ... ({len(values)} in all)" if len(values) > limit else "")


def read_label_surface(path, label=None, largest: bool = True, iterations: int = 30) -> LabelSurface:
    """Read a label volume and return the surface of ``label`` (see :func:`label_surface`)."""
    volume, affine = read_volume(path)
    return label_surface(volume, affine, label=label, largest=largest, iterations=iterations, name=str(path))
