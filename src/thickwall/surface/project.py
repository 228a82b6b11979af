"""Foot points of points on a B-spline surface: nearest dense sample, then Gauss-Newton.

The fit re-projects every data point after each solve (:mod:`thickwall.surface.fit`); the
sampling and the offsets use the same projection. The surface is evaluated from its
patches' power form (:meth:`thickwall.surface.bspline.BSplineSurface.derivative_array`), and a
point takes further steps only while its foot still moves.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .bspline import BSplineSurface

__all__ = ["project", "project_jet", "dense_grid"]


def dense_grid(surface: BSplineSurface, n_u: int, n_v: int) -> np.ndarray:
    """Parameters of a regular ``n_u x n_v`` grid: (n_u * n_v, 2) float array (v includes 0 and 1)."""
    u = np.arange(n_u) / n_u
    v = np.linspace(0.0, 1.0, n_v)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def project(surface: BSplineSurface, points: np.ndarray, uv_start: np.ndarray | None = None,
            iterations: int = 3, grid_factor: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Foot points of ``points`` on ``surface``.

    Parameters
    ----------
    points : (n, 3) float array
    uv_start : (n, 2) float array, optional
        Guesses (the previous foot points); the nearest sample of a dense grid is
        used where it is closer.
    iterations : int
        Most damped Gauss-Newton steps; a point stops earlier once its next step would
        move its foot by less than 1e-5 of the control net's extent.
    grid_factor : int
        Dense grid samples per knot span in each direction.

    Returns
    -------
    uv : (n, 2) float array
    closest : (n, 3) float array
        ``surface.evaluate(*uv.T)``.
    """
    uv, jet = project_jet(surface, points, uv_start, iterations, grid_factor)
    return uv, np.ascontiguousarray(jet[:, 0])


def project_jet(surface, points, uv_start=None, iterations=3, grid_factor=3):
    """:func:`project`, returning ``surface.derivative_array(*uv.T, 1)`` (S, S_v, S_u) at the foot points."""
    n = len(points)
    grid = dense_grid(surface, grid_factor * surface.n_u, grid_factor * surface.n_v)
    grid_dist, nearest = cKDTree(surface.evaluate(grid[:, 0], grid[:, 1])).query(points, workers=-1)
    if uv_start is None:
        uv = grid[nearest]
        jet = surface.derivative_array(uv[:, 0], uv[:, 1], order=1)
        distance = grid_dist
    else:
        uv = np.array(uv_start, dtype=np.float64)
        jet = surface.derivative_array(uv[:, 0], uv[:, 1], order=1)
        distance = np.linalg.norm(jet[:, 0] - points, axis=1)
        cold = np.flatnonzero(distance >= grid_dist)
        if cold.size:
            uv[cold] = grid[nearest[cold]]
            jet[cold] = surface.derivative_array(uv[cold, 0], uv[cold, 1], order=1)
            distance[cold] = grid_dist[cold]
    err = distance * distance
    # A point whose next step would move its foot by less than this has converged.
    tol2 = (1e-5 * float(np.ptp(surface.control.reshape(-1, 3), axis=0).max())) ** 2
    damping = np.full(n, 1e-3)
    active = np.arange(n)
    for _ in range(iterations):
        every = active.size == n
        du, dv, step2 = _gauss_newton_step(jet if every else jet[active], points if every else points[active],
                                           damping if every else damping[active])
        moving = step2 > tol2
        active, du, dv = active[moving], du[moving], dv[moving]
        if not active.size:
            break
        trial = np.stack([np.mod(uv[active, 0] + du, 1.0), np.clip(uv[active, 1] + dv, 0.0, 1.0)], axis=1)
        jet_t = surface.derivative_array(trial[:, 0], trial[:, 1], order=1)
        err_t = np.einsum("nk,nk->n", jet_t[:, 0] - points[active], jet_t[:, 0] - points[active])
        better = err_t < err[active]
        won = active[better]
        uv[won] = trial[better]
        err[won] = err_t[better]
        jet[won] = jet_t[better]
        damping[active] = np.where(better, damping[active] * 0.3, damping[active] * 10.0)
    return uv, jet


def _gauss_newton_step(jet, points, damping):
    """Damped Gauss-Newton step ``(du, dv)`` towards the foot points, and ``|du S_u + dv S_v|^2``."""
    r, sv, su = jet[:, 0] - points, jet[:, 1], jet[:, 2]
    e11 = np.einsum("nk,nk->n", su, su)
    a12 = np.einsum("nk,nk->n", su, sv)
    e22 = np.einsum("nk,nk->n", sv, sv)
    g1, g2 = np.einsum("nk,nk->n", su, r), np.einsum("nk,nk->n", sv, r)
    mu = damping * (e11 + e22 + 1e-12)
    a11, a22 = e11 + mu, e22 + mu
    det = a11 * a22 - a12 * a12
    du = -(a22 * g1 - a12 * g2) / det
    dv = -(a11 * g2 - a12 * g1) / det
    return du, dv, du * du * e11 + 2 * du * dv * a12 + dv * dv * e22
