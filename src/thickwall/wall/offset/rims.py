"""Flat wall ends at the cut rims of an open outer surface.

Where an organ is cut, the wall must end in rim faces across the wall: the inner node
under each rim node should lie in the plane through the rim node spanned by the rim's
direction and the outer normal (the rim's ruled surface), not bent over towards or away
from the cut. An offset moves each inner node freely; this puts each rim column back
into its plane, keeping its depth along the normal and its position along the rim, as
far as the cells around it allow: a move that would bring a full-wall cell's scaled
Jacobian below ``MIN_JACOBIAN`` (or below what it had) is halved, then dropped (a ragged
rim keeps a leaning column rather than a folded cell).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ...mesh import QuadSurface
from ...mesh.topology import quad_boundary_edges
from ..quality import scaled_jacobians

__all__ = ["flatten_rims", "MIN_JACOBIAN"]

#: A rim column is moved into its plane only while its cells' scaled Jacobians stay above this.
MIN_JACOBIAN = 0.3
#: A rim whose points spread out of their best plane by less than this share of their
#: spread in it is a planar cut, and its columns are kept in that plane.
PLANAR = 0.05


def flatten_rims(outer: QuadSurface, inner: QuadSurface) -> QuadSurface:
    """``inner`` with the node under each rim node moved into that rim column's plane.

    The plane at rim node ``k`` is the rim's own plane where the rim is planar (a cut;
    ``PLANAR``), else the plane of the outer normal ``n`` and the rim direction ``t``
    (from its two rim neighbours). The inner node loses its offset across that plane,
    and the rest is scaled so that its depth along ``n`` is unchanged. Nodes where two rims touch are left as they are.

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
    # A rim that lies in a plane (a cut): its columns stay in that plane.
    label = connected_components(coo_matrix((np.ones(len(rim)), (rim[:, 0], rim[:, 1])), shape=(n_nodes,) * 2),
                                 directed=False)[1]
    for piece in np.unique(label[nodes]):
        members = nodes[label[nodes] == piece]
        if len(members) < 3:
            continue
        centred = o[members] - o[members].mean(axis=0)
        _, sizes, axes = np.linalg.svd(centred, full_matrices=False)
        if sizes[2] < PLANAR * sizes[0]:
            plane = axes[2] * np.sign(np.einsum("kd,d->k", across[label[nodes] == piece], axes[2]).sum() or 1.0)
            across[label[nodes] == piece] = plane
    length = np.linalg.norm(across, axis=1)
    ok = length > 1e-12
    nodes, across = nodes[ok], across[ok] / length[ok, None]
    offset = x[nodes] - o[nodes]
    in_plane = offset - np.einsum("kd,kd->k", offset, across)[:, None] * across
    # Keep the depth along the outer normal.
    depth, new_depth = (np.einsum("kd,kd->k", v, outer.normals[nodes]) for v in (offset, in_plane))
    scale = np.where(np.abs(new_depth) > 0.5 * np.abs(depth), depth / np.where(new_depth == 0, 1.0, new_depth), 1.0)
    move = in_plane * scale[:, None] - offset
    quads = outer.quads
    touched = np.flatnonzero(np.isin(quads, nodes).any(axis=1))
    cells = np.concatenate([quads[touched], quads[touched] + n_nodes], axis=1)

    def worst(points):
        return scaled_jacobians(np.concatenate([points, o]), cells)

    before = worst(x)
    floor = np.minimum(before, MIN_JACOBIAN)
    share = np.ones(len(nodes))
    for _ in range(3):
        trial = x.copy()
        trial[nodes] += share[:, None] * move
        bad = worst(trial) < floor
        if not bad.any():
            return inner.with_points(trial, inner.normals)
        culprits = np.isin(nodes, quads[touched[bad]])
        share[culprits] *= 0.5 if _ < 1 else 0.0
    trial = x.copy()
    trial[nodes] += share[:, None] * move
    return inner.with_points(trial if not (worst(trial) < floor).any() else x, inner.normals)
