"""The paper's first method: offset the B-spline by sampling, moving and refitting.

Sample the surface uniformly, move each sample inwards along its normal by ``t / L``,
refit a closed B-spline with the same control net to the moved samples, and repeat
``L`` times. Where the curvature radius is below the thickness the moved samples
cross each other and the refitted surface folds: the self-intersections of the
paper's Figure 3.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ...surface.bspline import BSplineSurface
from ...errors import GeometryError
from ...surface.fit import dense_grid, fit_parameters
from ...mesh import QuadSurface
from .common import inner_normals

__all__ = ["offset_bspline"]


def offset_bspline(outer: QuadSurface, thickness: np.ndarray, surface: BSplineSurface,
                   layers: int = 1, density: int = 3) -> tuple[QuadSurface, BSplineSurface]:
    """Inner surface by ``layers`` successive B-spline offsets of ``thickness / layers``.

    Parameters
    ----------
    outer : QuadSurface
        Sampled from ``surface`` (``outer.uv`` is required).
    thickness : (n,) float array
        Wanted thickness at each node of ``outer`` (mm).
    surface : BSplineSurface
    layers : int
    density : int
        Samples per control point and direction.

    Returns
    -------
    inner : QuadSurface
    inner_surface : BSplineSurface
    """
    if outer.uv is None:
        raise GeometryError("the B-spline offset needs the (u, v) of the outer nodes")
    grid = dense_grid(surface, density * surface.n_u, density * surface.n_v)
    # Thickness at the samples: that of the nearest outer node.
    near = cKDTree(outer.points).query(surface.evaluate(grid[:, 0], grid[:, 1]))[1]
    step = thickness[near] / layers
    current = surface
    for _ in range(layers):
        moved = current.evaluate(grid[:, 0], grid[:, 1]) - step[:, None] * current.normals(grid[:, 0], grid[:, 1])
        current = fit_parameters(moved, grid, surface.n_u, surface.n_v, surface.topology)
    points = current.evaluate(outer.uv[:, 0], outer.uv[:, 1])
    return outer.with_points(points, inner_normals(points, outer.quads, outer.normals)), current
