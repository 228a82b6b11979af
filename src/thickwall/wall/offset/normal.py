"""The naive offset: every node moved inwards along its normal. Kept as the baseline."""

from __future__ import annotations

import numpy as np

from ...mesh import QuadSurface
from .common import inner_normals

__all__ = ["offset_normal"]


def offset_normal(outer: QuadSurface, thickness: np.ndarray) -> QuadSurface:
    """Inner surface ``p - t n`` node by node.

    Parameters
    ----------
    outer : QuadSurface
    thickness : (n,) float array
        Wanted wall thickness at each node (mm).

    Returns
    -------
    QuadSurface
        Same quads; where the curvature radius is below the thickness its quads fold over.
    """
    points = outer.points - thickness[:, None] * outer.normals
    return outer.with_points(points, inner_normals(points, outer.quads, outer.normals))
