"""``--scale``: coordinates multiplied before anything else, for files not in millimetres.

Surfaces from segmentation tools are often in voxel units (GCA-Models: ``0.8,0.8,1``), and
some exporters write metres (``1000``). One factor scales all three axes, three scale each
axis. A factor may be negative (a mirror, e.g. ``-1,1,1`` between LPS and RAS frames); when
the product of the three is negative the triangles are re-wound and cloud normals mapped by
the inverse transpose, so that the surface still faces outward. Label volumes have their
affine scaled, so the voxel-count volume and the outward winding follow by themselves.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..mesh import Cloud, TriangleSurface

__all__ = ["parse_scale", "scale_data", "scale_affine"]


def parse_scale(value) -> np.ndarray | None:
    """``S`` or ``SX,SY,SZ`` (text, number or sequence) as a (3,) float array; ``None`` stays ``None``.

    Raises
    ------
    InputError
        Unless there are 1 or 3 finite, non-zero numbers.
    """
    if value is None:
        return None
    if isinstance(value, str):
        parts = [p for p in value.replace(";", ",").replace(" ", ",").split(",") if p]
        try:
            factors = np.array([float(p) for p in parts], dtype=np.float64)
        except ValueError as err:
            raise InputError(f"--scale must be S or SX,SY,SZ (numbers), got {value!r}") from err
    else:
        factors = np.atleast_1d(np.asarray(value, dtype=np.float64)).ravel()
    if factors.size not in (1, 3):
        raise InputError(f"--scale takes 1 or 3 factors (S or SX,SY,SZ), got {factors.size}")
    if not np.all(np.isfinite(factors)) or np.any(factors == 0):
        raise InputError(f"--scale factors must be finite and non-zero, got {', '.join(f'{f:g}' for f in factors)}")
    return np.broadcast_to(factors, (3,)).copy()


def scale_data(data, scale):
    """A Cloud or TriangleSurface (of the same class) with coordinates times ``scale`` (3,)."""
    if scale is None or np.all(scale == 1):
        return data
    scale = np.asarray(scale, dtype=np.float64)
    points = np.asarray(data.points) * scale
    if isinstance(data, Cloud):
        normals = None
        if data.normals is not None:
            normals = np.asarray(data.normals) / scale
            normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        return Cloud(points, normals)
    if isinstance(data, TriangleSurface):
        triangles = np.asarray(data.triangles)
        if np.prod(scale) < 0:
            triangles = triangles[:, ::-1]
        return type(data)(points, np.ascontiguousarray(triangles))
    raise InputError(f"cannot scale a {type(data).__name__}")


def scale_affine(affine, scale) -> np.ndarray:
    """``diag(scale, 1) @ affine``: world coordinates of a volume times ``scale``."""
    affine = np.asarray(affine, dtype=np.float64)
    if scale is None:
        return affine
    return np.diag(np.r_[np.asarray(scale, dtype=np.float64), 1.0]) @ affine
