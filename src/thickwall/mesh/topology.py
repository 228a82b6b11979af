"""Boundaries and connected components of triangle meshes, and the cut ends of hexahedral walls."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components as _components

from ..errors import GeometryError
from .geometry import _LOCAL_EDGES, _edge_ids, _triangles

__all__ = ["boundary_edges", "boundary_components", "boundary_loops", "is_closed_manifold", "connected_components",
           "HEX_FACES", "HEX_EDGES", "HEX_FACE_EDGES", "hex_face_nodes", "hex_boundary_faces", "end_labels"]


def boundary_edges(triangles) -> np.ndarray:
    """The edges used by one triangle only, (k, 2) int array, each as its triangle runs it."""
    t = _triangles(triangles)
    ids = _edge_ids(t) if len(t) else np.zeros(0, dtype=np.int64)
    return t[:, _LOCAL_EDGES].reshape(-1, 2)[np.bincount(ids)[ids] == 1]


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


def connected_components(triangles, n_vertices) -> np.ndarray:
    """Component label (p,) of each vertex, linked by triangle edges; isolated vertices alone."""
    n = int(n_vertices)
    e = _triangles(triangles, n)[:, _LOCAL_EDGES].reshape(-1, 2)
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return _components(graph, directed=False)[1].astype(np.int64)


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


def hex_boundary_faces(hexahedra) -> tuple[np.ndarray, np.ndarray]:
    """The hexahedron faces that no other cell shares: (cells (f,), local faces (f,) 0..5).

    Faces are matched by their four corners (nodes 0-7), so 20-node cells work too.
    """
    corners = np.asarray(hexahedra)[:, :8]
    keys = np.sort(corners[:, HEX_FACES].reshape(-1, 4), axis=1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    once = np.flatnonzero(counts[inverse.reshape(-1)] == 1)
    return once // 6, once % 6


def _columns(hexahedra, n_points: int) -> np.ndarray:
    """Component label (n,) of the node columns through the wall (cell node i joined to node i + 4)."""
    h = np.asarray(hexahedra)
    pairs = [h[:, [i, i + 4]] for i in range(4)]
    if h.shape[1] == 20:  # mid-edge nodes 16..19 sit on the through-wall edges 0-4 .. 3-7
        pairs += [h[:, [i, 16 + i]] for i in range(4)]
    e = np.concatenate(pairs)
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_points, n_points))
    return _components(graph, directed=False)[1]


def end_labels(mesh) -> np.ndarray:
    """Cut-end number of each node of an open wall: (n,) int, 0 off the rims, k on the rim of end k.

    The rims are the open boundaries of ``mesh.surface_quads`` (see :func:`boundary_components`);
    end k holds every node of the columns through the wall under rim k's outer nodes, and, for
    20-node cells, the mid-edge nodes of the rim faces. Numbering: end 1 is the rim with the most
    outer-surface vertices; ties go to the rim whose centroid has the lowest x, then y, then z.
    A closed wall gives all zeros.

    Parameters
    ----------
    mesh : HexMesh

    Returns
    -------
    (n,) int64 array
    """
    n = len(mesh.points)
    labels = np.zeros(n, dtype=np.int64)
    q = mesh.surface_quads
    rims = boundary_components(np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]), len(mesh.outer_nodes))
    if not rims:
        return labels
    rims = [mesh.outer_nodes[r] for r in rims]
    centroids = np.array([mesh.points[r].mean(axis=0) for r in rims])
    order = np.lexsort((centroids[:, 2], centroids[:, 1], centroids[:, 0], -np.array([len(r) for r in rims])))
    column = _columns(mesh.hexahedra, n)
    for k, i in enumerate(order, start=1):
        labels[np.isin(column, column[rims[i]])] = k
    if mesh.hexahedra.shape[1] == 20:
        nodes = hex_face_nodes(mesh.hexahedra, *hex_boundary_faces(mesh.hexahedra))
        end = labels[nodes[:, 0]]
        rim = (end > 0) & np.all(labels[nodes[:, :4]] == end[:, None], axis=1)
        labels[nodes[rim, 4:]] = end[rim, None]
    return labels
