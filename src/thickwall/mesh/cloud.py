"""Point-cloud utilities: principal axes, voxel-grid nodes, connected pieces, oriented normals.

The nodes of :func:`graph_nodes` are the vertices of the k-NN graph the
parameterisation walks on (:mod:`thickwall.surface.parameterise`), and what
:func:`pieces` splits into separate bodies (:func:`thickwall.pipeline.check_points`).
:func:`oriented_normals` gives a cloud the outward normals that its surface reconstruction
(:mod:`thickwall.mesh.reconstruct`) needs.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .topology import row_keys

__all__ = ["principal_axes", "graph_nodes", "pieces", "oriented_normals", "GRAPH_NODES", "NORMAL_POINTS",
           "VOTE_POINTS"]

GRAPH_NODES = 4000
#: Neighbours whose scatter gives a point's normal line ...
NORMAL_POINTS = 16
#: ... and neighbours whose guide normals vote on its sign.
VOTE_POINTS = 64


def principal_axes(points: np.ndarray) -> np.ndarray:
    """The cloud's principal axes (rows, largest spread first), each pointing to its heavier tail.

    An SVD gives each axis an arbitrary sign, which may flip when the cloud is turned;
    signed by the third moment of the points along it, the frame turns with the cloud.
    """
    centred = points - points.mean(axis=0)
    axes = np.linalg.eigh(centred.T @ centred)[1].T[::-1]     # the 3 x 3 scatter matrix: cheaper than an SVD
    third = np.sum((centred @ axes.T) ** 3, axis=0)
    return axes * np.where(third < 0, -1.0, 1.0)[:, None]


def graph_nodes(points: np.ndarray, n_nodes: int = GRAPH_NODES,
                axes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel-grid down-sampling: centroids of occupied cells.

    Parameters
    ----------
    points : (n, 3) float array
    n_nodes : int
        Wanted number of nodes (approximately).
    axes : (3, 3) float array, optional
        :func:`principal_axes` of ``points``, if at hand.

    Returns
    -------
    nodes : (k, 3) float array
    owner : (n,) int array
        Node of each input point.
    counts : (k,) int array
        Number of points per node.
    """
    # The grid is laid in the cloud's principal frame, centred on its centroid, so the
    # nodes (and all that follows) turn with the cloud rather than with the axes.
    centroid = points.mean(axis=0)
    local = (points - centroid) @ (principal_axes(points) if axes is None else axes).T
    lo, hi = local.min(axis=0), local.max(axis=0)
    extent = np.maximum(hi - lo, 1e-9)
    # A surface of bounding-box size s holds about area / cell^2 cells.
    cell = np.sqrt(2.0 * (extent[0] * extent[1] + extent[1] * extent[2] + extent[0] * extent[2]) / n_nodes)
    for _ in range(3):
        keys = np.floor(local / cell + 0.5).astype(np.int64)
        keys -= keys.min(axis=0)
        # one integer per cell (10x faster than np.unique(axis=0), same nodes in the same order)
        _, owner, counts = np.unique(row_keys(keys), return_inverse=True, return_counts=True)
        ratio = len(counts) / n_nodes
        if 0.7 < ratio < 1.4:
            break
        cell *= np.sqrt(ratio)
    owner = owner.ravel()
    nodes = np.stack([np.bincount(owner, points[:, k], len(counts)) for k in range(3)], axis=1)
    return nodes / counts[:, None], owner, counts


def pieces(nodes: np.ndarray) -> np.ndarray:
    """Connected pieces of graph nodes closer than a few node spacings: (k,) int label per node."""
    tree = cKDTree(nodes)
    spacing = np.median(tree.query(nodes, 2)[0][:, 1])
    pairs = tree.query_pairs(4.0 * spacing, output_type="ndarray")
    graph = csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(nodes),) * 2)
    return connected_components(graph, directed=False)[1]


def oriented_normals(points: np.ndarray, guide: np.ndarray, noise: float) -> np.ndarray:
    """Outward unit normals of a cloud from a guide that may turn away from the points.

    A fitted surface's normals at the points (the guide: the closed B-spline's) are outward
    where the surface follows the points, but not where it turns away from them: near the
    poles a closed spline puts on a cloud's cut ends they lie along the organ, and their signs
    there are a toss (1.4 % wrong on the corpus's haustral tube cut at both ends). Each point's
    own normal line is the least-spread axis of its :data:`NORMAL_POINTS` nearest; its
    *same-sheet* neighbours are those of its :data:`VOTE_POINTS` nearest with a parallel line
    (|cos| > 0.7) within ``2 noise`` of its tangent plane, so that the facing wall of a narrow
    section does not count. The guide's normal is kept where it lies within 60 degrees of the
    line (it is smoother than a line from a few noisy points), flipped where the same-sheet
    neighbours' guides point the other way; elsewhere the line is taken, signed by them.

    Parameters
    ----------
    points : (n, 3) float array
    guide : (n, 3) float array
        Roughly outward normals at the points.
    noise : float
        The points' scatter about their surface (mm; the fit's RMS residual).

    Returns
    -------
    (n, 3) float array
        Unit normals; where the neighbours' vote ties, the guide's sign is kept.
    """
    points = np.asarray(points, float)
    guide = np.asarray(guide, float)
    guide = guide / np.linalg.norm(guide, axis=1, keepdims=True)
    if len(points) <= VOTE_POINTS:
        return guide
    near = cKDTree(points).query(points, k=VOTE_POINTS)[1]
    local = points[near[:, :NORMAL_POINTS]]
    local = local - local.mean(axis=1, keepdims=True)
    line = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))[1][:, :, 0]
    offset = np.abs(np.einsum("nkj,nj->nk", points[near] - points[:, None], line))
    same = (offset < 2.0 * noise) & (np.abs(np.einsum("nkj,nj->nk", line[near], line)) > 0.7)
    along = np.einsum("ij,ij->i", guide, line)
    kept = np.abs(along) >= 0.5
    axis = np.where(kept[:, None], guide, line * np.where(along < 0, -1.0, 1.0)[:, None])  # each on the guide's side
    vote = np.einsum("nk,nkj,nj->n", same, guide[near], axis)
    return axis * np.where(vote < 0, -1.0, 1.0)[:, None]
