"""Triangles to an all-quad mesh: pair triangles into quads, then split every face once.

A triangle mesh becomes all-quad by one Catmull-Clark-like split: every face (triangle or
quad) gets a node at its centroid and one at each edge's midpoint, and each of its
corners becomes a quad ``(corner, mid of next edge, centroid, mid of previous edge)``.
Split alone, a triangle gives three kites with corners near 60 and 120 degrees, and each
old vertex keeps its valence (about 6). So first the triangles are **paired**: two
triangles sharing an edge become one quad where that quad is convex, nearly planar and
has no corner far from a right angle (greedy on the best pairs first); their split gives
four near-square quads around a valence-4 centre. Triangles left unpaired are split in
three. The result is open where the input is open, with the input's orientation.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pair_triangles", "split_faces", "MIN_PAIR_SINE"]

#: Two triangles are paired only if every corner of their quad has at least this sine (about 35 degrees).
MIN_PAIR_SINE = 0.57


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def pair_triangles(points: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pair triangles across shared edges into good quads.

    Parameters
    ----------
    points : (n, 3) float array
    triangles : (m, 3) int array, consistently oriented

    Returns
    -------
    quads : (q, 4) int array
        ``(a, b, d, c)`` for triangles ``(a, b, c)`` and ``(c, b, d)``: same orientation.
    triangles : (m - 2 q, 3) int array
        The triangles left unpaired.
    """
    p = np.asarray(points, np.float64)
    t = np.asarray(triangles, np.int64)
    m = len(t)
    local = np.stack([t, np.roll(t, -1, axis=1)], axis=2).reshape(-1, 2)       # edge k of triangle f: row 3 f + k
    _, edge_id, counts = np.unique(np.sort(local, axis=1), axis=0, return_inverse=True, return_counts=True)
    edge_id = edge_id.ravel()
    rows = np.flatnonzero(counts[edge_id] == 2)
    order = rows[np.argsort(edge_id[rows], kind="stable")].reshape(-1, 2)     # the two uses of each inner edge
    f1, k1, f2, k2 = order[:, 0] // 3, order[:, 0] % 3, order[:, 1] // 3, order[:, 1] % 3
    a, b, c = t[f1, (k1 + 2) % 3], t[f1, k1], t[f1, (k1 + 1) % 3]
    d = t[f2, (k2 + 2) % 3]
    quads = np.stack([a, b, d, c], axis=1)
    fine = (t[f2, k2] == c) & (t[f2, (k2 + 1) % 3] == b)                      # opposite directions: oriented
    q = p[quads]
    normal = _unit(np.cross(p[b] - p[a], p[c] - p[a]) + np.cross(p[b] - p[c], p[d] - p[c]))
    e_next, e_prev = np.roll(q, -1, axis=1) - q, np.roll(q, 1, axis=1) - q
    sines = np.einsum("qck,qk->qc", np.cross(e_next, e_prev), normal) \
        / np.maximum(np.linalg.norm(e_next, axis=2) * np.linalg.norm(e_prev, axis=2), 1e-300)
    n1 = _unit(np.cross(p[b] - p[a], p[c] - p[a]))
    n2 = _unit(np.cross(p[b] - p[c], p[d] - p[c]))
    score = np.where(fine & (np.einsum("qk,qk->q", n1, n2) > 0.9), sines.min(axis=1), -np.inf)
    used = np.zeros(m, bool)
    chosen = []
    for e in np.argsort(-score, kind="stable"):
        if score[e] < MIN_PAIR_SINE:
            break
        if not used[f1[e]] and not used[f2[e]]:
            used[f1[e]] = used[f2[e]] = True
            chosen.append(e)
    chosen = np.asarray(chosen, np.int64)
    return quads[chosen].reshape(-1, 4), t[~used]


def split_faces(points: np.ndarray, faces: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Split every face once into quads: centroid, edge midpoints, one quad per corner.

    Parameters
    ----------
    points : (n, 3) float array
    faces : list of (m_k, k) int arrays
        Faces of ``k`` corners each (triangles, quads), consistently oriented.

    Returns
    -------
    points : (n + e + f, 3) float array
        The vertices, then the ``e`` edge midpoints, then the ``f`` face centroids.
    quads : (sum k m_k, 4) int array
        With the faces' orientation.
    """
    p = np.asarray(points, np.float64)
    faces = [np.asarray(f, np.int64).reshape(-1, f.shape[1] if np.ndim(f) == 2 else 3) for f in faces]
    n = len(p)
    edges = np.concatenate([np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2) for f in faces])
    unique, edge_id = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True)
    edge_id = edge_id.ravel()
    out = [p, p[unique].mean(axis=1)]
    quads = []
    start, centre = 0, n + len(unique)
    for f in faces:
        m, k = f.shape
        mid = n + edge_id[start:start + m * k].reshape(m, k)            # mid[:, j]: edge (f[j], f[j+1])
        centres = centre + np.arange(m)
        quads += [np.stack([f[:, j], mid[:, j], centres, mid[:, (j - 1) % k]], axis=1) for j in range(k)]
        out.append(p[f].mean(axis=1))
        start, centre = start + m * k, centre + m
    return np.concatenate(out), np.concatenate(quads) if quads else np.zeros((0, 4), np.int64)
