"""Exact, vectorised closest points and normals on triangle meshes.

Rays and intersection tests are in :mod:`thickwall.mesh.intersect`, boundaries and
components in :mod:`thickwall.mesh.topology`; both use the array checks and the
bounding-sphere search defined here.

Every function takes plain row-major arrays: ``vertices`` (p, 3) floats and
``triangles`` (m, 3) integer indices, counter-clockwise seen from outside for closed
surfaces.  Closest points descend a bounding volume hierarchy of the triangles
(:func:`thickwall.mesh.kernels.bvh_closest`); pairs of nearby triangles, those whose
bounding spheres meet, descend one of their spheres
(:func:`thickwall.mesh.kernels.sphere_pairs`). Every candidate left is tested exactly,
so pruning never changes a result.  Work is done in chunks to bound memory, and a search
of many queries is cut into slices run at once on the cores (:mod:`thickwall.mesh.threads`):
each query is worked out on its own, so the slices give the bits of one call.

A mesh's hierarchy is built once for read-only arrays that own their data (those of
:class:`~thickwall.mesh.TriangleSurface`): a build asks for the reference surface's
hierarchy four times, by rays and by closest points (:func:`triangle_hierarchy`).
"""

from __future__ import annotations

import weakref

import numpy as np
from scipy.spatial import cKDTree

from ..errors import GeometryError, InputError
from .kernels import box_tree, build_bvh, bvh_closest, sphere_pairs, star_best
from .threads import run_sliced

__all__ = ["closest_points", "closest_point_finder", "star_closest_finder", "signed_distances",
           "signed_distance_finder", "triangle_normals", "triangle_areas", "triangle_quality", "vertex_normals",
           "enclosed_volume", "triangle_hierarchy"]

_BUDGET = 1 << 17        # query-triangle pairs evaluated at once
#: Fewest queries of a closest-point search given to one thread (:mod:`thickwall.mesh.threads`): a
#: query a wall deep costs about 8 us, handing a slice to a thread some tens.
CLOSEST_SLICE = 64
#: Fewest spheres of a nearby-pair search given to one thread.
PAIRS_SLICE = 2048
_BARY_EPS = 1e-10        # barycentric weight below which a closest point is on an edge / a vertex
_LOCAL_EDGES = np.array([[1, 2], [2, 0], [0, 1]])  # local edge k is opposite corner k, oriented


def _points(value, name):
    a = np.asarray(value, dtype=np.float64)
    a = a.reshape(0, 3) if a.size == 0 else a
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name} must have shape (n, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or infinite values")
    return a


def _triangles(value, n_points=None):
    a = np.asarray(value)
    if a.size == 0:
        return np.empty((0, 3), dtype=np.int64)
    if a.ndim != 2 or a.shape[1] != 3 or a.dtype.kind not in "iu":
        raise InputError(f"triangles must be an (m, 3) integer array, got {a.shape} {a.dtype}")
    if a.min() < 0 or (n_points is not None and a.max() >= n_points):
        raise InputError(f"triangles refer to vertices outside 0..{n_points - 1 if n_points else '?'}")
    return a.astype(np.int64, copy=False)


def _mesh(vertices, triangles):
    v = _points(vertices, "vertices")
    return v, _triangles(triangles, len(v))


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _edge_ids(t):
    """(3m,) id of the undirected edge opposite each corner, triangle-major."""
    e = t[:, _LOCAL_EDGES].reshape(-1, 2)
    keys = e.min(axis=1) * (int(t.max()) + 1) + e.max(axis=1)
    return np.unique(keys, return_inverse=True)[1].reshape(-1)


def _spheres(v, t):
    """Bounding spheres of the triangles: centroids (m, 3), radii (m,) padded to bound exactly."""
    corners = v[t]
    centre = corners.mean(axis=1)
    r = np.linalg.norm(corners - centre[:, None], axis=2).max(axis=1)
    return centre, r * (1.0 + 1e-12) + 1e-12 * (1.0 + np.abs(centre).max(axis=1))


def _chunks(counts, budget):
    """Consecutive slices of items, each summing ``counts`` to about ``budget`` at most."""
    ids = (np.cumsum(counts) - counts) // budget
    cuts = np.r_[0, np.flatnonzero(np.diff(ids)) + 1, len(counts)]
    return [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:])]


def _overlap_pairs(ca, ra, cb=None, rb=None):
    """All (i, j) with ``|ca[i] - cb[j]| <= ra[i] + rb[j]`` (i < j among ``ca`` if ``cb`` is None),
    in no particular order: each sphere of ``ca`` descends a bounding volume hierarchy of the
    spheres ``cb`` (:func:`thickwall.mesh.kernels.sphere_pairs`)."""
    same = cb is None
    cb, rb = (ca, ra) if same else (cb, rb)
    if len(ca) == 0 or len(cb) == 0:
        return np.empty((0, 2), dtype=np.int64)
    ca, cb = np.ascontiguousarray(ca, dtype=np.float64), np.ascontiguousarray(cb, dtype=np.float64)
    ra, rb = np.ascontiguousarray(ra, dtype=np.float64), np.ascontiguousarray(rb, dtype=np.float64)
    tree = box_tree(cb - rb[:, None], cb + rb[:, None], cb)
    parts = run_sliced(lambda s: sphere_pairs(ca[s], ra[s], cb, rb, *tree, same, s.start), len(ca), PAIRS_SLICE)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def query_workers(count: int) -> int:
    """Threads for a k-d tree query of ``count`` points: one for a few thousand (starting threads costs more)."""
    return 1 if count < 4096 else -1


#: Search structures remembered (the most recent ones: a mesh's hierarchy and its closest-point set-up
#: are two).
_REMEMBERED = 8
_structures: list = []


def _forget(_=None) -> None:
    """Drop the structures of meshes whose arrays are gone (called as their arrays die)."""
    _structures[:] = [entry for entry in _structures if entry[1]() is not None and entry[2]() is not None]


def _remembered(kind: str, v, t, make):
    """``make(v, t)``, kept for the same read-only arrays ``v`` and ``t`` (which own their data,
    so nothing can change them behind the cache's back) while they live, and dropped when
    either is freed; recomputed otherwise."""
    if v.flags.writeable or t.flags.writeable or v.base is not None or t.base is not None:
        return make(v, t)
    for key, rv, rt, value in _structures:
        if key == kind and rv() is v and rt() is t:
            return value
    value = make(v, t)
    _structures[:] = (_structures + [(kind, weakref.ref(v, _forget), weakref.ref(t, _forget), value)])[-_REMEMBERED:]
    return value


def triangle_hierarchy(v, t):
    """:func:`thickwall.mesh.kernels.build_bvh` of contiguous ``v`` (p, 3) and ``t`` (m, 3),
    built once for read-only arrays (see the module's notes)."""
    return _remembered("hierarchy", v, t, build_bvh)


def _triangle_bounds(v, t):
    """The triangles' bounding spheres (centres (m, 3), radii (m,)) and unit normals (m, 3) of
    contiguous ``v``, ``t``, built once for read-only arrays (as the hierarchy is)."""
    return _remembered("bounds", v, t, lambda v, t: (*_spheres(v, t), triangle_normals(v, t)))


def _prepare_closest(v, t):
    """What :func:`_closest` needs of a mesh, whatever the queries: the triangles' bounding
    spheres and normals, and their bounding volume hierarchy."""
    v, t = np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(t, dtype=np.int64)
    return (*_triangle_bounds(v, t), triangle_hierarchy(v, t))


def _closest(q, v, t, prepared=None):
    """Distances (n,), closest points (n, 3), triangles (n,) and weights (n, 3).

    Each query descends the triangles' bounding volume hierarchy, nearer boxes first; a
    box, or a triangle's bounding disk in its plane, farther than the best distance so
    far is skipped, and every triangle left is tested exactly
    (:func:`thickwall.mesh.kernels.bvh_closest`). It replaced rounds of k-d tree searches
    of the triangles' centres, 3-6 times slower on queries a wall deep (the geometric
    offset's snaps onto the inner surface).
    """
    if len(t) == 0:
        raise GeometryError("the mesh has no triangles")
    n = len(q)
    v, t = np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(t, dtype=np.int64)
    cent, rad, normals, bvh = prepared if prepared is not None else _prepare_closest(v, t)
    dist, tri, weights = np.empty(n), np.empty(n, dtype=np.int64), np.empty((n, 3))
    q = np.ascontiguousarray(q, dtype=np.float64)
    run_sliced(lambda s: bvh_closest(q[s], v, t, *bvh, cent, rad, normals, dist[s], tri[s], weights[s]), n,
               CLOSEST_SLICE)
    points = np.einsum("nk,nkd->nd", weights, v[t[tri]])
    return np.linalg.norm(points - q, axis=1), points, tri, weights


def closest_points(queries, vertices, triangles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest points on a triangle mesh.

    Parameters
    ----------
    queries : (n, 3) float array
    vertices, triangles : (p, 3) float and (m, 3) int arrays, m >= 1

    Returns
    -------
    distances : (n,) float array
    points : (n, 3) float array
        The closest point on the surface to each query.
    triangle : (n,) int array
        A triangle containing that point (any one of them on ties).
    """
    v, t = _mesh(vertices, triangles)
    d, x, tri, _ = _closest(_points(queries, "queries"), v, t)
    return d, x, tri


def closest_point_finder(vertices, triangles, weights: bool = False):
    """:func:`closest_points` on one mesh for many query sets: the mesh's search structure built once.

    Parameters
    ----------
    vertices : (p, 3) float array
    triangles : (m, 3) int array
    weights : bool
        Also return the closest points' barycentric weights in their triangles.

    Returns
    -------
    callable((n, 3) float array) -> (distances, points, triangle[, weights (n, 3)])
    """
    v, t = _mesh(vertices, triangles)
    if len(t) == 0:
        raise GeometryError("the mesh has no triangles")
    prepared = _prepare_closest(v, t)

    def find(queries):
        d, x, tri, w = _closest(_points(queries, "queries"), v, t, prepared)
        return (d, x, tri, w) if weights else (d, x, tri)

    return find


def star_closest_finder(vertices, triangles, k: int = 3):
    """Closest points among the triangles around each query's ``k`` nearest vertices.

    A fast stand-in for :func:`closest_point_finder` on many queries off the surface (the
    grid nodes of a field in the wall): one k-d tree query and the exact test of a few
    dozen triangles each. Exact whenever the closest triangle has one of the ``k``
    nearest vertices as a corner, which holds near the surface; elsewhere the distance
    found exceeds the true one ``d`` by at most ``sqrt(d^2 + e^2) - d ~ e^2 / 2d`` for
    triangles of edge ``e`` (their nearest vertex is within that).

    Parameters
    ----------
    vertices : (p, 3) float array
    triangles : (m, 3) int array
    k : int
        Nearest vertices whose triangles are tested.

    Returns
    -------
    callable((n, 3) float array) -> (distances (n,), points (n, 3), triangle (n,), weights (n, 3))
    """
    v, t = _mesh(vertices, triangles)
    if len(t) == 0:
        raise GeometryError("the mesh has no triangles")
    used = np.unique(t)
    tree = cKDTree(v[used])
    owner = np.argsort(t.ravel(), kind="stable") // 3        # triangles by corner vertex
    start = np.searchsorted(np.sort(t.ravel()), np.arange(len(v) + 1))
    cent, rad, normals = _triangle_bounds(np.ascontiguousarray(v), np.ascontiguousarray(t))
    k = int(min(k, len(used)))

    def find(queries):
        q = _points(queries, "queries")
        n = len(q)
        dist, tri, weights = np.full(n, np.inf), np.zeros(n, dtype=np.int64), np.zeros((n, 3))
        for s in range(0, n, _BUDGET):
            idx = np.arange(s, min(n, s + _BUDGET))
            near = used[tree.query(q[idx], k=k, workers=query_workers(len(idx)))[1].reshape(len(idx), k)]
            star_best(q, v, t, idx, near, start, owner, cent, rad, normals, dist, tri, weights)
        points = np.einsum("nk,nkd->nd", weights, v[t[tri]])
        return dist, points, tri, weights

    return find


def signed_distances(queries, vertices, triangles) -> np.ndarray:
    """Distances to a closed, outward-oriented mesh, negative inside: (n,) float array.

    The sign is that of ``(query - closest) . n``, ``n`` the angle-weighted pseudo-normal
    (Baerentzen & Aanaes 2005) of the closest feature: the face normal, the sum of the
    two face normals of an edge or the angle-weighted vertex normal.  A closest point
    with a barycentric weight below 1e-10 counts as on the edge or vertex.  The sign is
    only meaningful for closed, consistently oriented meshes.
    """
    return signed_distance_finder(vertices, triangles)(queries)[0]


def signed_distance_finder(vertices, triangles):
    """:func:`signed_distances` on one mesh for many query sets: its search structure and
    pseudo-normals built once.

    Returns
    -------
    callable((n, 3) float array) -> (signed distances (n,), closest points (n, 3))
    """
    v, t = _mesh(vertices, triangles)
    if len(t) == 0:
        raise GeometryError("the mesh has no triangles")
    prepared = _prepare_closest(v, t)
    fn, edge_id = prepared[2], _edge_ids(t)
    edge_normals = np.stack([np.bincount(edge_id, np.repeat(fn[:, i], 3)) for i in range(3)], axis=1)
    corner_normals = None

    def find(queries):
        nonlocal corner_normals
        q = _points(queries, "queries")
        dist, x, tri, w = _closest(q, v, t, prepared)
        normal = fn[tri]
        zero = w <= _BARY_EPS
        e, c = zero.sum(axis=1) == 1, zero.sum(axis=1) >= 2
        normal[e] = edge_normals[edge_id[3 * tri[e] + np.argmax(zero[e], axis=1)]]   # edge opposite the 0
        if c.any():
            if corner_normals is None:
                corner_normals = _angle_weighted(v, t, fn)
            normal[c] = corner_normals[t[tri[c], np.argmax(w[c], axis=1)]]           # corner with weight 1
        return np.where(np.einsum("nd,nd->n", q - x, normal) < 0, -dist, dist), x

    return find


def _unit(n):
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def triangle_normals(vertices, triangles) -> np.ndarray:
    """Unit normals (m, 3) by the right-hand rule; zero for degenerate triangles."""
    v, t = _mesh(vertices, triangles)
    return _unit(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]))


def triangle_areas(vertices, triangles) -> np.ndarray:
    """Areas (m,) of the triangles."""
    v, t = _mesh(vertices, triangles)
    return 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)


def triangle_quality(vertices, triangles) -> np.ndarray:
    """(m,) ``4 sqrt(3) area / (a^2 + b^2 + c^2)`` of each triangle: 1 equilateral, 0 degenerate."""
    v, t = _mesh(vertices, triangles)
    squares = (np.linalg.norm(v[t] - v[t[:, [1, 2, 0]]], axis=2) ** 2).sum(axis=1)
    return 4 * np.sqrt(3) * triangle_areas(v, t) / np.maximum(squares, 1e-300)


def _angle_weighted(v, t, fn):
    """(p, 3) sums over incident triangles of corner angle x unit face normal."""
    out = np.zeros((len(v), 3))
    for k in range(3):
        e1, e2 = v[t[:, (k + 1) % 3]] - v[t[:, k]], v[t[:, (k + 2) % 3]] - v[t[:, k]]
        angle = np.arctan2(np.linalg.norm(np.cross(e1, e2), axis=1), np.einsum("ij,ij->i", e1, e2))
        out += np.stack([np.bincount(t[:, k], angle * fn[:, i], minlength=len(v)) for i in range(3)], axis=1)
    return out


def vertex_normals(vertices, triangles) -> np.ndarray:
    """Angle-weighted unit vertex normals (p, 3); zero for vertices in no triangle."""
    v, t = _mesh(vertices, triangles)
    return _unit(_angle_weighted(v, t, triangle_normals(v, t)))


def enclosed_volume(points, triangles) -> float:
    """Signed volume enclosed by a closed triangle mesh, by the divergence theorem (mm^3).

    Positive for an outward (counter-clockwise seen from outside) mesh, negative for an
    inward one; taken relative to the mean point, for accuracy far from the origin.
    Meaningless for an open mesh.

    Parameters
    ----------
    points : (n, 3) float array
    triangles : (m, 3) int array
    """
    points = np.asarray(points, dtype=np.float64)
    origin = points.mean(axis=0) if len(points) else np.zeros(3)
    a, b, c = (points[np.asarray(triangles)[:, k]] - origin for k in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)
