"""Rays and intersections on triangle meshes: first hits, self-intersections, crossings.

The same conventions as :mod:`thickwall.mesh.geometry` (row-major ``vertices`` (p, 3) and
``triangles`` (m, 3), candidates pruned by bounding spheres, every candidate tested
exactly, work in chunks).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .geometry import (_BUDGET, _LOCAL_EDGES, _chunks, _cross, _dot, _mesh, _overlap_pairs, _points,
                       _spheres)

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
    # clip each ray to the mesh's bounding sphere, cover it with spheres about as large as
    # the triangles and test the triangles whose bounding sphere meets one of them
    cent, rad = _spheres(v, t)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    big = np.linalg.norm(v - centre, axis=1).max()
    pad = 1e-9 * (big + np.abs(centre).max())
    along = np.einsum("ij,ij->i", centre - o, d)
    h2 = (big + pad) ** 2 - np.sum((o + along[:, None] * d - centre) ** 2, axis=1)
    t_lo = np.maximum(along - np.sqrt(np.maximum(h2, 0)), max(float(ignore_within), 0.0))
    t_hi = np.where(h2 >= 0, np.minimum(along + np.sqrt(np.maximum(h2, 0)), lmax), -np.inf)
    rays = np.flatnonzero(t_lo <= t_hi)
    step = 2 * max(float(np.quantile(rad, 0.98)), 1e-300)
    n_s = np.clip(np.ceil((t_hi[rays] - t_lo[rays]) / step), 1, 4096).astype(np.int64)
    for chunk in _chunks(n_s, 4 * _BUDGET):
        ns = n_s[chunk]
        owner = np.repeat(rays[chunk], ns)
        j = np.arange(len(owner)) - np.repeat(np.cumsum(ns) - ns, ns)
        length = (t_hi[owner] - t_lo[owner]) / np.repeat(ns, ns)
        centres = o[owner] + d[owner] * (t_lo[owner] + (j + 0.5) * length)[:, None]
        pairs = _overlap_pairs(centres, 0.5 * length * (1 + 1e-12) + pad, cent, rad)
        key = np.unique(owner[pairs[:, 0]] * len(t) + pairs[:, 1])
        ray, tri = key // len(t), key % len(t)
        hit = _moller_trumbore(o[ray].T, d[ray].T, *(v[t[tri, k]].T for k in range(3)), exits_only=exits_only)
        ok = (hit > ignore_within) & (hit <= lmax[ray])
        np.minimum.at(out, ray[ok], hit[ok])
    return out


def _moller_trumbore(o, d, a, b, c, eps=1e-10, exits_only=False):
    """Ray parameter of the hit of rays (3, N) with triangles (3, N); nan where none.

    ``det = -d . (e1 x e2)`` is negative where the ray leaves through the triangle.
    """
    e1, e2, s = b - a, c - a, o - a
    p, qv = _cross(d, e2), _cross(s, e1)
    det = _dot(e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        u, w, hit = _dot(s, p) / det, _dot(d, qv) / det, _dot(e2, qv) / det
    ok = (np.abs(det) > 1e-12 * np.sqrt(_dot(e1, e1) * _dot(e2, e2))) & (u >= -eps) & (w >= -eps)
    if exits_only:
        ok &= det < 0
    return np.where(ok & (u + w <= 1 + eps), hit, np.nan)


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
