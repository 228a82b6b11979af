"""Starting parameters (u, v) of each data point: geodesic level sets and a centreline.

Spherical angles about the centroid fail on bent tubes (a rectum, a sigmoid colon
winding through more than 180 degrees). We use instead the level sets of geodesic
distance on a k-nearest-neighbour graph of the cloud, as in Verroust & Lazarus
("Extracting skeletal curves from 3D scattered data", 1999):

* ``v = d_A / (d_A + d_B)``, with ``d_A``, ``d_B`` the graph-geodesic distances to
  two poles (the two ends of the cloud's geodesic diameter for a closed organ, or
  the two cut rims of a gut segment). On a sphere this is exactly the polar angle
  over pi; on a bent tube it follows the tube however it winds.
* The centroids of the level sets of ``v`` form a centreline; a rotation-minimising
  frame (double reflection, Wang et al. 2008) along it gives ``u``, the angle
  around the centreline, with no twist.

Both are smooth, cheap (one Dijkstra per pole on a few thousand graph nodes) and need
no mesh of the cloud. The fit then refines (u, v) by foot-point projection.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ..errors import GeometryError
from ..mesh.cloud import graph_nodes, principal_axes

log = logging.getLogger(__name__)

__all__ = ["Parameterisation", "parameterise", "principal_axes"]

NEIGHBOURS = 10


@dataclass(frozen=True)
class Parameterisation:
    """Starting parameters of a cloud, with the centreline they came from.

    Attributes
    ----------
    uv : (n, 2) float array
        ``u`` in [0, 1) around, ``v`` in [0, 1] along the organ.
    centreline : (k, 3) float array
        Level-set centroids, ordered by ``v``.
    centreline_v : (k,) float array
    radii : (k,) float array
        Mean distance of the level set's points to its centroid.
    length : float
        Geodesic distance between the poles (mm).
    """

    uv: np.ndarray
    centreline: np.ndarray
    centreline_v: np.ndarray
    radii: np.ndarray
    length: float


def _off_surface(nodes: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Nodes far from the plane of their neighbours (erroneous points): (k,) bool array.

    ``counts`` (k,) is the number of points of each node.
    """
    k = min(NEIGHBOURS, len(nodes) - 1)
    _, idx = cKDTree(nodes).query(nodes, k + 1)
    neigh = nodes[idx[:, 1:]]
    mean = neigh.mean(axis=1)
    centred = neigh - mean[:, None]
    # normal of the neighbours' plane: eigenvector of the least eigenvalue of their scatter matrix
    values, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", centred, centred))
    normal = vectors[:, :, 0]
    offset = np.abs(np.einsum("nk,nk->n", nodes - mean, normal))
    # Off the plane by far more than the neighbours themselves are: on a sharp rim (a
    # flattened organ's edge, of radius near the node spacing) the neighbours wrap round
    # the rim and the rim node is off their plane too, but so are they.
    # Scattered erroneous points make a wide neighbourhood too, but hold few points each.
    spread = np.sqrt(np.maximum(values[:, 0], 0.0) / k)
    rim_like = (offset <= 3.0 * spread) & (counts >= 0.5 * np.median(counts))
    return (offset > 4.0 * np.median(offset) + 1e-12) & ~rim_like


def _knn_graph(nodes: np.ndarray) -> csr_matrix:
    k = min(NEIGHBOURS, len(nodes) - 1)
    dist, idx = cKDTree(nodes).query(nodes, k + 1)
    dist, idx = dist[:, 1:], idx[:, 1:]
    # Long edges are shortcuts through an outlier or across a narrow lumen.
    keep = dist <= 2.5 * np.median(dist[:, : max(1, k // 2)])
    rows = np.repeat(np.arange(len(nodes)), k)[keep.ravel()]
    graph = csr_matrix((dist.ravel()[keep.ravel()], (rows, idx.ravel()[keep.ravel()])), shape=(len(nodes),) * 2)
    return graph.maximum(graph.T)


def _rotation_minimising_frames(curve: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tangents, normals and binormals along a polyline, by double reflection.

    The first normal is square to the first tangent and to the one of ``axes`` (rows) most
    square to it, so the frames turn with the axes.
    """
    tangent = np.gradient(curve, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1), 1e-12)[:, None]
    t0 = tangent[0]
    axis = axes[np.argmin(np.abs(axes @ t0))]
    normal = np.empty_like(curve)
    normal[0] = np.cross(t0, axis)
    normal[0] /= np.linalg.norm(normal[0])
    for i in range(len(curve) - 1):
        v1 = curve[i + 1] - curve[i]
        c1 = v1 @ v1
        if c1 < 1e-24:
            normal[i + 1] = normal[i]
            continue
        r_l = normal[i] - (2 / c1) * (v1 @ normal[i]) * v1
        t_l = tangent[i] - (2 / c1) * (v1 @ tangent[i]) * v1
        v2 = tangent[i + 1] - t_l
        c2 = v2 @ v2
        normal[i + 1] = r_l if c2 < 1e-24 else r_l - (2 / c2) * (v2 @ r_l) * v2
        normal[i + 1] -= (normal[i + 1] @ tangent[i + 1]) * tangent[i + 1]
        normal[i + 1] /= np.linalg.norm(normal[i + 1])
    return tangent, normal, np.cross(tangent, normal)


def parameterise(points: np.ndarray, topology: str = "sphere",
                 rims: tuple[np.ndarray, np.ndarray] | None = None) -> Parameterisation:
    """Starting (u, v) of every point.

    Parameters
    ----------
    points : (n, 3) float array
    topology : {"sphere", "cylinder"}
    rims : pair of (k, 3) float arrays, optional
        For ``cylinder``: points on the two cut rims (v = 0 and v = 1). Without
        them the rims are taken as the two ends of the geodesic diameter.

    Returns
    -------
    Parameterisation
    """
    axes = principal_axes(points)
    nodes, owner, counts = graph_nodes(points, axes=axes)
    # Erroneous points sit alone in their cell, or off the plane of their neighbours.
    good = (counts >= 0.2 * np.median(counts)) & ~_off_surface(nodes, counts)
    # Erroneous nodes stay out of the graph and borrow v from their nearest good node.
    remap = np.flatnonzero(good)[cKDTree(nodes[good]).query(nodes)[1]]
    owner = remap[owner]
    graph = _knn_graph(nodes[good])
    nodes = nodes[good]
    owner = np.searchsorted(np.flatnonzero(good), owner)
    n_comp, labels = connected_components(graph, directed=False)
    main = np.argmax(np.bincount(labels))
    if np.mean(labels == main) < 0.9:
        raise GeometryError("the cloud falls apart into pieces; is it one organ?")
    if topology == "cylinder" and rims is not None:
        tree = cKDTree(nodes)
        sources = [np.unique(tree.query(rim)[1]) for rim in rims]
    else:
        # The double sweep for the geodesic diameter starts from an end of the cloud's long
        # axis (its poles then lie near the two ends), chosen so that it moves with the
        # cloud rather than with the axes or the order of the points.
        candidates = np.flatnonzero(labels == main)
        start = candidates[np.argmax((nodes[candidates] - points.mean(axis=0)) @ axes[0])]
        d0 = dijkstra(graph, indices=start)
        a = int(np.argmax(np.where(np.isfinite(d0), d0, -1)))
        da = dijkstra(graph, indices=a)
        b = int(np.argmax(np.where(np.isfinite(da), da, -1)))
        sources = [np.array([a]), np.array([b])]
    d_a = dijkstra(graph, indices=sources[0], min_only=True)
    d_b = dijkstra(graph, indices=sources[1], min_only=True)
    reach = np.isfinite(d_a) & np.isfinite(d_b)
    length = float(np.median((d_a + d_b)[reach]))
    v_node = np.full(len(d_a), 0.5)
    v_node[reach] = d_a[reach] / np.maximum(d_a[reach] + d_b[reach], 1e-12)
    # Nodes cut off from the main graph (outlier clusters) take their nearest good node's v.
    if not np.all(reach):
        good = np.flatnonzero(reach)
        v_node[~reach] = v_node[good[cKDTree(nodes[good]).query(nodes[~reach])[1]]]
    v = v_node[owner]

    n_bins = int(np.clip(round(length / (2.0 * np.median(graph.data))), 8, 200))
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.searchsorted(edges, v_node, side="right") - 1, 0, n_bins - 1)
    counts = np.bincount(which, minlength=n_bins)
    filled = counts > 0
    centres = np.stack([np.bincount(which, nodes[:, k], n_bins) for k in range(3)], axis=1)[filled]
    centres /= counts[filled, None]
    centre_v = (np.bincount(which, v_node, n_bins)[filled]) / counts[filled]
    for _ in range(2):  # light smoothing of the level-set centroids, ends kept
        centres[1:-1] = 0.25 * centres[:-2] + 0.5 * centres[1:-1] + 0.25 * centres[2:]
    tangent, normal, binormal = _rotation_minimising_frames(centres, axes)

    def interp(table):  # at the nodes: a point's v is its node's
        return np.stack([np.interp(v_node, centre_v, table[:, k]) for k in range(3)], axis=1)

    centre_at = interp(centres)
    rel = points - centre_at[owner]
    nrm, bnm = interp(normal)[owner], interp(binormal)[owner]
    u = np.mod(np.arctan2(np.einsum("nk,nk->n", rel, bnm), np.einsum("nk,nk->n", rel, nrm)) / (2 * np.pi), 1.0)
    radii = np.linalg.norm(nodes - centre_at, axis=1)
    mean_radii = np.bincount(which, radii, n_bins)[filled] / counts[filled]
    log.info("parameterised %d points: %d graph nodes, pole-to-pole %.1f mm", len(points), len(nodes), length)
    return Parameterisation(np.stack([u, v], axis=1), centres, centre_v, mean_radii, length)
