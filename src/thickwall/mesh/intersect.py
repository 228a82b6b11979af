"""Rays and intersections on triangle meshes: first hits, self-intersections, crossings.

The same conventions as :mod:`thickwall.mesh.geometry` (row-major ``vertices`` (p, 3) and
``triangles`` (m, 3), every candidate tested exactly). A ray descends the triangles'
bounding volume hierarchy, nearer boxes first, up to its nearest hit so far
(:func:`thickwall.mesh.kernels.bvh_first_hits`); it replaced covering each ray with
spheres and testing every triangle they met (the rays across the 40K-point rectum that
plan its wall: 0.55-0.59 s -> 0.36-0.37 s with the hierarchy built once). Crossing
triangles are found among those whose bounding spheres meet, in chunks.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .geometry import (_BUDGET, _LOCAL_EDGES, _cross, _dot, _mesh, _overlap_pairs, _points, _spheres,
                       triangle_hierarchy)
from .kernels import bvh_first_hits

__all__ = ["ray_hits", "self_intersections", "surfaces_intersect"]


def ray_hits(origins, directions, vertices, triangles, max_distance, ignore_within=1e-6,
             exits_only=False) -> np.ndarray:
    """Distance along each ray to the first triangle hit (Moeller-Trumbore).

    Parameters
    ----------
    origins, directions : (n, 3) float arrays
        Directions need not be unit (they are normalised) but must be non-zero.
    vertices, triangles : (p, 3) float and (m, 3) int arrays
    max_distance : float or (n,) float array
    ignore_within : float
        Hits at distances <= this are ignored (e.g. the surface a ray starts on).
    exits_only : bool
        Count only the triangles a ray leaves through (``direction . normal > 0``, the
        normal by the right-hand rule): on an outward closed mesh, the wall a ray from
        inside meets, not one it enters through (as where it starts a hair outside).

    Returns
    -------
    (n,) float array
        Distance of the first hit in ``(ignore_within, max_distance]``, ``np.inf`` if none.
        Edge hits count (barycentric tolerance 1e-10); rays in a triangle's plane do not.
    """
    v, t = _mesh(vertices, triangles)
    o, d = _points(origins, "origins"), _points(directions, "directions")
    norm = np.linalg.norm(d, axis=1)
    if len(d) != len(o) or np.any(norm == 0):
        raise InputError("directions must be non-zero, one per origin")
    d = d / norm[:, None]
    lmax = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (len(o),))
    if not np.all(np.isfinite(lmax)) or not ignore_within >= 0:
        raise InputError("max_distance must be finite and ignore_within >= 0")
    out = np.full(len(o), np.inf)
    if len(t) == 0 or len(o) == 0:
        return out
    # each ray descends the triangles' bounding volume hierarchy, nearer boxes first; the
    # boxes are grown by a margin over the barycentric tolerance's reach and rounding
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    pad = 1e-9 * (np.linalg.norm(v - centre, axis=1).max() + np.abs(centre).max())
    tree = triangle_hierarchy(np.ascontiguousarray(v), np.ascontiguousarray(t))
    bvh_first_hits(o, np.ascontiguousarray(d), np.ascontiguousarray(lmax), float(ignore_within), v, t, *tree,
                   pad, bool(exits_only), out)
    return out


def _triangle_pairs_intersect(p, q, tol=1e-9):
    """Whether triangles ``p[:, :, i]`` and ``q[:, :, i]`` (corner, xyz, pair) cross."""
    scale = np.max([np.sqrt(_dot(x[i] - x[j], x[i] - x[j])) for x in (p, q) for i, j in _LOCAL_EDGES], axis=0)
    eps, result, planes = tol * scale, np.zeros(p.shape[2], dtype=bool), []
    for x, y in ((p, q), (q, p)):                 # signed distances of y's corners to x's plane
        n = _cross(x[1] - x[0], x[2] - x[0])
        nn = _dot(n, n)
        with np.errstate(divide="ignore", invalid="ignore"):
            sd = np.where(nn > 0, np.stack([_dot(y[k] - x[0], n) for k in range(3)]) / np.sqrt(nn), 0.0)
        planes.append((x, y, n, nn, sd))            # degenerate triangles never cross
    live = np.flatnonzero(np.logical_and.reduce([np.any(sd > eps, axis=0) & np.any(sd < -eps, axis=0)
                                                 for *_, sd in planes]))
    for x, y, n, nn, sd in planes:
        x, y, n, nn, sd, e = x[..., live], y[..., live], n[:, live], nn[live], sd[:, live], eps[live]
        for i, j in _LOCAL_EDGES:                 # edge i-j of y against triangle x
            inside = ((sd[i] > e) & (sd[j] < -e)) | ((sd[i] < -e) & (sd[j] > e))
            pt = y[i] + np.divide(sd[i], sd[i] - sd[j], out=np.zeros_like(e), where=inside) * (y[j] - y[i])
            for u, w in _LOCAL_EDGES:
                inside &= _dot(_cross(x[u] - pt, x[w] - pt), n) > tol * nn
            result[live[inside]] = True
    return result


def _exact_pairs(va, ta, vb, tb, pairs):
    """The candidate ``pairs`` (k, 2) that cross, sorted."""
    keep = [_triangle_pairs_intersect(*(np.stack([x[f[pairs[s:s + _BUDGET, i], k]].T for k in range(3)])
                                        for i, (x, f) in enumerate(((va, ta), (vb, tb)))))
            for s in range(0, len(pairs), _BUDGET)]
    out = pairs[np.concatenate([np.zeros(0, dtype=bool)] + keep)].reshape(-1, 2)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def self_intersections(vertices, triangles) -> np.ndarray:
    """Pairs of triangles that cross each other and share no vertex.

    Same test as :func:`surfaces_intersect`; pairs sharing a vertex (folds along an
    edge or around a vertex) are never reported.

    Parameters
    ----------
    vertices, triangles : (p, 3) float and (m, 3) int arrays

    Returns
    -------
    (k, 2) int array
        Rows ``(i, j)`` with ``i < j``, sorted lexicographically.
    """
    v, t = _mesh(vertices, triangles)
    pairs = _overlap_pairs(*_spheres(v, t))
    shared = np.any(t[pairs[:, 0]][:, :, None] == t[pairs[:, 1]][:, None, :], axis=(1, 2))
    return _exact_pairs(v, t, v, t, pairs[~shared])


def surfaces_intersect(vertices_a, triangles_a, vertices_b, triangles_b) -> np.ndarray:
    """Pairs of crossing triangles between two meshes.

    Candidates are pairs whose bounding spheres overlap.  Two triangles cross when an
    edge of one crosses the other: both ends of the edge farther than 1e-9 x (longest
    edge of the pair) from its plane, the crossing point strictly inside (barycentric
    weights > 1e-9).  Touching contacts and coplanar overlaps are not reported.

    Parameters
    ----------
    vertices_a, triangles_a, vertices_b, triangles_b : (p, 3) float and (m, 3) int arrays

    Returns
    -------
    (k, 2) int array
        Rows ``(index in a, index in b)``, sorted lexicographically.
    """
    va, ta = _mesh(vertices_a, triangles_a)
    vb, tb = _mesh(vertices_b, triangles_b)
    return _exact_pairs(va, ta, vb, tb, _overlap_pairs(*_spheres(va, ta), *_spheres(vb, tb)))
