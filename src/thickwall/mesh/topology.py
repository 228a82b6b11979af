"""Boundaries and connected components of triangle meshes; pieces of masked vertices of any faces; faces
and edges of hexahedra."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components as _components

from ..errors import GeometryError
from .geometry import _LOCAL_EDGES, _edge_ids, _triangles

__all__ = ["handles", "boundary_edges", "quad_boundary_edges", "boundary_components", "boundary_loops",
           "is_closed_manifold", "connected_components", "masked_regions", "HEX_FACES", "HEX_EDGES", "HEX_FACE_EDGES", "hex_face_nodes", "hex_boundary_faces",
           "row_ids", "row_keys", "unique_edges", "edge_adjacency"]


def boundary_edges(triangles) -> np.ndarray:
    """The edges used by one triangle only, (k, 2) int array, each as its triangle runs it."""
    t = _triangles(triangles)
    ids = _edge_ids(t) if len(t) else np.zeros(0, dtype=np.int64)
    return t[:, _LOCAL_EDGES].reshape(-1, 2)[np.bincount(ids)[ids] == 1]


def quad_boundary_edges(quads) -> np.ndarray:
    """The edges used by one quad only, (k, 2) int array, each as its quad runs it."""
    q = np.asarray(quads, dtype=np.int64).reshape(-1, 4)
    edges = np.concatenate([q[:, [0, 1]], q[:, [1, 2]], q[:, [2, 3]], q[:, [3, 0]]])
    if len(edges) == 0:
        return edges
    ids = row_ids(np.sort(edges, axis=1))
    return edges[np.bincount(ids)[ids] == 1]


def boundary_components(triangles, n_vertices, min_vertices: int = 3) -> list[np.ndarray]:
    """Vertex sets of the open boundaries, largest first.

    Connected components rather than ordered loops, so that a vertex where two boundary
    loops touch (on four boundary edges, as real segmentations have) is no obstacle: it is
    left out, and the loops on either side of it stay apart. Sets of fewer than
    ``min_vertices`` are dropped.
    """
    n = int(n_vertices)
    boundary = boundary_edges(triangles)
    if len(boundary) == 0:
        return []
    degree = np.bincount(boundary.ravel(), minlength=n)
    inner = boundary[(degree[boundary] == 2).all(axis=1)]
    labels = _components(coo_matrix((np.ones(len(inner)), (inner[:, 0], inner[:, 1])), shape=(n, n)),
                         directed=False)[1]
    on_boundary = np.flatnonzero(degree == 2)
    groups = [on_boundary[labels[on_boundary] == lab] for lab in np.unique(labels[on_boundary])]
    return sorted((g for g in groups if len(g) >= min_vertices), key=len, reverse=True)


def boundary_loops(triangles) -> list[np.ndarray]:
    """Ordered vertex loops of the boundary edges (edges used by one triangle only).

    Each loop follows the triangles' orientation and starts at its smallest vertex;
    loops are sorted by decreasing length; ``[]`` for a closed mesh.

    Raises
    ------
    GeometryError
        If a vertex has several outgoing boundary edges or the edges do not close.
    """
    edges = boundary_edges(triangles)
    if len(edges) == 0:
        return []
    start, end = edges[np.argsort(edges[:, 0])].T
    if np.any(start[1:] == start[:-1]):
        raise GeometryError("boundary is not manifold: a vertex has several outgoing boundary edges")
    n = len(start)
    succ = np.minimum(np.searchsorted(start, end), n - 1)
    if np.any(start[succ] != end):
        raise GeometryError("boundary edges do not form closed loops")
    label = _components(coo_matrix((np.ones(n), (np.arange(n), succ)), shape=(n, n)), connection="weak")[1]
    root = np.full(label.max() + 1, n)
    np.minimum.at(root, label, np.arange(n))
    nxt = np.where(succ == root[label], np.arange(n), succ)      # open each loop before its root
    rank = (nxt != np.arange(n)).astype(np.int64)
    while np.any(nxt[nxt] != nxt):                               # list ranking by pointer jumping
        rank, nxt = rank + rank[nxt], nxt[nxt]
    loops = np.split(start[np.lexsort((-rank, label))], np.cumsum(np.bincount(label))[:-1])
    return sorted(loops, key=len, reverse=True)


def is_closed_manifold(triangles) -> bool:
    """Whether every edge is used by exactly two triangles, in opposite directions.

    False for an empty mesh or a triangle with a repeated vertex.  Vertex manifoldness
    (one fan of triangles around each vertex) is not checked.
    """
    t = _triangles(triangles)
    if len(t) == 0 or np.any((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])):
        return False
    e = t[:, _LOCAL_EDGES].reshape(-1, 2)
    keys = np.sort(e[:, 0] * (int(t.max()) + 1) + e[:, 1])
    reverse = e[:, 1] * (int(t.max()) + 1) + e[:, 0]
    found = keys[np.minimum(np.searchsorted(keys, reverse), len(keys) - 1)] == reverse
    return bool(np.all(keys[1:] != keys[:-1]) and np.all(found))


def handles(triangles) -> int:
    """Handles (the genus) of a manifold triangle mesh, each connected piece's summed:
    ``(2 c - b - chi) / 2`` for ``c`` pieces, ``b`` boundary loops and Euler characteristic
    ``chi = V - E + F`` (the used vertices). 0 for a sphere, a disc or a tube cut open at
    both ends, which an organ's surface is; a handle on one is topological noise (a
    reconstruction's tunnel a fraction of a millimetre wide)."""
    t = _triangles(triangles)
    if len(t) == 0:
        return 0
    used = np.unique(t)
    chi = len(used) - (int(_edge_ids(t).max()) + 1) + len(t)
    n = int(t.max()) + 1
    labels = connected_components(t, n)
    pieces = len(np.unique(labels[used]))
    loops = len(boundary_components(t, n, min_vertices=1))
    return max(0, (2 * pieces - loops - chi) // 2)


def connected_components(triangles, n_vertices) -> np.ndarray:
    """Component label (p,) of each vertex, linked by triangle edges; isolated vertices alone."""
    n = int(n_vertices)
    e = _triangles(triangles, n)[:, _LOCAL_EDGES].reshape(-1, 2)
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return _components(graph, directed=False)[1].astype(np.int64)


def masked_regions(faces, mask) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pieces of the ``mask`` vertices, any two masked corners of one face linked.

    Parameters
    ----------
    faces : (m, k) int array
        Triangles, quads or any faces of ``k`` corners.
    mask : (p,) bool array

    Returns
    -------
    label : (p,) int array
        Each vertex's piece; a vertex out of the mask is a piece of its own.
    touched : (t,) int array
        The faces with a masked corner.
    piece : (t,) int array
        Each touched face's piece (its masked corners share one).
    """
    faces, mask = np.asarray(faces, np.int64), np.asarray(mask, bool)
    n, k = len(mask), faces.shape[1]
    touched = np.flatnonzero(mask[faces].any(axis=1))
    held = faces[touched]
    a, b = np.repeat(held, k, axis=1).ravel(), np.tile(held, (1, k)).ravel()
    keep = mask[a] & mask[b]
    label = _components(coo_matrix((np.ones(keep.sum()), (a[keep], b[keep])), shape=(n, n)), directed=False)[1]
    return label, touched, label[held[np.arange(len(held)), np.argmax(mask[held], axis=1)]]


# ----------------------------------------------------------------------------- hexahedral walls

#: Local (VTK) node indices of the six faces of a hexahedron, in Abaqus' face order S1..S6;
#: each face's right-hand normal points into its cell.
HEX_FACES = np.array([[0, 1, 2, 3], [4, 7, 6, 5], [0, 4, 5, 1], [1, 5, 6, 2], [2, 6, 7, 3], [3, 7, 4, 0]])

#: Local corner pairs of the twelve edges, in VTK_QUADRATIC_HEXAHEDRON order: the mid-edge node
#: of edge ``j`` is node ``8 + j`` of a 20-node cell.
HEX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                      [0, 4], [1, 5], [2, 6], [3, 7]])


#: Edge ids (rows of ``HEX_EDGES``) of the sides a-b, b-c, c-d, d-a of each face a-b-c-d of ``HEX_FACES``.
HEX_FACE_EDGES = np.array([[0, 1, 2, 3], [7, 6, 5, 4], [8, 4, 9, 0], [9, 5, 10, 1], [10, 6, 11, 2], [11, 7, 8, 3]])


def hex_face_nodes(hexahedra, cells, faces, outward: bool = True) -> np.ndarray:
    """Node ids of faces of hexahedra: (f, 4) corners, or (f, 8) corners then mid-edge nodes for 20-node cells.

    Parameters
    ----------
    hexahedra : (m, 8) or (m, 20) int array, VTK order
    cells, faces : (f,) int arrays
        Cell index and local face (0..5, rows of ``HEX_FACES``) of each face.
    outward : bool
        Order the corners so the right-hand normal points out of the cell (else into it). The
        mid-edge nodes follow the corners: side 0-1, 1-2, 2-3, 3-0 (as quad8 elements expect).
    """
    h = np.asarray(hexahedra)
    cells, faces = np.asarray(cells, dtype=np.int64), np.asarray(faces, dtype=np.int64)
    local = HEX_FACES[faces]
    if h.shape[1] == 20:
        local = np.concatenate([local, 8 + HEX_FACE_EDGES[faces]], axis=1)
    if outward:
        local = local[:, [3, 2, 1, 0, 6, 5, 4, 7] if h.shape[1] == 20 else [3, 2, 1, 0]]
    return h[cells[:, None], local]


def row_keys(rows) -> np.ndarray:
    """One int64 per row of an (r, k) array of non-negative ints: equal for equal rows, and
    ordered as the rows are lexicographically, so ``np.unique`` of the keys (1-D, several
    times faster) stands for ``np.unique(rows, axis=0)``.

    Mixed radix (each column's maximum + 1); where that would overflow, :func:`row_ids`.
    """
    r = np.asarray(rows, dtype=np.int64)
    if r.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    size = r.max(axis=0) + 1
    if float(np.prod(size.astype(float))) >= 2.0 ** 62:
        return row_ids(r)
    key = r[:, 0].copy()
    for j in range(1, r.shape[1]):
        key = key * size[j] + r[:, j]
    return key


def edge_adjacency(edges, n: int):
    """The symmetric 0/1 adjacency of ``n`` nodes joined by the distinct ``edges`` (e, 2): an
    (n, n) CSR matrix (``adjacency @ x`` sums each node's neighbours' rows of ``x``, its row
    sums are the valences)."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    return coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                      shape=(n, n)).tocsr()


def unique_edges(edges) -> np.ndarray:
    """The distinct rows of an (e, 2) array of non-negative ints, sorted: (u, 2) int64 array
    (``np.unique(edges, axis=0)`` by :func:`row_keys`)."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    return e[np.unique(row_keys(e), return_index=True)[1]]


def row_ids(rows) -> np.ndarray:
    """An id per row of an (r, k) int array, equal for equal rows: (r,) int, 0.. in sorted order.

    ``np.unique(rows, axis=0, return_inverse=True)[1]``, by a lexicographic sort of the columns
    (several times faster on the millions of face keys of a large wall).
    """
    rows = np.asarray(rows)
    if len(rows) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort(rows.T[::-1])
    ordered = rows[order]
    new = np.concatenate([[True], np.any(ordered[1:] != ordered[:-1], axis=1)])
    ids = np.empty(len(rows), dtype=np.int64)
    ids[order] = np.cumsum(new) - 1
    return ids


def hex_boundary_faces(hexahedra) -> tuple[np.ndarray, np.ndarray]:
    """The hexahedron faces that no other cell shares: (cells (f,), local faces (f,) 0..5).

    Faces are matched by their four corners (nodes 0-7), so 20-node cells work too.
    """
    corners = np.asarray(hexahedra)[:, :8]
    ids = row_ids(np.sort(corners[:, HEX_FACES].reshape(-1, 4), axis=1))
    once = np.flatnonzero(np.bincount(ids)[ids] == 1)
    return once // 6, once % 6
