"""Flat wall ends at the cut rims of an open outer surface.

Where an organ is cut, the wall must end in rim faces across the wall: the inner node
under each rim node should lie in the plane through the rim node spanned by the rim's
direction and the outer normal (the rim's ruled surface), not bent over towards or away
from the cut. An offset moves each inner node freely; this puts each rim column back
into its plane, keeping its depth along the normal and its position along the rim.
"""

from __future__ import annotations

import numpy as np

from ...mesh import QuadSurface
from ...mesh.topology import quad_boundary_edges

__all__ = ["flatten_rims"]


def flatten_rims(outer: QuadSurface, inner: QuadSurface) -> QuadSurface:
    """``inner`` with the node under each rim node moved into that rim column's plane.

    The plane at rim node ``k`` holds the outer point, the outer normal ``n`` and the
    rim direction ``t`` (from its two rim neighbours); the inner node loses its
    component along ``t x n`` (across the rim, tangent to the surface), so its depth
    along ``n`` is unchanged. Nodes where two rims touch are left as they are.

    Parameters
    ----------
    outer, inner : QuadSurface
        Same quads.

    Returns
    -------
    QuadSurface
        ``inner`` itself when the surface has no rim.
    """
    rim = quad_boundary_edges(outer.quads)
    if len(rim) == 0:
        return inner
    n_nodes = len(outer.points)
    o, x = outer.points, np.array(inner.points)
    degree = np.bincount(rim.ravel(), minlength=n_nodes)
    tangent = np.zeros((n_nodes, 3))
    step = o[rim[:, 1]] - o[rim[:, 0]]
    np.add.at(tangent, rim[:, 0], step)
    np.add.at(tangent, rim[:, 1], step)
    nodes = np.flatnonzero(degree == 2)
    across = np.cross(tangent[nodes], outer.normals[nodes])
    length = np.linalg.norm(across, axis=1)
    ok = length > 1e-12
    nodes, across = nodes[ok], across[ok] / length[ok, None]
    offset = x[nodes] - o[nodes]
    x[nodes] -= np.einsum("kd,kd->k", offset, across)[:, None] * across
    return inner.with_points(x, inner.normals)
