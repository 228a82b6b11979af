"""Fits and walls that several test files build alike, computed once per test session.

Each is cached (functools.lru_cache): the first test file that asks computes it and the
files after it reuse it; a file run alone computes what it needs itself. What comes back
is shared between files, so tests must not modify it.

* The exact sphere: 10K noise-free points uniform on the sphere of radius 20 mm about the
  origin (``default_rng(0)``), fitted and sampled at the default 2 mm (test_bspline,
  test_fem, test_fit, test_hexmesh, test_offset, test_quality, test_thickness), and its
  mss wall of 3 mm in 3 layers (test_fem, test_offset).
* The phantoms' noisy 40K-point clouds (sigma 0.3 mm, 1 % outliers 4 mm off, seed 1)
  fitted at 2 mm (test_fit, test_offset, test_sample), and the phantoms themselves.
* The real bladder label volume (../shared/data/bladder_ct_mask.nii.gz, label 1, its only
  one): read, prepared, fitted at 2 mm and its mss wall of 3.5 mm in 2 layers (test_fem,
  test_real_organs).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from thickwall import io, phantoms
from thickwall.pipeline import Prepared, build_wall, fit_stage, prepare

SPHERE_RADIUS = 20.0
BLADDER_MASK = Path(__file__).resolve().parents[2] / "shared" / "data" / "bladder_ct_mask.nii.gz"


@lru_cache(maxsize=None)
def exact_sphere_points(n: int = 10_000, seed: int = 0, radius: float = SPHERE_RADIUS) -> np.ndarray:
    """``n`` exact points uniform on a sphere of ``radius`` about the origin (read-only)."""
    p = np.random.default_rng(seed).standard_normal((n, 3))
    points = radius * p / np.linalg.norm(p, axis=1, keepdims=True)
    points.setflags(write=False)
    return points


@lru_cache(maxsize=None)
def exact_sphere_stage():
    """The exact sphere's fit (``fit_stage(...).fit`` is ``fit_surface`` of the points) at 2 mm quads."""
    return fit_stage(Prepared(exact_sphere_points(), "sphere"), 2.0)


@lru_cache(maxsize=None)
def exact_sphere_wall():
    """The mss wall of 3 mm in 3 layers on :func:`exact_sphere_stage` (a shell 20 / 17 mm)."""
    return build_wall(exact_sphere_stage(), 3.0, 3, "mss")


@lru_cache(maxsize=None)
def phantom(name: str):
    """``phantoms.PHANTOMS[name]()``."""
    return phantoms.PHANTOMS[name]()


def phantom_stage(name: str, n_points: int = 40_000, noise: float = 0.3, outliers: float = 0.01,
                  outlier_distance: float = 4.0, seed: int = 1):
    """``fit_stage`` at 2 mm of ``phantoms.sample_cloud(phantom(name), n_points, ...)`` as a closed organ.

    Its ``.fit`` is ``fit_surface`` of the cloud. Cached by value, however the options are passed.
    """
    return _phantom_stage(name, int(n_points), float(noise), float(outliers), float(outlier_distance), int(seed))


@lru_cache(maxsize=None)
def _phantom_stage(name, n_points, noise, outliers, outlier_distance, seed):
    cloud = phantoms.sample_cloud(phantom(name), n_points, noise, outliers, outlier_distance, seed)
    return fit_stage(Prepared(cloud.points, "sphere"), 2.0)


@lru_cache(maxsize=None)
def real_bladder():
    """(data, stage, wall): ``io.read(BLADDER_MASK, label=1)``, ``fit_stage(prepare(data), 2.0)`` and
    ``build_wall(stage, 3.5, 2)`` (mss). The caller skips where the file is missing."""
    data = io.read(BLADDER_MASK, label=1)
    stage = fit_stage(prepare(data), 2.0)
    return data, stage, build_wall(stage, 3.5, 2)


@lru_cache(maxsize=None)
def real_bladder_bspline():
    """:func:`real_bladder` on the B-spline path (``prepare(data, route="bspline")``): the wall
    whose FE system test_fem solves with SuperLU. Its grid numbering keeps the factor small;
    the remeshed wall's unstructured one took SuperLU 114 s (COLAMD, 161 M nonzeros in the
    factors) to 460 s (MMD), and CalculiX solves remeshed walls in test_fe_calculix."""
    data = io.read(BLADDER_MASK, label=1)
    stage = fit_stage(prepare(data, route="bspline"), 2.0)
    return data, stage, build_wall(stage, 3.5, 2)
