"""Better quads on a surface: each node moves where its worst corner is best, then back onto the surface.

Laplacian relaxation evens out a quad mesh's edge lengths but not its angles: next to a
ragged cut end, or around a node of valence 3 or 5, it leaves corners near 0 or 180
degrees, and a hexahedron over such a quad is close to degenerate. This is the local
optimisation of mesh smoothing by quality (as in Freitag's optimisation-based smoothing,
on a fixed set of trial moves instead of a gradient):

* the quality of a corner is its sine measured in the node's tangent plane,
  ``(a x b) . n / (|a| |b|)``: 1 for a right angle, 0 for a flat or zero angle, negative
  for a folded corner; a node's quality is the worst over the four corners of each quad
  around it (moving a node changes three corners of each of its quads);
* a node tries moves in its tangent plane (8 directions at two step sizes, plus the
  mean of its neighbours), keeps the best if it beats where it is, and is projected back
  onto the surface (rim nodes slide along the rim only, onto the rim polyline);
* the nodes that move together form an independent set (no two share a quad: Luby's
  rule on random priorities), so every accepted move is judged against fixed neighbours.
"""

from __future__ import annotations

import numpy as np

from ..mesh.topology import edge_adjacency, unique_edges

__all__ = ["optimise_quads", "corner_sines", "WORTH_MOVING"]

#: Nodes move only while a corner of one of their quads has a sine below this (30 or 150 degrees).
WORTH_MOVING = 0.5


def corner_sines(points: np.ndarray, quads: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Sine of each quad corner about the corner node's normal: (m, 4) float array."""
    p = points[quads]
    a = np.roll(p, -1, axis=1) - p
    b = np.roll(p, 1, axis=1) - p
    turn = np.einsum("mck,mck->mc", np.cross(a, b), normals[quads])
    return turn / np.maximum(np.linalg.norm(a, axis=2) * np.linalg.norm(b, axis=2), 1e-300)


def _node_quads(quads: np.ndarray, n: int) -> np.ndarray:
    """(n, k) quads around each node, padded with -1."""
    flat = quads.ravel()
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=n)
    width = int(counts.max()) if len(counts) else 0
    start = np.r_[0, np.cumsum(counts)[:-1]]
    rank = np.arange(len(flat)) - np.repeat(start, counts)
    table = np.full((n, width), -1, np.int64)
    table[flat[order], rank] = order // 4
    return table


def _independent(active: np.ndarray, pairs: np.ndarray, rng) -> np.ndarray:
    """A subset of ``active`` nodes no two of which are paired (Luby: local maxima of random priorities)."""
    priority = rng.random(len(active)) + active          # inactive nodes never win
    best = priority.copy()
    np.maximum.at(best, pairs[:, 0], priority[pairs[:, 1]])
    np.maximum.at(best, pairs[:, 1], priority[pairs[:, 0]])
    return active & (priority >= best)


def optimise_quads(points: np.ndarray, quads: np.ndarray, normals: np.ndarray, project, fixed: np.ndarray,
                   rim_tangent: np.ndarray | None = None, project_rim=None, rounds: int = 20,
                   seed: int = 0) -> np.ndarray:
    """Raise the worst corner sine around each node by trial moves in its tangent plane.

    Parameters
    ----------
    points : (n, 3) float array
    quads : (m, 4) int array
        Outward (counter-clockwise seen along ``normals``).
    normals : (n, 3) float array
        Unit node normals (kept: the moves are small).
    project : callable((k, 3) points, (k, 3) normals) -> (k, 3) array
        Closest points on the surface; NaN where the closest point is not on the node's
        side of the surface (the move is then refused).
    fixed : (n,) bool array
        Nodes that stay.
    rim_tangent : (n, 3) float array, optional
        Unit rim direction at rim nodes, zero elsewhere: a rim node moves along it only,
        and is put back by ``project_rim``.
    project_rim : callable, optional
    rounds : int
    seed : int

    Returns
    -------
    (n, 3) float array
    """
    rng = np.random.default_rng(seed)
    x = np.array(points, np.float64)
    n = len(x)
    around = _node_quads(quads, n)
    pairs = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]],
                            quads[:, [0, 2]], quads[:, [1, 3]]])
    edges = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]]])
    edges = unique_edges(np.sort(edges, axis=1))
    adjacency = edge_adjacency(edges, n)
    valence = np.maximum(np.asarray(adjacency.sum(axis=1)).ravel(), 1)
    on_rim = np.zeros(n, bool) if rim_tangent is None else np.linalg.norm(rim_tangent, axis=1) > 0.5
    # Two tangent directions per node.
    helper = np.where(np.abs(normals[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    angles = 2 * np.pi * np.arange(8) / 8
    unit_moves = np.cos(angles)[None, :, None] * t1[:, None] + np.sin(angles)[None, :, None] * t2[:, None]
    if rim_tangent is not None:
        unit_moves[on_rim] = np.where((np.arange(8) % 2 == 0)[:, None], 1.0, -1.0)[None] * rim_tangent[on_rim][:, None]
    free = ~np.asarray(fixed, bool)

    def local_quality(nodes, trial):
        """Worst corner sine of the quads around ``nodes`` with each moved to ``trial`` (k, c, 3)."""
        q = around[nodes]                                   # (k, w)
        valid = q >= 0
        corners = quads[np.where(valid, q, 0)]              # (k, w, 4)
        p = x[corners]                                      # (k, w, 4, 3)
        is_node = corners == nodes[:, None, None]
        p = np.broadcast_to(p[:, None], (len(nodes), trial.shape[1]) + p.shape[1:]).copy()
        p = np.where(is_node[:, None, :, :, None], trial[:, :, None, None, :], p)
        a = np.roll(p, -1, axis=3) - p
        b = np.roll(p, 1, axis=3) - p
        nrm = normals[corners][:, None]
        s = np.einsum("kcwqd,kcwqd->kcwq", np.cross(a, b), nrm)
        s = s / np.maximum(np.linalg.norm(a, axis=4) * np.linalg.norm(b, axis=4), 1e-300)
        s = np.where(valid[:, None, :, None], s, np.inf)
        return s.min(axis=(2, 3))                           # (k, c)

    scale = np.zeros(n)
    for _ in range(rounds):
        # Local edge length (for the step sizes) and the nodes worth moving.
        lengths = np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)
        scale = np.bincount(edges.ravel(), np.r_[lengths, lengths], n) / valence
        sines = corner_sines(x, quads, normals)
        worst = np.full(n, np.inf)
        np.minimum.at(worst, quads.ravel(), np.repeat(sines.min(axis=1), 4))
        movers = _independent(free & (worst < WORTH_MOVING), pairs, rng)
        nodes = np.flatnonzero(movers)
        if len(nodes) == 0:
            break
        steps = np.array([0.08, 0.25])
        trial = x[nodes, None, None] + steps[None, :, None, None] * scale[nodes, None, None, None] \
            * unit_moves[nodes, None]
        trial = trial.reshape(len(nodes), -1, 3)
        mean = (adjacency[nodes] @ x) / valence[nodes, None]
        tangential = mean - x[nodes]
        tangential -= np.einsum("kd,kd->k", tangential, normals[nodes])[:, None] * normals[nodes]
        candidates = np.concatenate([x[nodes, None], trial, (x[nodes] + tangential)[:, None]], axis=1)
        quality = local_quality(nodes, candidates)
        best = np.argmax(quality, axis=1)
        moved = best > 0
        nodes, target = nodes[moved], candidates[moved, best[moved]]
        if len(nodes) == 0:
            continue
        rim = on_rim[nodes]
        new = np.empty_like(target)
        if (~rim).any():
            new[~rim] = project(target[~rim], normals[nodes[~rim]])
        if rim.any():
            new[rim] = project_rim(target[rim]) if project_rim is not None else target[rim]
        # Keep a projected move only if it still improves on where the node was.
        check = local_quality(nodes, np.stack([x[nodes], new], axis=1))
        keep = check[:, 1] > check[:, 0]
        x[nodes[keep]] = new[keep]
    return x
