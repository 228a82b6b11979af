"""Organs cut by the edge of the image: the label surface is left open there.

A CT or MRI scan rarely holds a whole colon: the segmentation stops where the field of
view does, and the organ runs on beyond it. Meshed as it is, the mask's surface would be
closed by a flat face on the image's edge, and the wall would cover that face as if the
organ ended there. Instead, the triangles that marching cubes lays on the edge plane
(half a voxel outside the last slice, where the padding meets the mask) are dropped, so
the organ is open there like a cut surface, and its rim stays on that plane through the
smoothing. The wall is then open at each such cut and names it (``END_k``), as for a
cut triangle surface; ``--topology sphere`` closes the cuts again.
"""

from __future__ import annotations

import numpy as np

__all__ = ["edge_planes", "drop_edge_caps", "pin_to_planes", "PLANE_TOLERANCE"]

#: Vertices within this many voxels of an edge plane lie on it.
PLANE_TOLERANCE = 0.05


def edge_planes(mask: np.ndarray) -> list[tuple[int, float]]:
    """The image edges the mask touches: (axis, plane's voxel index coordinate), -0.5 or n - 0.5."""
    planes = []
    for axis in range(3):
        first = np.take(mask, 0, axis=axis)
        last = np.take(mask, mask.shape[axis] - 1, axis=axis)
        if first.any():
            planes.append((axis, -0.5))
        if last.any():
            planes.append((axis, mask.shape[axis] - 0.5))
    return planes


def drop_edge_caps(index_points: np.ndarray, triangles: np.ndarray, planes) -> np.ndarray:
    """``triangles`` without those that lie on an edge plane (all three vertices on it)."""
    cap = np.zeros(len(triangles), bool)
    for axis, value in planes:
        on = np.abs(index_points[:, axis] - value) < PLANE_TOLERANCE
        cap |= on[triangles].all(axis=1)
    return triangles[~cap]


def pin_to_planes(points: np.ndarray, index_points: np.ndarray, affine: np.ndarray, planes) -> np.ndarray:
    """Move the vertices that lay on an edge plane (by ``index_points``, before smoothing) back
    onto it: ``points`` (world mm, smoothed) with those vertices' plane coordinate restored."""
    inverse = np.linalg.inv(affine)
    index = points @ inverse[:3, :3].T + inverse[:3, 3]
    for axis, value in planes:
        on = np.abs(index_points[:, axis] - value) < PLANE_TOLERANCE
        index[on, axis] = value
    return index @ affine[:3, :3].T + affine[:3, 3]
