"""Pieces shared by the offset methods."""

from __future__ import annotations

import numpy as np

__all__ = ["inner_normals", "quad_normals", "inverted_quads", "quads_keep_orientation"]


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


def inverted_quads(points: np.ndarray, quads: np.ndarray, reference_normals: np.ndarray) -> np.ndarray:
    """Quads with a corner whose oriented angle has flipped (the paper's Figure 5).

    Parameters
    ----------
    points : (n, 3) float array
    quads : (m, 4) int array
    reference_normals : (m, 3) float array
        Outward normal of each quad on the outer surface.

    Returns
    -------
    (m,) bool array
    """
    p = points[quads]
    nxt = np.roll(p, -1, axis=1) - p
    prev = np.roll(p, 1, axis=1) - p
    turn = np.einsum("mck,mk->mc", np.cross(nxt, prev), reference_normals)
    return np.any(turn <= 0, axis=1)
