"""A rigid motion or a reordering of the input points changes nothing but round-off.

The bladder phantom (15K points, sigma 0.3 mm, 1 % erroneous), turned and shifted, and
shuffled: the starting parameters of every point are the same, and the mss wall
(d = 3.5 mm, 2 layers, 2 mm quads) has the same thickness statistics within 1 %
(shares within 1 percentage point).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from thickwall import phantoms
from thickwall.mesh import Cloud
from thickwall.surface.parameterise import parameterise, principal_axes
from thickwall.pipeline import build_wall, fit_stage, prepare

ROTATION = Rotation.from_rotvec([0.7, -1.1, 0.4]).as_matrix()
SHIFT = np.array([120.0, -35.0, 60.0])


@pytest.fixture(scope="module")
def points():
    return phantoms.sample_cloud(phantoms.bladder(), 15_000, 0.3, 0.01, seed=1).points


@pytest.fixture(scope="module")
def order(points):
    return np.random.default_rng(5).permutation(len(points))


def moved(points):
    return points @ ROTATION.T + SHIFT


def test_principal_axes_turn_with_the_cloud(points):
    np.testing.assert_allclose(principal_axes(moved(points)), principal_axes(points) @ ROTATION.T, atol=1e-12)
    np.testing.assert_allclose(principal_axes(-points), -principal_axes(points), atol=1e-12)   # a mirror too


def test_parameters_move_with_the_cloud(points, order):
    uv = parameterise(points).uv
    for other, same in ((parameterise(moved(points)).uv, uv), (parameterise(points[order]).uv, uv[order])):
        np.testing.assert_allclose(other[:, 1], same[:, 1], atol=1e-9)
        np.testing.assert_allclose((other[:, 0] - same[:, 0] + 0.5) % 1.0 - 0.5, 0.0, atol=1e-9)


def test_wall_thickness_is_invariant(points, order):
    def thickness(p):
        return build_wall(fit_stage(prepare(Cloud(p)), 2.0), 3.5, 2, "mss").report["thickness"]

    reference = thickness(points)
    assert reference["share_within_10pct"] >= 0.95
    for name, p in (("rigid motion", moved(points)), ("permutation", points[order])):
        t = thickness(p)
        for key in ("min", "max", "mean", "std"):
            assert t[key] == pytest.approx(reference[key], rel=0.01), (name, key, t[key], reference[key])
        for key in ("share_ge_d", "share_ge_0.9d", "share_within_5pct", "share_within_10pct"):
            assert abs(t[key] - reference[key]) <= 0.01, (name, key, t[key], reference[key])
