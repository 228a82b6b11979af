"""Organs cut by the edge of the image: the label surface is left open there.

A CT or MRI scan rarely holds a whole colon: the segmentation stops where the field of
view does, and the organ runs on beyond it. Meshed as it is, the mask's surface would be
closed by a flat face on the image's edge, and the wall would cover that face as if the
organ ended there. Instead, the triangles that marching cubes lays on the edge plane
(half a voxel outside the last slice, where the padding meets the mask) are dropped, so
the organ is open there like a cut surface, and its rim stays on that plane through the
smoothing. The wall is then open at each such cut and names it (``END_k``), as for a
cut triangle surface; ``--topology sphere`` closes the cuts again. An organ that only
touches the edge over a few voxels (under :data:`MIN_CUT_AREA`) is not cut there.
"""

from __future__ import annotations

import numpy as np

__all__ = ["edge_planes", "drop_edge_caps", "pin_to_planes", "PLANE_TOLERANCE", "MIN_CUT_AREA"]

#: Vertices within this many voxels of an edge plane lie on it.
PLANE_TOLERANCE = 0.05
#: An organ cut by the edge of the image has a cross-section there of at least this (mm^2);
#: a smaller patch on the edge (5 x 5 mm) is a touch, and the surface stays closed there.
MIN_CUT_AREA = 25.0


def edge_planes(mask: np.ndarray, affine: np.ndarray | None = None) -> list[tuple[int, float]]:
    """The image edges the mask is cut by: (axis, plane's voxel index coordinate), -0.5 or n - 0.5.

    An edge the mask only touches, over less than :data:`MIN_CUT_AREA` (a few voxels of an
    organ that reaches the edge of the scan by a hair), is no cut: it stays closed.
    """
    spacing = np.ones(3) if affine is None else np.linalg.norm(np.asarray(affine)[:3, :3], axis=0)
    planes = []
    for axis in range(3):
        face = float(np.prod(np.delete(spacing, axis)))
        for index, value in ((0, -0.5), (mask.shape[axis] - 1, mask.shape[axis] - 0.5)):
            if np.count_nonzero(np.take(mask, index, axis=axis)) * face >= MIN_CUT_AREA:
                planes.append((axis, value))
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
