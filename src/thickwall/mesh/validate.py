"""Refuse triangle surfaces no organ can come from: non-manifold or badly tangled ones.

A surface read from a file is fitted through its points, so a broken surface would not
stop the pipeline; it would silently give the wrong organ (two sheets glued along an
edge, a surface folded through itself). :func:`check_surface` names the defect instead:

* edges shared by more than two triangles;
* edges whose two triangles disagree on the orientation (a non-orientable surface,
  or triangles flipped by a broken exporter);
* pinched vertices: a vertex inside the surface (no boundary edge at it) where two or
  more separate fans of triangles meet, as where two closed sheets touch at one point.
  At a boundary vertex this is allowed (the two rims of a gut segment, or a hole and a
  rim, may touch): :func:`thickwall.mesh.repair.split_boundary_pinches` splits it;
* pairs of triangles that cross each other (:func:`thickwall.mesh.intersect.self_intersections`),
  when more than ``MAX_CROSSING_SHARE`` of the triangles take part: a surface that tangled
  is not one organ's. Segmentation tools and atlases write surfaces that cross themselves in
  a few places; those are returned, for :func:`thickwall.mesh.repair.remove_crossings`.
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

__all__ = ["SurfaceDefects", "surface_defects", "corner_fans", "check_surface", "crossing_places",
           "MAX_CROSSING_SHARE"]

#: Surfaces where more than this share of the triangles cross others are refused.
MAX_CROSSING_SHARE = 0.01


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


def corner_fans(triangles: np.ndarray, n_vertices: int | None = None):
    """Fans of triangles around each vertex: a label per triangle corner.

    Corners ``3 i + k`` (corner ``k`` of triangle ``i``) at one vertex share a label when the
    triangles are linked, around that vertex, through edges used by exactly two triangles.

    Returns
    -------
    fan : (3 m,) int array
    edges : (e, 2) int array
        Each edge once, as (smaller, larger) vertex.
    counts : (e,) int array
        Triangles on each edge.
    misoriented : (e,) bool array
        Two-triangle edges that both triangles run in the same direction.
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = int(t.max()) + 1 if n_vertices is None else int(n_vertices)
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
    # edges with two triangles: link the corners at each of their two vertices
    a, b = order[group_start[counts == 2]], order[group_start[counts == 2] + 1]
    same = start[a] == start[b]
    misoriented = np.zeros(len(edges), dtype=bool)
    misoriented[np.flatnonzero(counts == 2)[same]] = True
    link_a = np.where(same, c_start[b], c_end[b])      # corner of b at start[a]
    link_b = np.where(same, c_end[b], c_start[b])      # corner of b at end[a]
    rows, cols = np.r_[c_start[a], c_end[a]], np.r_[link_a, link_b]
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * len(t),) * 2)
    return connected_components(graph, directed=False)[1], edges, counts, misoriented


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
    n = int(t.max()) + 1 if n_vertices is None and len(t) else int(n_vertices or 0)
    empty = np.empty((0, 2), dtype=np.int64)
    if len(t) == 0:
        return SurfaceDefects(empty, empty, np.empty(0, dtype=np.int64))
    fan, edges, counts, misoriented = corner_fans(t, n)
    vertex_fans = np.unique(t.ravel() * (int(fan.max()) + 1) + fan) // (int(fan.max()) + 1)
    fans = np.bincount(vertex_fans, minlength=n)
    irregular = np.zeros(n, dtype=bool)                 # on a boundary or non-manifold edge
    irregular[edges[counts != 2].ravel()] = True
    pinched = np.flatnonzero((fans > 1) & ~irregular)
    return SurfaceDefects(edges[counts > 2], edges[misoriented], pinched)


def _near(points: np.ndarray, count: int) -> str:
    """``"(near (x, y, z))"``, or ``"(the first near ...)"`` when there are several."""
    centre = ", ".join(f"{c:.4g}" for c in points.mean(axis=0))
    return f"({'near' if count == 1 else 'the first near'} ({centre}))"


def crossing_places(points: np.ndarray, triangles: np.ndarray, pairs: np.ndarray) -> list[np.ndarray]:
    """Centres (3,) of the places where a surface crosses itself, the most triangles first.

    A place is a group of crossing triangles linked by the crossings and by shared vertices.
    """
    points, triangles, pairs = np.asarray(points), np.asarray(triangles), np.asarray(pairs).reshape(-1, 2)
    if len(pairs) == 0:
        return []
    bad = np.unique(pairs)
    index = {int(k): i for i, k in enumerate(bad)}
    rows = [index[int(a)] for a in pairs[:, 0]]
    cols = [index[int(b)] for b in pairs[:, 1]]
    # triangles sharing a vertex: link each to the first crossing triangle at that vertex
    corners = triangles[bad].ravel()
    owner = np.repeat(np.arange(len(bad)), 3)
    order = np.argsort(corners, kind="stable")
    first = np.r_[True, corners[order][1:] != corners[order][:-1]]
    head = owner[order][np.maximum.accumulate(np.where(first, np.arange(len(order)), 0))]
    rows += owner[order].tolist()
    cols += head.tolist()
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(bad),) * 2)
    label = connected_components(graph, directed=False)[1]
    groups = sorted((bad[label == k] for k in np.unique(label)), key=len, reverse=True)
    return [points[triangles[g]].reshape(-1, 3).mean(axis=0) for g in groups]


def check_surface(surface: TriangleSurface, max_crossing_share: float = MAX_CROSSING_SHARE) -> np.ndarray:
    """Raise GeometryError if ``surface`` is not a manifold or too tangled to be one organ.

    Parameters
    ----------
    surface : TriangleSurface
    max_crossing_share : float
        Largest share of the triangles that may cross others.

    Returns
    -------
    (k, 2) int array
        The pairs of triangles that cross (a few, or none), as
        :func:`thickwall.mesh.intersect.self_intersections` gives them.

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
    share = len(np.unique(crossing)) / max(len(triangles), 1)
    if share > max_crossing_share:
        pairs = f"{len(crossing)} pair{'' if len(crossing) == 1 else 's'} of triangles cross"
        places = crossing_places(points, triangles, crossing)
        where = ", ".join("(" + ", ".join(f"{c:.4g}" for c in p) + ")" for p in places[:3])
        raise GeometryError(f"the surface intersects itself too much to be one organ: {pairs} "
                            f"({100 * share:.2g} % of its triangles, over {100 * max_crossing_share:g} %) in "
                            f"{len(places)} place{'' if len(places) == 1 else 's'}, around {where}; "
                            "repair the mesh before fitting it")
    log.debug("surface checked: %d triangles, manifold, %d crossing pairs", len(triangles), len(crossing))
    return crossing
