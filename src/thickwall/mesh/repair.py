"""Small repairs of input surfaces that a segmentation's mesh often needs.

A surface exported from a segmentation may miss a triangle or two: a hole of a few
edges, which makes a closed organ look open, or a segment cut at one end look cut at
both. Such holes are closed here by a fan around their centroid, before the topology
is read from the boundaries that remain.
"""

from __future__ import annotations

import logging

import numpy as np

from .types import TriangleSurface
from .topology import boundary_components, boundary_edges

log = logging.getLogger(__name__)

__all__ = ["fill_small_holes", "HOLE_EDGES", "HOLE_SHARE"]

#: A boundary loop of at most this many edges ...
HOLE_EDGES = 8
#: ... whose extent is below this share of the organ's is a hole, not a cut end.
HOLE_SHARE = 0.1


def fill_small_holes(surface: TriangleSurface, max_edges: int | None = HOLE_EDGES,
                     max_share: float | None = HOLE_SHARE) -> tuple[TriangleSurface, int]:
    """Close the boundary loops of at most ``max_edges`` edges and ``max_share`` of the organ's extent.

    Parameters
    ----------
    surface : TriangleSurface
        Consistently oriented, its boundary vertices on two boundary edges each.
    max_edges : int or None
    max_share : float or None
        Largest extent of a hole (along any axis) over the organ's largest extent.
        ``None`` for either: no limit (every loop is closed, a cut end by a fan cap).

    Returns
    -------
    surface : TriangleSurface
        With one new vertex (the centroid of its loop) and a fan of triangles per hole,
        oriented as the triangles around it; the input itself when there is no hole.
    holes : int
        Number of holes closed.
    """
    points = np.asarray(surface.points, dtype=np.float64)
    triangles = np.asarray(surface.triangles, dtype=np.int64)
    n = len(points)
    boundary = boundary_edges(triangles)
    size = float(np.ptp(points, axis=0).max())
    new_points, new_triangles = [], []
    # A hole's loop may pass through a vertex where it touches another loop (left out of
    # the components): its edges are those with an end in the component.
    for piece in boundary_components(triangles, n, min_vertices=1):
        edges = boundary[np.isin(boundary, piece).any(axis=1)]
        loop = np.unique(edges)
        closed = (len(edges) == len(loop) and np.array_equal(np.sort(edges[:, 0]), loop)
                  and np.array_equal(np.sort(edges[:, 1]), loop))
        if (not closed or (max_edges is not None and len(edges) > max_edges)
                or (max_share is not None and np.ptp(points[loop], axis=0).max() > max_share * size)):
            continue
        centre = n + len(new_points)
        new_points.append(points[loop].mean(axis=0))
        # The boundary edge a -> b is used once by its triangle; the fan runs it b -> a.
        new_triangles.append(np.stack([edges[:, 1], edges[:, 0], np.full(len(edges), centre)], axis=1))
    if not new_points:
        return surface, 0
    log.warning("closed %d hole%s of the surface (at most %d edges each)", len(new_points),
                "" if len(new_points) == 1 else "s", max(len(t) for t in new_triangles))
    return (TriangleSurface(np.concatenate([points, np.array(new_points)]),
                            np.concatenate([triangles, *new_triangles])), len(new_points))
