"""Refuse triangle surfaces no organ can come from: non-manifold or self-intersecting ones.

A surface read from a file is fitted through its points, so a broken surface would not
stop the pipeline; it would silently give the wrong organ (two sheets glued along an
edge, a surface folded through itself). :func:`check_surface` names the defect instead:

* edges shared by more than two triangles;
* edges whose two triangles disagree on the orientation (a non-orientable surface,
  or triangles flipped by a broken exporter);
* pinched vertices: a vertex inside the surface (no boundary edge at it) where two or
  more separate fans of triangles meet, as where two closed sheets touch at one point.
  At a boundary vertex this is allowed: the two rims of a gut segment may touch;
* pairs of triangles that cross each other (:func:`thickwall.mesh.intersect.self_intersections`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import GeometryError
from .intersect import self_intersections
from .types import TriangleSurface

log = logging.getLogger(__name__)

__all__ = ["SurfaceDefects", "surface_defects", "check_surface"]


@dataclass(frozen=True)
class SurfaceDefects:
    """Where a triangle surface is not a manifold.

    Attributes
    ----------
    non_manifold_edges : (k, 2) int array
        Vertex pairs of the edges shared by more than two triangles.
    misoriented_edges : (k, 2) int array
        Edges whose two triangles run along them in the same direction.
    pinched_vertices : (k,) int array
        Vertices with no boundary edge where separate fans of triangles meet.
    """

    non_manifold_edges: np.ndarray
    misoriented_edges: np.ndarray
    pinched_vertices: np.ndarray

    @property
    def ok(self) -> bool:
        return not (len(self.non_manifold_edges) or len(self.misoriented_edges) or len(self.pinched_vertices))

    def describe(self) -> str:
        """The defects in a phrase, e.g. ``"2 edges shared by more than two triangles"``."""
        phrases = ((len(self.non_manifold_edges), "edge", "edges", "shared by more than two triangles"),
                   (len(self.misoriented_edges), "edge", "edges", "between triangles of opposite orientation"),
                   (len(self.pinched_vertices), "pinched vertex", "pinched vertices", "where separate sheets meet"))
        return ", ".join(f"{k} {one if k == 1 else many} {what}" for k, one, many, what in phrases if k)


def surface_defects(triangles: np.ndarray, n_vertices: int | None = None) -> SurfaceDefects:
    """Non-manifold edges, misoriented edges and pinched vertices of a triangle mesh.

    Parameters
    ----------
    triangles : (m, 3) int array
        Without repeated vertices in a triangle.
    n_vertices : int, optional
        Default ``triangles.max() + 1``.

    Returns
    -------
    SurfaceDefects
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = int(t.max()) + 1 if n_vertices is None else int(n_vertices)
    empty = np.empty((0, 2), dtype=np.int64)
    if len(t) == 0:
        return SurfaceDefects(empty, empty, np.empty(0, dtype=np.int64))
    # directed edge k of triangle i runs from corner k to corner k + 1 (corner ids 3 i + k)
    local = np.array([0, 1, 2]), np.array([1, 2, 0])
    start, end = t[:, local[0]].ravel(), t[:, local[1]].ravel()
    c_start = (3 * np.arange(len(t))[:, None] + local[0]).ravel()
    c_end = (3 * np.arange(len(t))[:, None] + local[1]).ravel()
    key = np.minimum(start, end) * n + np.maximum(start, end)
    order = np.argsort(key, kind="stable")
    first = np.r_[True, key[order][1:] != key[order][:-1]]
    group_start = np.flatnonzero(first)
    counts = np.diff(np.r_[group_start, len(order)])
    edge_rows = order[group_start]
    edges = np.stack([np.minimum(start, end), np.maximum(start, end)], axis=1)[edge_rows]
    non_manifold = edges[counts > 2]
    # edges with two triangles: link the corners at each of their two vertices
    a, b = order[group_start[counts == 2]], order[group_start[counts == 2] + 1]
    same = start[a] == start[b]
    misoriented = edges[counts == 2][same]
    link_a = np.where(same, c_start[b], c_end[b])      # corner of b at start[a]
    link_b = np.where(same, c_end[b], c_start[b])      # corner of b at end[a]
    rows, cols = np.r_[c_start[a], c_end[a]], np.r_[link_a, link_b]
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * len(t),) * 2)
    fan = connected_components(graph, directed=False)[1]
    vertex_fans = np.unique(t.ravel() * (int(fan.max()) + 1) + fan) // (int(fan.max()) + 1)
    fans = np.bincount(vertex_fans, minlength=n)
    irregular = np.zeros(n, dtype=bool)                 # on a boundary or non-manifold edge
    irregular[edges[counts != 2].ravel()] = True
    pinched = np.flatnonzero((fans > 1) & ~irregular)
    return SurfaceDefects(non_manifold, misoriented, pinched)


def _near(points: np.ndarray, count: int) -> str:
    """``"(near (x, y, z))"``, or ``"(the first near ...)"`` when there are several."""
    centre = ", ".join(f"{c:.4g}" for c in points.mean(axis=0))
    return f"({'near' if count == 1 else 'the first near'} ({centre}))"


def check_surface(surface: TriangleSurface) -> None:
    """Raise GeometryError if ``surface`` is not a manifold or intersects itself.

    Parameters
    ----------
    surface : TriangleSurface

    Raises
    ------
    GeometryError
        With the number of defective edges, vertices or crossing triangle pairs, and
        where the first one is.
    """
    points, triangles = np.asarray(surface.points), np.asarray(surface.triangles)
    defects = surface_defects(triangles, len(points))
    if not defects.ok:
        found = [x for x in (defects.non_manifold_edges, defects.misoriented_edges, defects.pinched_vertices)
                 if len(x)]
        where = _near(points[np.ravel(found[0][0])], sum(len(x) for x in found))
        raise GeometryError(f"the surface is not a manifold: {defects.describe()} {where}; "
                            "repair the mesh before fitting it")
    crossing = self_intersections(points, triangles)
    if len(crossing):
        pairs = f"{len(crossing)} pair{'' if len(crossing) == 1 else 's'} of triangles cross"
        where = _near(points[triangles[crossing[0]].ravel()], len(crossing))
        raise GeometryError(f"the surface intersects itself: {pairs} {where}; repair the mesh before fitting it")
    log.debug("surface checked: %d triangles, manifold and free of self-intersections", len(triangles))
