"""Points spread uniformly by area over a triangle surface, optionally noisy.

Real surfaces from files and label volumes are fitted through their vertices and
these samples (:func:`thickwall.pipeline.prepare` tops up coarse meshes); the
phantoms' clouds (:func:`thickwall.phantoms.sample_cloud`) are drawn the same way.
"""

from __future__ import annotations

from numbers import Integral

import numpy as np

from ..errors import GeometryError, InputError
from .types import TriangleSurface

__all__ = ["sample_surface"]


def sample_surface(surface: TriangleSurface, n_points: int, noise: float = 0.0, outliers: float = 0.0,
                   outlier_distance: float = 4.0, seed=0) -> np.ndarray:
    """Points uniform by area on ``surface``, with Gaussian noise and outliers.

    A triangle is drawn with probability proportional to its area, then a point
    uniformly in it (barycentric coordinates); each point then gets isotropic Gaussian
    noise of standard deviation ``noise``; then ``round(outliers * n_points)`` of them,
    drawn at random, are moved along their triangle's normal, inward or outward at
    random, by a distance uniform in [1, outlier_distance]. The random draws come in
    that order, so for one seed the clean points do not depend on ``noise`` or
    ``outliers``, and the points that are not outliers do not depend on ``outliers``.

    Parameters
    ----------
    surface : TriangleSurface
    n_points : int
        Number of points, >= 1.
    noise : float
        Standard deviation of the noise in mm, >= 0.
    outliers : float
        Fraction of outliers, in [0, 1].
    outlier_distance : float
        Largest outlier distance in mm, >= 1.
    seed : int, numpy Generator or None
        Seed for ``np.random.default_rng``; the same int gives the same points, bit for bit.

    Returns
    -------
    (n_points, 3) float array
    """
    if not isinstance(surface, TriangleSurface):
        raise InputError("sample_surface needs a TriangleSurface.")
    if isinstance(n_points, bool) or not isinstance(n_points, Integral) or n_points < 1:
        raise InputError(f"n_points must be an integer of at least 1, got {n_points!r}.")
    if not (np.isfinite(noise) and noise >= 0):
        raise InputError(f"noise must be a standard deviation >= 0 mm, got {noise!r}.")
    if not (np.isfinite(outliers) and 0 <= outliers <= 1):
        raise InputError(f"outliers must be a fraction between 0 and 1, got {outliers!r}.")
    if not (np.isfinite(outlier_distance) and outlier_distance >= 1):
        raise InputError(f"outlier_distance must be at least 1 mm, got {outlier_distance!r}.")
    n_points = int(n_points)
    a, b, c = (surface.points[surface.triangles[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    double_area = np.linalg.norm(cross, axis=1)
    cdf = np.cumsum(double_area)
    if len(cdf) == 0 or not cdf[-1] > 0:
        raise GeometryError("The surface has no area to sample points on.")

    rng = np.random.default_rng(seed)
    tri = np.minimum(np.searchsorted(cdf, rng.random(n_points) * cdf[-1], side="right"),
                     len(cdf) - 1)
    r1, r2 = rng.random((2, n_points))
    root = np.sqrt(r1)
    points = ((1.0 - root)[:, None] * a[tri] + (root * (1.0 - r2))[:, None] * b[tri]
              + (root * r2)[:, None] * c[tri])
    points += float(noise) * rng.standard_normal((n_points, 3))
    n_out = int(round(outliers * n_points))
    if n_out:
        moved = rng.choice(n_points, size=n_out, replace=False)
        offset = rng.choice([-1.0, 1.0], size=n_out) * rng.uniform(1.0, outlier_distance, n_out)
        normals = cross[tri[moved]] / double_area[tri[moved], None]
        points[moved] += offset[:, None] * normals
    return points
