"""Input readers: point clouds, triangle surfaces and label volumes.

:func:`read` picks the reader from the file extension (case-insensitive,
``.nii.gz`` included):

* ``.xyz .txt .csv .npy`` and vertex-only ``.ply``: :class:`~thickwall.mesh.Cloud` (:mod:`.points`);
* ``.stl .ply .obj .off .vtp .vtu .vtk``: :class:`~thickwall.mesh.TriangleSurface` (:mod:`.surfaces`);
* ``.nii .nii.gz .nrrd .nhdr .mha .mhd`` label volumes: the organ's closed,
  smoothed :class:`~thickwall.mesh.TriangleSurface` (:mod:`.volumes`).

Thickness maps (``--thickness-map``) are read by :func:`read_thickness_map`
(:mod:`.thickness_map`).

Every failure (missing, empty, truncated or malformed file, unknown extension,
bad label) raises :class:`thickwall.errors.InputError` with one sentence that
names the file.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..mesh import Cloud, TriangleSurface
from .points import POINT_SUFFIXES, ply_has_faces, read_ply_points, read_points
from .surfaces import SURFACE_SUFFIXES, read_ply_surface, read_surface
from .thickness_map import MAP_SUFFIXES, ThicknessMap, read_thickness_map
from .volumes import VOLUME_SUFFIXES, label_surface, read_label_surface, read_volume

__all__ = ["read", "SUPPORTED_SUFFIXES", "read_points", "read_surface", "read_volume",
           "label_surface", "read_label_surface", "read_thickness_map", "ThicknessMap", "MAP_SUFFIXES"]

SUPPORTED_SUFFIXES = tuple(dict.fromkeys(POINT_SUFFIXES + SURFACE_SUFFIXES + VOLUME_SUFFIXES))


def _suffix(path: Path) -> str:
    name = path.name.lower()
    return ".nii.gz" if name.endswith(".nii.gz") else path.suffix.lower()


def read(path, label: int | None = None, largest: bool = True) -> Cloud | TriangleSurface:
    """Read a point cloud, a surface or a label volume, by extension.

    Parameters
    ----------
    path : str or Path
    label : int or None
        For label volumes only: the organ's label (default: the only non-zero one).
    largest : bool
        For label volumes only: keep the largest connected component
        (otherwise several components are an error).

    Returns
    -------
    Cloud or TriangleSurface
        A Cloud for point files and vertex-only PLY; a TriangleSurface for
        meshes and label volumes (the organ's closed, smoothed surface).

    Raises
    ------
    InputError
        Unknown extension, or a file that is missing or not what its extension says.
    """
    path = Path(path)
    suffix = _suffix(path)
    if suffix not in SUPPORTED_SUFFIXES:
        raise InputError(f"{path}: unknown file type {suffix or '(no extension)'!r}, "
                         f"expected one of {', '.join(SUPPORTED_SUFFIXES)}")
    if label is not None and suffix not in VOLUME_SUFFIXES:
        raise InputError(f"{path}: a label can only be chosen for label volumes "
                         f"({', '.join(VOLUME_SUFFIXES)})")
    if suffix in VOLUME_SUFFIXES:
        return read_label_surface(path, label=label, largest=largest)
    if suffix == ".ply":
        return read_ply_surface(path) if ply_has_faces(path) else read_ply_points(path)
    if suffix in POINT_SUFFIXES:
        return read_points(path)
    return read_surface(path)
