"""A thickness that varies over the organ: a map of point thicknesses carried onto the outer nodes.

The map (``--thickness-map``, :mod:`thickwall.io.thickness_map`) gives a thickness at
scattered points near the organ's surface. Each outer node takes the value of a local
linear fit to its ``NEIGHBOURS`` nearest map points (moving least squares: weights
``exp(-(r / h)^2)`` with ``h`` the distance to the middle neighbour; a ridge of 1e-6 of
the system's trace on the slope keeps the fit defined when the neighbours lie on a
plane, as map points on a surface do), clipped to the range of those neighbours so that
it never overshoots the data. A linear field is reproduced (to about 1e-6 of its range).

Then a gradient limit: the thickness may change by at most ``gradient`` mm per mm along
the outer surface, ``t_i <= t_j + gradient * d_ij`` for every pair of nodes at graph
distance ``d_ij`` (the lower envelope of cones of that slope over the nodes, by one
Dijkstra search from a virtual source joined to node ``j`` at length ``t_j / gradient``).
It only lowers a node, so no wall is thicker than the map asks, and a step in the map
becomes a ramp the inner surface can follow.

Nodes farther than ``reach`` from every map point are not covered by the map: an
:class:`~thickwall.errors.InputError` names how many and where.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from ..errors import InputError
from ..mesh import QuadSurface

log = logging.getLogger(__name__)

__all__ = ["MappedThickness", "map_thickness", "limit_gradient", "interpolate", "NEIGHBOURS", "GRADIENT_LIMIT",
           "REACH_SPACINGS"]

#: Map points in each node's local fit.
NEIGHBOURS = 16
#: Steepest change of thickness along the surface (mm per mm) by default.
GRADIENT_LIMIT = 0.25
#: Default reach: this many times the map's typical point spacing (and at least two quad edges).
REACH_SPACINGS = 3.0


@dataclass(frozen=True)
class MappedThickness:
    """The map carried onto the outer nodes.

    Attributes
    ----------
    target : (n,) float array
        Thickness per outer node after the gradient limit (mm).
    interpolated : (n,) float array
        Before the limit (mm).
    distance : (n,) float array
        Distance of each node to its nearest map point (mm).
    reach : float
        Largest distance allowed (mm).
    gradient : float
    """

    target: np.ndarray
    interpolated: np.ndarray
    distance: np.ndarray
    reach: float
    gradient: float

    def summary(self) -> dict:
        lowered = self.target < self.interpolated * (1 - 1e-9)
        return {"min_mm": float(self.target.min()), "max_mm": float(self.target.max()),
                "mean_mm": float(self.target.mean()), "gradient_limit": self.gradient,
                "nodes_lowered_by_gradient_limit": int(lowered.sum()),
                "largest_lowering_mm": float(np.max(self.interpolated - self.target)),
                "reach_mm": self.reach, "farthest_node_from_map_mm": float(self.distance.max())}


def interpolate(points: np.ndarray, values: np.ndarray, queries: np.ndarray,
                neighbours: int = NEIGHBOURS) -> tuple[np.ndarray, np.ndarray]:
    """Moving-least-squares linear fit of ``values`` at ``points``, evaluated at ``queries``.

    Parameters
    ----------
    points : (k, 3) float array
    values : (k,) float array
    queries : (n, 3) float array

    Returns
    -------
    value : (n,) float array
        Within the range of each query's neighbours.
    distance : (n,) float array
        To the nearest of ``points``.
    """
    k = int(min(neighbours, len(points)))
    distance, near = cKDTree(points).query(queries, k=k, workers=-1)
    distance, near = distance.reshape(len(queries), k), near.reshape(len(queries), k)
    h = np.maximum(distance[:, k // 2], 1e-9 * (1.0 + np.abs(queries).max()))
    w = np.exp(-((distance / h[:, None]) ** 2))
    dx = points[near] - queries[:, None, :]
    scale = h[:, None, None]
    basis = np.concatenate([np.ones((len(queries), k, 1)), dx / scale], axis=2)   # (n, k, 4)
    normal = np.einsum("nk,nki,nkj->nij", w, basis, basis)
    rhs = np.einsum("nk,nki,nk->ni", w, basis, values[near])
    ridge = 1e-6 * np.einsum("nii->n", normal)[:, None, None] * np.diag([0.0, 1.0, 1.0, 1.0])[None]
    coefficients = np.linalg.solve(normal + ridge, rhs[..., None])[..., 0]
    neighbour_values = values[near]
    value = np.clip(coefficients[:, 0], neighbour_values.min(axis=1), neighbour_values.max(axis=1))
    return value, distance[:, 0]


def limit_gradient(outer: QuadSurface, thickness: np.ndarray, gradient: float = GRADIENT_LIMIT) -> np.ndarray:
    """Lower ``thickness`` (n,) so that it changes by at most ``gradient`` mm per mm along the quad edges."""
    if not np.isfinite(gradient) or gradient <= 0:
        raise InputError(f"the thickness gradient limit must be a positive slope, got {gradient}")
    n = len(thickness)
    e = outer.edges()
    length = np.linalg.norm(outer.points[e[:, 0]] - outer.points[e[:, 1]], axis=1)
    rows = np.concatenate([e[:, 0], e[:, 1], np.full(n, n)])
    cols = np.concatenate([e[:, 1], e[:, 0], np.arange(n)])
    weights = np.concatenate([length, length, thickness / gradient])
    graph = sp.csr_matrix((np.maximum(weights, 1e-300), (rows, cols)), shape=(n + 1, n + 1))
    reach = dijkstra(graph, directed=True, indices=n)[:n]
    return np.minimum(thickness, gradient * reach)


def map_thickness(outer: QuadSurface, points: np.ndarray, values: np.ndarray, reach: float | None = None,
                  gradient: float = GRADIENT_LIMIT, source: str = "the thickness map") -> MappedThickness:
    """Thickness per outer node from a map of point thicknesses.

    Parameters
    ----------
    outer : QuadSurface
    points : (k, 3) float array
        Map points (mm).
    values : (k,) float array
        Positive thickness at each (mm).
    reach : float, optional
        Nodes farther than this from every map point are not covered; default
        ``REACH_SPACINGS`` times the median distance between neighbouring map points,
        and at least two median quad edges.
    gradient : float
        Steepest change of thickness along the surface (mm per mm).
    source : str
        Names the map in messages.

    Returns
    -------
    MappedThickness

    Raises
    ------
    InputError
        Where the map does not cover the organ, or for a bad ``reach`` or ``gradient``.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    values = np.asarray(values, dtype=float).ravel()
    if len(points) != len(values) or not len(points):
        raise InputError(f"{source}: needs one thickness per point, got {len(values)} for {len(points)} points")
    if not np.all(values > 0) or not np.all(np.isfinite(values)):
        raise InputError(f"{source}: every thickness must be a positive number of mm")
    # Points given twice (or more) count once, with their mean thickness.
    points, inverse = np.unique(points, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    values = np.bincount(inverse, values) / np.bincount(inverse)
    if reach is None:
        e = outer.edges()
        edge = float(np.median(np.linalg.norm(outer.points[e[:, 0]] - outer.points[e[:, 1]], axis=1)))
        spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1])) if len(points) > 1 else 0.0
        reach = max(REACH_SPACINGS * spacing, 2.0 * edge)
    if not np.isfinite(reach) or reach <= 0:
        raise InputError(f"the thickness map's reach must be a positive length in mm, got {reach}")
    interpolated, distance = interpolate(points, values, outer.points)
    far = distance > reach
    if far.any():
        worst = int(np.argmax(distance))
        where = ", ".join(f"{c:.0f}" for c in outer.points[far].mean(axis=0))
        raise InputError(f"{source} does not cover the organ: {int(far.sum())} of {len(far)} outer nodes "
                         f"({100 * far.mean():.1f} %, around ({where}) mm) are farther than {reach:.3g} mm from "
                         f"every map point (the farthest {distance[worst]:.3g} mm)")
    target = limit_gradient(outer, interpolated, gradient)
    lowered = int(np.sum(target < interpolated * (1 - 1e-9)))
    if lowered:
        log.info("thickness gradient limit (%g mm/mm) lowered %d nodes by up to %.3g mm", gradient, lowered,
                 float(np.max(interpolated - target)))
    return MappedThickness(target, interpolated, distance, float(reach), float(gradient))
