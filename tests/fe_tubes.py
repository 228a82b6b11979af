"""Straight tubes and a small bladder fitted once per test session, for the FE-field tests."""

from functools import lru_cache

import numpy as np

from thickwall import phantoms
from thickwall.pipeline import Prepared, fit_stage

RADIUS, LENGTH, SPACING = 20.0, 60.0, 3.0


def tube_cloud(radius=RADIUS, length=LENGTH, n=12_000, seed=0):
    """Points on the open cylinder x^2 + y^2 = radius^2, 0 <= z <= length, and its two rims."""
    rng = np.random.default_rng(seed)
    theta, z = rng.random(n) * 2 * np.pi, rng.random(n) * length
    points = np.c_[radius * np.cos(theta), radius * np.sin(theta), z]
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    rims = tuple(np.c_[radius * np.cos(t), radius * np.sin(t), np.full(200, h)] for h in (0.0, length))
    return points, rims


@lru_cache(maxsize=4)
def tube_stage(radius=RADIUS, length=LENGTH, spacing=SPACING):
    points, rims = tube_cloud(radius, length)
    return fit_stage(Prepared(points, "cylinder", rims), spacing)


@lru_cache(maxsize=1)
def bladder_stage():
    cloud = phantoms.sample_cloud(phantoms.bladder(), 15_000, 0.3, seed=1)
    return fit_stage(Prepared(cloud.points, "sphere"), 3.0)
