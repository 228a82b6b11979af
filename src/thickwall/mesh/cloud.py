"""Point-cloud utilities: principal axes, voxel-grid nodes, connected pieces, oriented normals.

The nodes of :func:`graph_nodes` are the vertices of the k-NN graph the
parameterisation walks on (:mod:`thickwall.surface.parameterise`), and what
:func:`pieces` splits into separate bodies (:func:`thickwall.pipeline.check_points`).
:func:`oriented_normals` gives a cloud the outward normals that its surface reconstruction
(:mod:`thickwall.mesh.reconstruct`) needs.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix, hstack as sp_hstack, vstack as sp_vstack
from scipy.sparse.csgraph import breadth_first_order, connected_components, maximum_flow, minimum_spanning_tree
from scipy.spatial import cKDTree

from .topology import row_keys

__all__ = ["principal_axes", "graph_nodes", "pieces", "oriented_normals", "GRAPH_NODES", "NORMAL_POINTS",
           "GUIDE_WEIGHT"]

GRAPH_NODES = 4000
#: Neighbours whose scatter gives a point's normal line, and among which its sign is passed on.
NORMAL_POINTS = 16
#: Weight of a point's guide against one same-sheet edge when the signs are chosen
#: (:func:`oriented_normals`); the clouds it was set on are right from 0.05 to 0.5.
GUIDE_WEIGHT = 0.15
#: Capacities of the minimum cut in units of 1 / CUT_SCALE (scipy's maximum flow takes integers).
CUT_SCALE = 1000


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
    """Outward unit normals of a cloud, signed along its sheet, from a guide that may turn away.

    A fitted surface's normals at the points (the guide: the closed B-spline's) are outward
    where the surface follows the points, but not everywhere: near the poles a closed spline
    puts on a cloud's cut ends they lie along the organ; over a cup (an organ cut at one end)
    the closed spline may lie on the points twice, front and back, so that whole regions of
    its normals point inward (28.7 % of the points of a warped real colon segment's cloud);
    where it does not follow a narrow section, patches of them do (3.3 % on the shared real
    rectum's cloud).

    Each point's own normal line is the least-spread axis of its :data:`NORMAL_POINTS`
    nearest; its *same-sheet* neighbours are those of them with a parallel line (|cos| > 0.7)
    within ``2 noise`` of its tangent plane (the facing wall of a narrow section is mostly
    not one). The signs are chosen to agree with the sheet and with the guide at once:

    1. propagated along a minimum spanning tree of the same-sheet graph, its edges weighted
       ``1 - |cos|`` (Hoppe et al. 1992, *Surface reconstruction from unorganized points*):
       consistent along the sheet wherever the tree does not step onto a facing wall;
    2. then the labelling that minimises the weight ``|cos|`` of the same-sheet edges those
       signs satisfy but the labelling breaks, plus :data:`GUIDE_WEIGHT` ``|guide . line|``
       at each point whose sign disagrees with its guide (the edges the propagated signs
       break, across a facing wall, are left out: the rest is a binary labelling with
       submodular terms, solved exactly by a minimum cut, Boykov & Kolmogorov 2004). A whole
       region of wrong guides is outvoted by the sheet around it (its cut would be a long
       seam of same-sheet edges), and a region the tree flipped across a facing wall goes
       back to its guides (its seam is the few edges across).

    The guide's direction is kept where it lies within 60 degrees of the line (it is smoother
    than a line from a few noisy points), elsewhere the line is taken; either is then put on
    the signed line's side.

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
        Unit normals.
    """
    points = np.asarray(points, float)
    guide = np.asarray(guide, float)
    guide = guide / np.linalg.norm(guide, axis=1, keepdims=True)
    n = len(points)
    if n <= NORMAL_POINTS:
        return guide
    near = cKDTree(points).query(points, k=NORMAL_POINTS)[1]
    local = points[near] - points[near].mean(axis=1, keepdims=True)
    line = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))[1][:, :, 0]
    others = near[:, 1:]
    cos = np.einsum("nkj,nj->nk", line[others], line)
    offset = np.abs(np.einsum("nkj,nj->nk", points[others] - points[:, None], line))
    same = (offset < 2.0 * noise) & (np.abs(cos) > 0.7)
    tail, head, cos = np.repeat(np.arange(n), others.shape[1])[same.ravel()], others[same], cos[same]
    graph = csr_matrix((1.0 - np.abs(cos) + 1e-9, (tail, head)), shape=(n, n))
    tree = minimum_spanning_tree(graph.maximum(graph.T))
    propagated = _propagated_signs(tree + tree.T, line)
    along = np.einsum("ij,ij->i", guide, line)
    kept = propagated[tail] * propagated[head] * cos > 0
    flipped = _minimum_cut_flips(n, tail[kept], head[kept], np.abs(cos[kept]),
                                 GUIDE_WEIGHT * np.abs(along), (along < 0) != (propagated < 0))
    signed = line * (propagated * np.where(flipped, -1.0, 1.0))[:, None]
    axis = np.where((np.abs(along) >= 0.5)[:, None], guide, line)
    return axis * np.where(np.einsum("ij,ij->i", axis, signed) < 0, -1.0, 1.0)[:, None]


def _propagated_signs(tree, line: np.ndarray) -> np.ndarray:
    """+-1 per node: each piece of the (symmetric, sparse) spanning forest ``tree`` walked
    breadth first from its first node, a node's sign its parent's times the sign of the dot
    product of their ``line`` (n, 3)."""
    n = tree.shape[0]
    count, piece = connected_components(tree, directed=False)
    roots = np.unique(piece, return_index=True)[1]
    # One walk over every piece: a virtual node joined to each piece's root.
    joined = sp_vstack([sp_hstack([tree, csr_matrix((n, 1))]),
                        csr_matrix((np.ones(count), (np.zeros(count, int), roots)), shape=(1, n + 1))]).tocsr()
    order, parent = breadth_first_order(joined, n, directed=False, return_predecessors=True)
    order, parent = order[1:], parent[order[1:]]
    step = np.where(parent == n, 1.0,
                    np.where(np.einsum("ij,ij->i", line[order], line[np.minimum(parent, n - 1)]) < 0, -1.0, 1.0))
    sign = np.ones(n + 1)
    for node, up, s in zip(order.tolist(), parent.tolist(), step.tolist()):
        sign[node] = sign[up] * s
    return sign[:n]


def _minimum_cut_flips(n: int, tail: np.ndarray, head: np.ndarray, weight: np.ndarray, cost: np.ndarray,
                       wants_flip: np.ndarray) -> np.ndarray:
    """Which of ``n`` nodes to flip: the least total ``weight`` of edges (tail, head) with one
    end flipped, plus ``cost`` at each node flipped against its ``wants_flip`` or kept against
    it; a minimum s-t cut (scipy's maximum flow, capacities in units of 1/:data:`CUT_SCALE`).

    Returns
    -------
    (n,) bool array
    """
    source, sink = n, n + 1
    nodes = np.arange(n)
    rows = np.concatenate([tail, head, np.full(n, source), nodes])
    cols = np.concatenate([head, tail, nodes, np.full(n, sink)])
    capacity = np.concatenate([weight, weight, np.where(wants_flip, 0.0, cost), np.where(wants_flip, cost, 0.0)])
    network = csr_matrix((np.round(CUT_SCALE * capacity).astype(np.int32), (rows, cols)), shape=(n + 2, n + 2))
    network.sum_duplicates()
    residual = (network - maximum_flow(network, source, sink).flow).tocsr()
    residual.data = (residual.data > 0).astype(np.int8)
    residual.eliminate_zeros()
    kept = np.zeros(n + 2, bool)
    kept[breadth_first_order(residual, source, directed=True, return_predecessors=False)] = True
    return ~kept[:n]
