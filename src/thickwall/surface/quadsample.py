"""Samples of, and projections onto, an unstructured quad outer surface (the remesh path's).

The B-spline path samples and projects through its surface's parameters; a remeshed outer
surface has none, so its dense samples are bilinear points inside each quad, and a point's
foot is its closest point on the quads' triangles, with the node normals interpolated there.
"""

from __future__ import annotations

import numpy as np

from ..mesh import QuadSurface, TriangleSurface
from ..mesh.geometry import closest_point_finder

__all__ = ["quad_samples", "project_onto_quads"]


def quad_samples(outer: QuadSurface, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of a quad surface about ``spacing`` apart: bilinear points and normals inside each quad.

    Each quad gets ``k x k`` samples at the centres of a ``k x k`` split of its
    parameter square, ``k`` from its longest edge; normals are the bilinear mean of the
    corner normals, normalised.

    Returns
    -------
    points, normals : (r, 3) float arrays
    """
    p = outer.points[outer.quads]                                   # (m, 4, 3)
    nrm = outer.normals[outer.quads]
    longest = np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2).max(axis=1)
    ks = np.maximum(1, np.ceil(longest / spacing)).astype(np.int64)
    points, normals = [], []
    for k in np.unique(ks):
        rows = ks == k
        s = (np.arange(k) + 0.5) / k
        u, v = (a.ravel() for a in np.meshgrid(s, s, indexing="ij"))
        w = np.stack([(1 - u) * (1 - v), u * (1 - v), u * v, (1 - u) * v], axis=1)   # (k^2, 4)
        points.append(np.einsum("sc,mcd->msd", w, p[rows]).reshape(-1, 3))
        normals.append(np.einsum("sc,mcd->msd", w, nrm[rows]).reshape(-1, 3))
    points, normals = np.concatenate(points), np.concatenate(normals)
    return points, normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)


def project_onto_quads(outer: QuadSurface, reference: TriangleSurface, points: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Closest points on the outer surface, and the normals there (barycentric means of node normals).

    Parameters
    ----------
    outer : QuadSurface
    reference : TriangleSurface
        ``outer`` split into triangles (same points).
    points : (n, 3) float array

    Returns
    -------
    closest, normals : (n, 3) float arrays
    """
    _, closest, tri, w = closest_point_finder(reference.points, reference.triangles, weights=True)(points)
    normals = np.einsum("nc,ncd->nd", w, outer.normals[reference.triangles[tri]])
    return closest, normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
