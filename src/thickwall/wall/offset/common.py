"""Pieces shared by the offset methods."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["inner_normals", "quad_normals", "quads_keep_orientation", "column_directions",
           "column_directions_reference", "crease_cells"]


def quad_normals(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Unnormalised quad normals ``(p2 - p0) x (p3 - p1)``: (m, 3) float array."""
    p = points[quads]
    return np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])


def inner_normals(points: np.ndarray, quads: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Area-weighted node normals of a quad mesh, (n, 3); ``fallback`` where they vanish."""
    face = quad_normals(points, quads)
    acc = np.zeros_like(points)
    for c in range(4):
        np.add.at(acc, quads[:, c], face)
    norm = np.linalg.norm(acc, axis=1)
    ok = norm > 1e-12
    out = np.array(fallback, dtype=float, copy=True)
    out[ok] = acc[ok] / norm[ok, None]
    return out


def quads_keep_orientation(points: np.ndarray, quads: np.ndarray, reference_normals: np.ndarray,
                           min_sine: float) -> np.ndarray:
    """Quads whose every corner turns the right way by at least ``asin(min_sine)``.

    Parameters
    ----------
    points : (n, 3) float array
    quads : (m, 4) int array
    reference_normals : (m, 3) float array
        Outward normal of each quad on the outer surface (any length).
    min_sine : float
        Smallest accepted sine of a corner angle, measured about the reference normal.

    Returns
    -------
    (m,) bool array
    """
    p = points[quads]
    nxt = np.roll(p, -1, axis=1) - p
    prev = np.roll(p, 1, axis=1) - p
    ref = reference_normals / np.linalg.norm(reference_normals, axis=1, keepdims=True)
    turn = np.einsum("mck,mk->mc", np.cross(nxt, prev), ref)
    scale = np.linalg.norm(nxt, axis=2) * np.linalg.norm(prev, axis=2)
    return np.all(turn > min_sine * scale, axis=1)


def column_directions(points: np.ndarray, normals: np.ndarray, springs: np.ndarray, thickness: np.ndarray,
                      focus: float, rounds: int = 200) -> np.ndarray:
    """:func:`column_directions_reference`, compiled (:func:`_directions_kernel`: one pass over the
    springs per round instead of some twenty array operations; on the rectum phantom's 3.5K
    particles 200 rounds took 0.2-0.37 s, a third to a half of its mass-spring offset)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    springs = np.ascontiguousarray(springs, dtype=np.int64)
    i, j = springs[:, 0], springs[:, 1]
    vec = points[j] - points[i]
    length2 = np.einsum("ek,ek->e", vec, vec)
    weight = 1.0 / np.sqrt(np.maximum(length2, 1e-24))
    total_weight = np.maximum(np.bincount(springs.ravel(), np.r_[weight, weight], len(points)), 1e-300)
    depth = 0.5 * (np.asarray(thickness, dtype=np.float64)[i] + np.asarray(thickness, dtype=np.float64)[j])
    m = np.array(normals, dtype=np.float64, copy=True, order="C")
    _directions_kernel(m, springs, vec, length2, weight, total_weight, depth, float(focus), int(rounds))
    return m


@njit(cache=True)
def _directions_kernel(m, springs, vec, length2, weight, total_weight, depth, focus, rounds):
    """The rounds of :func:`column_directions_reference` on ``m`` (n, 3), in place, in its order of sums."""
    n, e = len(m), len(springs)
    bad = np.zeros(n, np.bool_)
    spread = np.zeros(n, np.bool_)
    total_i = np.zeros((n, 3))
    total_j = np.zeros((n, 3))
    for _ in range(rounds):
        bad[:] = False
        any_converging = False
        for s in range(e):
            a, b = springs[s, 0], springs[s, 1]
            c = ((m[b, 0] - m[a, 0]) * vec[s, 0] + (m[b, 1] - m[a, 1]) * vec[s, 1]
                 + (m[b, 2] - m[a, 2]) * vec[s, 2]) / length2[s] * depth[s]
            if c > focus:
                bad[a] = True
                bad[b] = True
                any_converging = True
        if not any_converging:
            break
        spread[:] = bad
        for s in range(e):
            a, b = springs[s, 0], springs[s, 1]
            if bad[a] or bad[b]:
                spread[a] = True
                spread[b] = True
        total_i[:] = 0.0
        total_j[:] = 0.0
        for s in range(e):
            a, b = springs[s, 0], springs[s, 1]
            if spread[a]:
                for k in range(3):
                    total_i[a, k] += weight[s] * m[b, k]
            if spread[b]:
                for k in range(3):
                    total_j[b, k] += weight[s] * m[a, k]
        for p in range(n):
            if spread[p]:
                x = (total_i[p, 0] + total_j[p, 0]) / total_weight[p]
                y = (total_i[p, 1] + total_j[p, 1]) / total_weight[p]
                z = (total_i[p, 2] + total_j[p, 2]) / total_weight[p]
                size = np.sqrt(x * x + y * y + z * z)
                m[p, 0], m[p, 1], m[p, 2] = x / size, y / size, z / size


def column_directions_reference(points: np.ndarray, normals: np.ndarray, springs: np.ndarray,
                                thickness: np.ndarray, focus: float, rounds: int = 200) -> np.ndarray:
    """Unit directions (n, 3) along which the particles are driven: the outer normals,
    smoothed where they converge faster than to a focus at depth ``thickness / focus``.

    Along the outer normals, columns over a convex edge of curvature radius ``r`` meet at
    depth ``r``; where ``r`` is below the wall, a particle driven down its normal reaches
    that focus first, its inner edges turn parallel to its column and the guard holds it
    there, short of the wall (the inner level set at depth ``t`` exists, with a crease, but
    is reached only by columns that lean towards it). The directions are the normals
    averaged with their neighbours' (weighted by inverse distance), round after round,
    at the nodes of springs whose normal field converges too fast
    (``(m_j - m_i) . (x_j - x_i) / |x_j - x_i|^2 * t > focus``) and at their neighbours,
    so the turn of the normal is spread over an arc of radius up to ``t / focus``: the
    columns then converge to a crease below the wall, not at the edge's centre of
    curvature, and the cells keep an inner face. Elsewhere they are the normals.

    Parameters
    ----------
    points, normals : (n, 3) float arrays
        Outer nodes and their outward unit normals.
    springs : (e, 2) int array
        Neighbour pairs (any quad mesh: edges and diagonals of its quads).
    thickness : (n,) float array
    focus : float
        Largest accepted ``depth x convergence``, in (0, 1).
    rounds : int
        Most smoothing rounds (each spreads the turn a ring or two further; on uneven
        meshes the focus may not be reached within them, only approached).

    Returns
    -------
    (n, 3) float array, inward-pointing when negated, unit length.
    """
    m = np.array(normals, dtype=float, copy=True)
    i, j = springs[:, 0], springs[:, 1]
    vec = points[j] - points[i]
    length2 = np.einsum("ek,ek->e", vec, vec)
    depth = 0.5 * (thickness[i] + thickness[j])
    # Neighbours weigh by the inverse of their distance, so the turn of the directions is
    # spread evenly per millimetre, not per node, on meshes of uneven spacing.
    weight = 1.0 / np.sqrt(np.maximum(length2, 1e-24))
    total_weight = np.maximum(np.bincount(springs.ravel(), np.r_[weight, weight], len(m)), 1e-300)
    for _ in range(rounds):
        converging = np.einsum("ek,ek->e", m[j] - m[i], vec) / length2 * depth > focus
        if not converging.any():
            break
        # the nodes of those springs and their neighbours, so the turn spreads outwards
        bad = np.zeros(len(m), bool)
        bad[springs[converging]] = True
        bad[springs[bad[i] | bad[j]]] = True
        nodes = np.flatnonzero(bad)
        # weighted sums of the neighbours' directions (a bincount per axis: far faster than np.add.at)
        total = np.stack([np.bincount(i, weight * m[j, k], len(m)) + np.bincount(j, weight * m[i, k], len(m))
                          for k in range(3)], axis=1)
        moved = total[nodes] / total_weight[nodes, None]
        m[nodes] = moved / np.linalg.norm(moved, axis=1, keepdims=True)
    return m


def crease_cells(outer: np.ndarray, columns: np.ndarray, thickness: np.ndarray, quads: np.ndarray,
                 reference_normals: np.ndarray, ratio: float) -> np.ndarray:
    """(m,) bool: the cells over a crease of the inner level set.

    Their columns, followed straight down to the full thickness, bound an inner quad of
    less than ``ratio`` times the outer quad's area (projected on its normal): the organ
    is sharper than the wall there (convex edges under about ``t``; ``focus`` lets columns
    converge at most to half the width each way). The inner surface that reaches depth
    ``t`` narrows towards the crease, so such cells are guarded at ``crease_jacobian``
    instead of ``min_jacobian``.
    """
    def area(points):
        q = points[quads]
        return 0.5 * np.einsum("mk,mk->m", np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1]), reference_normals)

    return area(outer - thickness[:, None] * columns) < ratio * area(outer)
