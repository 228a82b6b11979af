"""Point-cloud utilities: principal axes, voxel-grid nodes and connected pieces.

The nodes of :func:`graph_nodes` are the vertices of the k-NN graph the
parameterisation walks on (:mod:`thickwall.surface.parameterise`), and what
:func:`pieces` splits into separate bodies (:func:`thickwall.pipeline.check_points`).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .topology import row_keys

__all__ = ["principal_axes", "graph_nodes", "pieces", "GRAPH_NODES"]

GRAPH_NODES = 4000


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
