"""Compiled inner loops of the closest-point and nearby-pair searches (numba).

:func:`thickwall.mesh.geometry.closest_points` descends a bounding volume hierarchy of
the triangles (:func:`build_bvh`, :func:`bvh_closest`) and tests every triangle it cannot
rule out exactly; :func:`sphere_pairs` finds the triangles whose bounding spheres meet
(the candidates of the self-intersection and ray tests) in a hierarchy of the spheres.
Written as numpy array expressions, the exact test is some sixty passes over (3, N)
temporaries, about a microsecond a pair; here one pair is one pass of scalar code, and
the best triangle of each query is kept as the pairs go by. :func:`bvh_first_hits` casts
rays down the same hierarchy, nearer boxes first, and stops entering boxes beyond the
nearest hit so far. A box or a triangle's
bounding disk is skipped only when it is farther than the best so far, so pruning never
changes a result. Compiled on first use and cached on disk by numba (a compile cache:
results never depend on it). The descents let go of Python's lock (``nogil``), so that
:mod:`thickwall.mesh.threads` runs slices of their queries at once.

The test is Ericson's (*Real-Time Collision Detection*, 5.1.5): the Voronoi regions of
the triangle's corners, then its edges, then its face, the first that holds wins. A
degenerate triangle (collinear or collapsed corners, where a region's ratio is 0/0)
or a sliver (the sine of its angle at the first corner under 1e-5) is taken as its best
edge segment.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["closest_on_triangle", "best_triangles", "star_best", "build_bvh", "box_tree", "bvh_closest",
           "sphere_pairs", "bvh_first_hits", "BVH_LEAF"]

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


@njit(cache=True, inline="always")
def _to_triangle(p, v, t, c):
    """Distance from ``p`` to triangle ``c`` and the barycentric weights of its closest point."""
    a, b, cc = v[t[c, 0]], v[t[c, 1]], v[t[c, 2]]
    wu, wv, ww = closest_on_triangle(p, a, b, cc)
    x0 = wu * a[0] + wv * b[0] + ww * cc[0] - p[0]
    x1 = wu * a[1] + wv * b[1] + ww * cc[1] - p[1]
    x2 = wu * a[2] + wv * b[2] + ww * cc[2] - p[2]
    return np.sqrt(x0 * x0 + x1 * x1 + x2 * x2), wu, wv, ww


@njit(cache=True, inline="always")
def _disk_farther(p, c, cent, rad, normals, best):
    """Is triangle ``c``'s bounding disk (centre ``cent``, radius ``rad``, in the plane of
    ``normals``) farther from ``p`` than ``best``? An exact bound (with a margin for rounding)."""
    rx, ry, rz = p[0] - cent[c, 0], p[1] - cent[c, 1], p[2] - cent[c, 2]
    h = rx * normals[c, 0] + ry * normals[c, 1] + rz * normals[c, 2]
    rr = rx * rx + ry * ry + rz * rz
    lateral = max(np.sqrt(max(rr - h * h, 0.0)) - rad[c], 0.0)
    return h * h + lateral * lateral > best * best * (1.0 + 1e-9) + 1e-20 * rr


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
        if prune and _disk_farther(p, c, cent, rad, normals, dist[r]):
            continue
        d, wu, wv, ww = _to_triangle(p, v, t, c)
        if d < dist[r]:
            dist[r], tri[r] = d, c
            weights[r, 0], weights[r, 1], weights[r, 2] = wu, wv, ww


@njit(cache=True)
def star_best(q, v, t, idx, near, start, owner, cent, rad, normals, dist, tri, weights):
    """:func:`best_triangles` over the stars of each query's nearest vertices, pruned.

    Query ``idx[i]`` is tested against the triangles around each vertex ``u = near[i, j]``,
    in that order, each vertex's triangles ``owner[start[u]:start[u + 1]]`` in their order:
    the pairs, in the order, that ``best_triangles`` would be given after expanding them
    (so the same result), without building them. The pair's test is written out as in
    ``best_triangles``: one inlined helper for both made this loop 1.7 times slower.
    """
    for i in range(len(idx)):
        r = idx[i]
        p = q[r]
        for j in range(near.shape[1]):
            u = near[i, j]
            for a in range(start[u], start[u + 1]):
                c = owner[a]
                if _disk_farther(p, c, cent, rad, normals, dist[r]):
                    continue
                d, wu, wv, ww = _to_triangle(p, v, t, c)
                if d < dist[r]:
                    dist[r], tri[r] = d, c
                    weights[r, 0], weights[r, 1], weights[r, 2] = wu, wv, ww


# ----------------------------------------------------------------------------- bounding volume hierarchy

#: Most triangles in a leaf of the hierarchy.
BVH_LEAF = 8
#: Nodes a descent of the hierarchy keeps on its stack at most: each level pushes two and
#: pops one, and median splits keep the tree log2(m) deep, so 128 holds any mesh.
_STACK = 128


@njit(cache=True)
def build_bvh(v, t):
    """A bounding volume hierarchy of the triangles (m >= 1): :func:`box_tree` of their boxes,
    split at their centroids."""
    m = len(t)
    centre = np.empty((m, 3))
    tlo = np.empty((m, 3))
    thi = np.empty((m, 3))
    for c in range(m):
        for k in range(3):
            a, b, d = v[t[c, 0], k], v[t[c, 1], k], v[t[c, 2], k]
            tlo[c, k] = min(a, b, d)
            thi[c, k] = max(a, b, d)
            centre[c, k] = (a + b + d) / 3.0
    return box_tree(tlo, thi, centre)


@njit(cache=True)
def box_tree(tlo, thi, centre):
    """A bounding volume hierarchy of m >= 1 items given by their boxes ``tlo``, ``thi`` and
    centres (m, 3): axis-aligned boxes, split at the median centre of the longest axis until
    at most :data:`BVH_LEAF` items are left.

    Returns
    -------
    lo, hi : (k, 3) float arrays
        Each node's box.
    first, count : (k,) int arrays
        A leaf's items are ``order[first:first + count]``; an inner node has ``count`` 0
        and its children at ``first`` and ``first + 1``.
    order : (m,) int array
    """
    m = len(tlo)
    size = max(2 * m, 1)
    lo = np.empty((size, 3))
    hi = np.empty((size, 3))
    first = np.zeros(size, np.int64)
    count = np.zeros(size, np.int64)
    order = np.arange(m)
    # (node, begin, end) still to split
    stack = np.empty((size, 3), np.int64)
    stack[0, 0], stack[0, 1], stack[0, 2] = 0, 0, m
    depth, nodes = 1, 1
    while depth:
        depth -= 1
        node, begin, end = stack[depth, 0], stack[depth, 1], stack[depth, 2]
        clo = np.full(3, np.inf)
        chi = np.full(3, -np.inf)
        for s in range(begin, end):
            c = order[s]
            for k in range(3):
                lo_k, hi_k = tlo[c, k], thi[c, k]
                if s == begin or lo_k < lo[node, k]:
                    lo[node, k] = lo_k
                if s == begin or hi_k > hi[node, k]:
                    hi[node, k] = hi_k
                clo[k] = min(clo[k], centre[c, k])
                chi[k] = max(chi[k], centre[c, k])
        if end - begin <= BVH_LEAF:
            first[node], count[node] = begin, end - begin
            continue
        axis = 0
        for k in range(1, 3):
            if chi[k] - clo[k] > chi[axis] - clo[axis]:
                axis = k
        part = order[begin:end]
        order[begin:end] = part[np.argsort(centre[part, axis], kind="mergesort")]
        middle = (begin + end) // 2
        first[node], count[node] = nodes, 0
        stack[depth, 0], stack[depth, 1], stack[depth, 2] = nodes, begin, middle
        stack[depth + 1, 0], stack[depth + 1, 1], stack[depth + 1, 2] = nodes + 1, middle, end
        depth += 2
        nodes += 2
    return lo[:nodes].copy(), hi[:nodes].copy(), first[:nodes].copy(), count[:nodes].copy(), order


@njit(cache=True, inline="always")
def _box_distance2(p, lo, hi, node):
    """Squared distance from point ``p`` to the box of ``node`` (0 inside it)."""
    d2 = 0.0
    for k in range(3):
        if p[k] < lo[node, k]:
            e = lo[node, k] - p[k]
            d2 += e * e
        elif p[k] > hi[node, k]:
            e = p[k] - hi[node, k]
            d2 += e * e
    return d2


@njit(cache=True, nogil=True)
def bvh_closest(q, v, t, lo, hi, first, count, order, cent, rad, normals, dist, tri, weights):
    """The nearest triangle of each query by a best-first descent of the hierarchy.

    ``dist`` (n,), ``tri`` (n,) and ``weights`` (n, 3) are filled in place: the distance,
    the triangle (the first met among equally near ones) and the closest point's
    barycentric weights. A box farther than the best distance so far is not entered, and
    in a leaf a triangle whose bounding disk (``cent``, ``rad`` in the plane of ``normals``,
    as :func:`best_triangles` prunes) is farther is not tested: both bounds are exact, so
    the result is the nearest triangle of all, as a test of every pair would find.
    """
    stack = np.empty(_STACK, np.int64)
    for r in range(len(q)):
        p = q[r]
        best = np.inf
        best_tri = 0
        wu_best, wv_best, ww_best = 1.0, 0.0, 0.0
        stack[0] = 0
        depth = 1
        while depth:
            depth -= 1
            node = stack[depth]
            if _box_distance2(p, lo, hi, node) >= best * best:
                continue
            if count[node] > 0:
                for s in range(first[node], first[node] + count[node]):
                    c = order[s]
                    if _disk_farther(p, c, cent, rad, normals, best):
                        continue
                    d, wu, wv, ww = _to_triangle(p, v, t, c)
                    if d < best:
                        best, best_tri = d, c
                        wu_best, wv_best, ww_best = wu, wv, ww
                continue
            left, right = first[node], first[node] + 1
            dl, dr = _box_distance2(p, lo, hi, left), _box_distance2(p, lo, hi, right)
            # the nearer child on top: it is searched first and its best prunes the other
            if dl <= dr:
                stack[depth], stack[depth + 1] = right, left
            else:
                stack[depth], stack[depth + 1] = left, right
            depth += 2
        dist[r], tri[r] = best, best_tri
        weights[r, 0], weights[r, 1], weights[r, 2] = wu_best, wv_best, ww_best


@njit(cache=True, nogil=True)
def sphere_pairs(ca, ra, cb, rb, lo, hi, first, count, order, same, offset=0):
    """All (i, j) with ``|ca[i] - cb[j]| <= ra[i] + rb[j]``, by a descent of :func:`box_tree`
    of the spheres ``cb``, ``rb`` (their boxes ``cb -+ rb``) for each sphere of ``ca``; with
    ``same`` (``cb`` is ``ca``), only ``j > i``. (k, 2) int array, by ``i`` and otherwise in no
    particular order. ``ca``, ``ra`` may be the rows from ``offset`` on of the first set: ``i``
    is then counted from ``offset`` (so a call on consecutive slices, put together, is the call
    on the whole).

    A box farther from ``ca[i]`` than ``ra[i]`` (with a margin for rounding) holds no sphere
    that meets it, so none is missed.
    """
    out = np.empty((max(16, len(ca)), 2), np.int64)
    found = 0
    stack = np.empty(_STACK, np.int64)
    for r in range(len(ca)):
        p = ca[r]
        i = r + offset
        reach = ra[r] * ra[r] * (1.0 + 1e-9) + 1e-300
        stack[0] = 0
        depth = 1
        while depth:
            depth -= 1
            node = stack[depth]
            if _box_distance2(p, lo, hi, node) > reach:
                continue
            if count[node] > 0:
                for s in range(first[node], first[node] + count[node]):
                    j = order[s]
                    if same and j <= i:
                        continue
                    dx, dy, dz = p[0] - cb[j, 0], p[1] - cb[j, 1], p[2] - cb[j, 2]
                    if np.sqrt(dx * dx + dy * dy + dz * dz) <= ra[r] + rb[j]:
                        if found == len(out):
                            grown = np.empty((2 * len(out), 2), np.int64)
                            grown[:found] = out[:found]
                            out = grown
                        out[found, 0], out[found, 1] = i, j
                        found += 1
                continue
            stack[depth], stack[depth + 1] = first[node], first[node] + 1
            depth += 2
    return out[:found].copy()


@njit(cache=True, inline="always")
def _slab_enter(o, inv, flat, lo, hi, node, pad, t0, t1):
    """Ray parameter where the ray ``o + t d`` (``inv`` = 1 / d, ``flat`` where d is 0) enters
    the box of ``node`` grown by ``pad``, within ``[t0, t1]``; ``inf`` if it misses it there."""
    for k in range(3):
        a, b = lo[node, k] - pad, hi[node, k] + pad
        if flat[k]:
            if o[k] < a or o[k] > b:
                return np.inf
            continue
        ta, tb = (a - o[k]) * inv[k], (b - o[k]) * inv[k]
        if ta > tb:
            ta, tb = tb, ta
        if ta > t0:
            t0 = ta
        if tb < t1:
            t1 = tb
        if t0 > t1:
            return np.inf
    return t0


@njit(cache=True)
def bvh_first_hits(o, d, lmax, ignore, v, t, lo, hi, first, count, order, pad, exits_only, out):
    """The first triangle hit by each unit ray ``o + s d`` (n, 3) with ``s`` in
    ``(ignore, lmax[r]]``, by Moeller-Trumbore, descending :func:`build_bvh`'s hierarchy.

    ``out`` (n,) is filled in place: the ray parameter of the first hit, ``inf`` if none. A
    box (grown by ``pad``, which bounds the barycentric tolerance's reach outside a triangle)
    is entered only if the ray meets it before the nearest hit so far, so the result is the
    nearest hit of all. The test is :func:`thickwall.mesh.intersect._moller_trumbore`'s:
    barycentric tolerance 1e-10, rays in a triangle's plane (``|det|`` under 1e-12 of the
    edges' product) miss it, and with ``exits_only`` only triangles the ray leaves through
    (``det < 0``) count.
    """
    eps = 1e-10
    stack = np.empty(_STACK, np.int64)
    enter = np.empty(_STACK)
    inv = np.empty(3)
    flat = np.zeros(3, np.bool_)
    for r in range(len(o)):
        p, q = o[r], d[r]
        for k in range(3):
            flat[k] = q[k] == 0.0
            inv[k] = 1.0 / q[k] if not flat[k] else 0.0
        best = np.inf
        limit = lmax[r]
        stack[0] = 0
        enter[0] = _slab_enter(p, inv, flat, lo, hi, 0, pad, ignore - pad, limit + pad)
        depth = 1 if enter[0] < np.inf else 0
        while depth:
            depth -= 1
            node = stack[depth]
            if enter[depth] > best:
                continue
            if count[node] > 0:
                for s in range(first[node], first[node] + count[node]):
                    c = order[s]
                    ia, ib, ic = t[c, 0], t[c, 1], t[c, 2]
                    e1x, e1y, e1z = v[ib, 0] - v[ia, 0], v[ib, 1] - v[ia, 1], v[ib, 2] - v[ia, 2]
                    e2x, e2y, e2z = v[ic, 0] - v[ia, 0], v[ic, 1] - v[ia, 1], v[ic, 2] - v[ia, 2]
                    sx, sy, sz = p[0] - v[ia, 0], p[1] - v[ia, 1], p[2] - v[ia, 2]
                    # p = d x e2, qv = s x e1
                    px, py, pz = q[1] * e2z - q[2] * e2y, q[2] * e2x - q[0] * e2z, q[0] * e2y - q[1] * e2x
                    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
                    det = e1x * px + e1y * py + e1z * pz
                    if exits_only and not det < 0.0:
                        continue
                    size = np.sqrt((e1x * e1x + e1y * e1y + e1z * e1z) * (e2x * e2x + e2y * e2y + e2z * e2z))
                    if not abs(det) > 1e-12 * size:
                        continue
                    u = (sx * px + sy * py + sz * pz) / det
                    w = (q[0] * qx + q[1] * qy + q[2] * qz) / det
                    if not (u >= -eps and w >= -eps and u + w <= 1.0 + eps):
                        continue
                    hit = (e2x * qx + e2y * qy + e2z * qz) / det
                    if hit > ignore and hit <= limit and hit < best:
                        best = hit
                continue
            left, right = first[node], first[node] + 1
            top = min(best, limit) + pad
            el = _slab_enter(p, inv, flat, lo, hi, left, pad, ignore - pad, top)
            er = _slab_enter(p, inv, flat, lo, hi, right, pad, ignore - pad, top)
            # the nearer child on top: it is searched first and its hit prunes the other
            if el > er:
                left, right, el, er = right, left, er, el
            if er < np.inf:
                stack[depth], enter[depth] = right, er
                depth += 1
            if el < np.inf:
                stack[depth], enter[depth] = left, el
                depth += 1
        out[r] = best
