"""Compiled inner loop of the closest-point search (numba).

:func:`thickwall.mesh.geometry.closest_points` prunes candidate triangles with k-d trees
and then tests every (query, triangle) pair that is left exactly. Written as numpy array
expressions, the exact test is some sixty passes over (3, N) temporaries, about a
microsecond a pair; the remeshed path asks it for tens of millions of pairs on a long
colon. Here one pair is one pass of scalar code, and the best triangle of each query is
kept as the pairs go by instead of being sorted out afterwards. Compiled on first use
and cached on disk by numba (a compile cache: results never depend on it).

The test is Ericson's (*Real-Time Collision Detection*, 5.1.5): the Voronoi regions of
the triangle's corners, then its edges, then its face, the first that holds wins. A
degenerate triangle (collinear or collapsed corners, where a region's ratio is 0/0)
or a sliver (the sine of its angle at the first corner under 1e-5) is taken as its best
edge segment.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["closest_on_triangle", "best_triangles"]

#: A triangle whose angle at ``a`` has a squared sine at most this is a sliver: its
#: region tests lose their digits, so it is taken as its three edges, which are within
#: its height (under 1e-5 of its edges) of every point of it.
SLIVER = 1e-10


@njit(cache=True)
def _edge_fallback(p, a, b, c):
    """Barycentric weights of the closest point on the three edge segments of ``abc``."""
    best, out = np.inf, (1.0, 0.0, 0.0)
    for e in range(3):          # local edge e joins corners (e + 1) % 3 and (e + 2) % 3
        i, j = (e + 1) % 3, (e + 2) % 3
        pi = a if i == 0 else (b if i == 1 else c)
        pj = a if j == 0 else (b if j == 1 else c)
        ex, ey, ez = pj[0] - pi[0], pj[1] - pi[1], pj[2] - pi[2]
        rx, ry, rz = p[0] - pi[0], p[1] - pi[1], p[2] - pi[2]
        ee = ex * ex + ey * ey + ez * ez
        s = (rx * ex + ry * ey + rz * ez) / ee if ee > 0 else 0.0
        s = min(max(s, 0.0), 1.0)
        dx, dy, dz = rx - s * ex, ry - s * ey, rz - s * ez
        d = dx * dx + dy * dy + dz * dz
        if d < best:
            best = d
            w = [0.0, 0.0, 0.0]
            w[i], w[j] = 1.0 - s, s
            out = (w[0], w[1], w[2])
    return out


@njit(cache=True)
def closest_on_triangle(p, a, b, c):
    """Barycentric weights ``(u, v, w)`` of the point of triangle ``abc`` closest to ``p``.

    ``p``, ``a``, ``b``, ``c`` are length-3 float arrays; the point is ``u a + v b + w c``.
    """
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    nx, ny, nz = aby * acz - abz * acy, abz * acx - abx * acz, abx * acy - aby * acx
    if nx * nx + ny * ny + nz * nz <= SLIVER * (abx * abx + aby * aby + abz * abz) * (acx * acx + acy * acy + acz * acz):
        return _edge_fallback(p, a, b, c)                         # the region tests would be noise
    apx, apy, apz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0                                      # corner A
    bpx, bpy, bpz = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0                                      # corner B
    vc = d1 * d4 - d3 * d2
    # Past the sliver test every ratio below has a positive denominator in exact arithmetic;
    # the checks catch its rounding to zero for queries ~1e16 times the triangle's size away.
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:                     # edge AB
        s = d1 / (d1 - d3) if d1 != d3 else np.nan
        return (1.0 - s, s, 0.0) if np.isfinite(s) else _edge_fallback(p, a, b, c)
    cpx, cpy, cpz = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0                                      # corner C
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:                     # edge CA
        s = d2 / (d2 - d6) if d2 != d6 else np.nan
        return (1.0 - s, 0.0, s) if np.isfinite(s) else _edge_fallback(p, a, b, c)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 >= d3 and d5 >= d6:                       # edge BC
        den = (d4 - d3) + (d5 - d6)
        s = (d4 - d3) / den if den != 0.0 else np.nan
        return (0.0, 1.0 - s, s) if np.isfinite(s) else _edge_fallback(p, a, b, c)
    den = va + vb + vc                                            # face
    if den == 0.0 or not np.isfinite(den):
        return _edge_fallback(p, a, b, c)
    u, v, w = va / den, vb / den, vc / den
    if not (np.isfinite(u) and np.isfinite(v) and np.isfinite(w)):
        return _edge_fallback(p, a, b, c)
    return u, v, w


@njit(cache=True)
def best_triangles(q, v, t, rows, cand, cent, rad, normals, prune, dist, tri, weights):
    """Test the pairs ``(q[rows[i]], t[cand[i]])`` and keep each query's nearest triangle.

    ``dist`` (n,), ``tri`` (n,) and ``weights`` (n, 3) hold each query's best so far and
    are updated in place: a pair replaces it only when strictly nearer, so among equally
    near triangles the first tested stays. With ``prune``, a pair whose triangle's
    bounding disk (centre ``cent``, radius ``rad``, in the plane of ``normals``) is farther
    than the query's best is skipped without the exact test; the bound is exact, so
    pruning never changes the result.
    """
    for i in range(len(rows)):
        r, c = rows[i], cand[i]
        p = q[r]
        if prune:
            rx, ry, rz = p[0] - cent[c, 0], p[1] - cent[c, 1], p[2] - cent[c, 2]
            h = rx * normals[c, 0] + ry * normals[c, 1] + rz * normals[c, 2]
            rr = rx * rx + ry * ry + rz * rz
            lateral = max(np.sqrt(max(rr - h * h, 0.0)) - rad[c], 0.0)
            if h * h + lateral * lateral > dist[r] * dist[r] * (1.0 + 1e-9) + 1e-20 * rr:   # + rounding
                continue
        a, b, cc = v[t[c, 0]], v[t[c, 1]], v[t[c, 2]]
        wu, wv, ww = closest_on_triangle(p, a, b, cc)
        x0 = wu * a[0] + wv * b[0] + ww * cc[0] - p[0]
        x1 = wu * a[1] + wv * b[1] + ww * cc[1] - p[1]
        x2 = wu * a[2] + wv * b[2] + ww * cc[2] - p[2]
        d = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if d < dist[r]:
            dist[r], tri[r] = d, c
            weights[r, 0], weights[r, 1], weights[r, 2] = wu, wv, ww
