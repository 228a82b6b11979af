"""Measures of a fitted surface: distance statistics, enclosed volume, residual structure.

:func:`structured_residuals` tells residuals that are noise from residuals that follow the
shape (a fold the control net is too coarse for): the fit refines its net on the latter.
"""

from __future__ import annotations

import numpy as np

from .bspline import BSplineSurface, locate

__all__ = ["distance_stats", "surface_volume", "structured_residuals", "patch_index"]


def surface_volume(surface: BSplineSurface, order: int = 4) -> float:
    """Enclosed volume (mm^3) of a sphere-topology surface.

    ``V = 1/3 \u222b\u222b S . (S_u x S_v) du dv`` by Gauss-Legendre quadrature on every knot span.
    """
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = (x + 1) / 2, w / 2
    spans_u, spans_v = surface.n_u, surface.n_v - 3
    u = ((np.arange(spans_u)[:, None] + x[None, :]) / spans_u).ravel()
    v = ((np.arange(spans_v)[:, None] + x[None, :]) / spans_v).ravel()
    wu = np.tile(w, spans_u) / spans_u
    wv = np.tile(w, spans_v) / spans_v
    uu, vv = np.meshgrid(u, v, indexing="ij")
    d = surface.derivatives(uu.ravel(), vv.ravel(), order=1)
    integrand = np.einsum("nk,nk->n", d["S"], np.cross(d["Su"], d["Sv"]))
    return float(np.sum(integrand * np.outer(wu, wv).ravel()) / 3.0)


def distance_stats(distances: np.ndarray) -> dict:
    """RMS, mean squared, 95th percentile and max of unsigned distances (mm)."""
    a = np.abs(np.asarray(distances, dtype=float))
    return {"rms": float(np.sqrt(np.mean(a * a))), "mean_squared": float(np.mean(a * a)),
            "p95": float(np.percentile(a, 95)), "max": float(a.max()), "n": int(a.size)}


def structured_residuals(uv: np.ndarray, residuals: np.ndarray, weights: np.ndarray, n_u: int, n_v: int,
                         floor: float = 0.0, least: int = 8) -> float:
    """How far residuals stand above noise, patch by patch: mean chi^2 of patch means.

    For every knot-span patch holding at least ``least`` inliers, ``(sum r)^2 / (k sigma^2)``
    with ``k`` its inliers and ``sigma`` the robust noise of all of them (1.4826 MAD, at
    least ``floor`` mm). Pure
    noise gives about 1 (less after a fit, which absorbs part of it); shape the net
    cannot follow gives patch means of many ``sigma / sqrt(k)``.

    Parameters
    ----------
    uv : (n, 2) float array
    residuals, weights : (n,) float arrays
        Signed residuals (mm) and robust weights (0 = erroneous point).
    n_u, n_v : int
        Size of the control net.

    Returns
    -------
    float
    """
    inlier = weights > 0
    res = residuals[inlier]
    noise = max(1.4826 * np.median(np.abs(res)), floor)
    if not noise > 0:
        return 0.0
    patch = patch_index(uv[inlier], n_u, n_v)
    n_patches = n_u * (n_v - 3)
    sums, counts = np.bincount(patch, res, n_patches), np.bincount(patch, minlength=n_patches)
    full = counts >= least
    if not np.any(full):
        return 0.0
    return float(np.mean(sums[full] ** 2 / (counts[full] * noise**2)))


def patch_index(uv: np.ndarray, n_u: int, n_v: int) -> np.ndarray:
    """Index of the knot-span patch that holds each parameter pair: (n,) int array."""
    return locate(uv[:, 0], n_u, True)[0] * (n_v - 3) + locate(uv[:, 1], n_v - 3, False)[0]
