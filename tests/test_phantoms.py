"""Tests of thickwall.phantoms: the synthetic organs and the cloud sampler."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from thickwall import phantoms as ph
from thickwall.errors import InputError
from thickwall.mesh import Cloud, TriangleSurface


@functools.lru_cache(maxsize=None)
def built(name: str) -> ph.Phantom:
    return ph.PHANTOMS[name]()


NAMES = ["sphere", "bladder", "rectum", "pinched_rectum", "thin_ellipsoid"]


def centroids(surface):
    return surface.points[surface.triangles].mean(axis=1)


def arclength(line):
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])


# ----------------------------------------------------------------------------- every phantom

def test_registry():
    assert sorted(ph.PHANTOMS) == sorted(NAMES)
    for name in NAMES:
        phantom = built(name)
        assert isinstance(phantom, ph.Phantom) and phantom.name == name
        assert phantom.description and phantom.min_curvature_radius > 0


@pytest.mark.parametrize("name", NAMES)
def test_watertight_outward_and_not_degenerate(name):
    truth = built(name).truth
    t = truth.triangles
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    n = len(truth.points)
    keys = directed[:, 0] * n + directed[:, 1]
    assert len(np.unique(keys)) == len(keys), "a directed edge is used twice: inconsistent orientation"
    reverse = directed[:, 1] * n + directed[:, 0]
    assert np.isin(reverse, keys).all(), "an edge is used by one triangle only: the mesh has a hole"
    _, counts = np.unique(directed.min(axis=1) * n + directed.max(axis=1), return_counts=True)
    assert (counts == 2).all()
    assert n - len(counts) + len(t) == 2, "Euler characteristic of a sphere"
    assert len(np.unique(t)) == n, "every point is used"
    area = 0.5 * np.linalg.norm(np.cross(*(truth.points[t[:, k]] - truth.points[t[:, 0]] for k in (1, 2))), axis=1)
    assert area.min() > 1e-6 * area.mean()
    assert ph.enclosed_volume(truth) > 0
    assert 5e4 < len(t) < 3e5


@pytest.mark.parametrize("name", NAMES)
def test_mesh_volume_matches_phantom_volume(name):
    phantom = built(name)
    assert ph.enclosed_volume(phantom.truth) == pytest.approx(phantom.volume, rel=1e-3)


def test_area_and_volume_of_a_tetrahedron():
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) + 100.0
    outward = TriangleSurface(points, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert ph.enclosed_volume(outward) == pytest.approx(1 / 6, rel=1e-12)
    assert ph.surface_area(outward) == pytest.approx(1.5 + math.sqrt(3) / 2, rel=1e-12)
    inward = TriangleSurface(points, outward.triangles[:, ::-1])
    assert ph.enclosed_volume(inward) == pytest.approx(-1 / 6, rel=1e-12)


def test_phantom_is_read_only():
    phantom = built("rectum")
    with pytest.raises(Exception):
        phantom.volume = 1.0
    assert not phantom.truth.points.flags.writeable
    assert not phantom.centreline.flags.writeable


# ----------------------------------------------------------------------------- star-shaped

def test_sphere_exact():
    phantom = built("sphere")
    radius = np.linalg.norm(phantom.truth.points, axis=1)
    assert np.abs(radius - 20.0).max() < 1e-9
    assert ph.enclosed_volume(phantom.truth) == pytest.approx(4 / 3 * math.pi * 20**3, rel=1e-3)
    assert phantom.volume == pytest.approx(4 / 3 * math.pi * 20**3, rel=1e-14)
    assert ph.surface_area(phantom.truth) == pytest.approx(4 * math.pi * 20**2, rel=1e-3)
    assert np.abs(np.linalg.norm(centroids(phantom.truth), axis=1) - 20.0).max() < 0.005
    assert phantom.min_curvature_radius == 20.0


def test_sphere_parameters():
    phantom = ph.sphere(radius=7.5, center=(1.0, -2.0, 30.0))
    radius = np.linalg.norm(phantom.truth.points - [1.0, -2.0, 30.0], axis=1)
    assert np.abs(radius - 7.5).max() < 1e-9
    assert ph.enclosed_volume(phantom.truth) == pytest.approx(4 / 3 * math.pi * 7.5**3, rel=1e-3)
    for bad in ({"radius": 0.0}, {"radius": -1.0}, {"radius": float("nan")}, {"center": (0, 0)}):
        with pytest.raises(InputError):
            ph.sphere(**bad)


def test_bladder_shape():
    phantom = built("bladder")
    p = phantom.truth.points
    extent = p.max(axis=0) - p.min(axis=0)
    assert extent[:2] == pytest.approx([45.0, 40.0], abs=0.5)
    assert 30.0 < extent[2] <= 35.0
    # vertices on the analytic surface, chord error (radial, an upper bound) below 0.005 mm
    r = np.linalg.norm(p, axis=1)
    assert np.abs(ph._bladder_radius(p / r[:, None]) - r).max() < 1e-9
    c = centroids(phantom.truth)
    rc = np.linalg.norm(c, axis=1)
    assert np.abs(ph._bladder_radius(c / rc[:, None]) - rc).max() < 0.005
    # a dent 6 mm deep: the surface along its axis is 6 mm inside the ellipsoid
    d = ph._DENT_DIRECTION
    r_ellipsoid = 1 / np.sqrt(np.sum((d / [22.5, 20.0, 17.5]) ** 2))
    assert r_ellipsoid - ph._bladder_radius(d) == pytest.approx(6.0, abs=0.01)
    assert 5.0 < phantom.min_curvature_radius < 17.5**2 / 22.5


def test_thin_ellipsoid_shape():
    phantom = built("thin_ellipsoid")
    p = phantom.truth.points
    assert p.max(axis=0) - p.min(axis=0) == pytest.approx([30.0, 20.0, 7.0], abs=0.1)
    assert np.abs(np.sum((p / [15.0, 10.0, 3.5]) ** 2, axis=1) - 1).max() < 1e-9
    c = centroids(phantom.truth)
    f = np.sqrt(np.sum((c / [15.0, 10.0, 3.5]) ** 2, axis=1))
    gradient = np.linalg.norm(c / np.array([15.0, 10.0, 3.5]) ** 2, axis=1) / f
    assert np.abs((f - 1) / gradient).max() < 0.005
    assert phantom.volume == pytest.approx(4 / 3 * math.pi * 15 * 10 * 3.5)
    assert phantom.min_curvature_radius == pytest.approx(3.5**2 / 15)


def test_grid_curvature_of_an_ellipsoid():
    lat = np.linspace(0.05, np.pi - 0.05, 300)
    lon = np.linspace(0, 2 * np.pi, 600, endpoint=False)
    lat, lon = np.meshgrid(lat, lon, indexing="ij")
    # pole along z so that the sharp tips (x = +-15) are on the grid's equator
    x = np.stack([15 * np.sin(lat) * np.cos(lon), 10 * np.sin(lat) * np.sin(lon), 3.5 * np.cos(lat)], -1)
    assert ph._grid_min_radius(x) == pytest.approx(3.5**2 / 15, rel=0.01)


# ----------------------------------------------------------------------------- tubes

@pytest.mark.parametrize("name", ["rectum", "pinched_rectum"])
def test_tube_centreline(name):
    phantom = built(name)
    line = phantom.centreline
    s = arclength(line)
    assert s[-1] == pytest.approx(120.0, abs=10.0)
    assert s[-1] == pytest.approx(120.0, abs=0.01)
    t0, t1 = line[1] - line[0], line[-1] - line[-2]
    turn = math.degrees(math.acos(np.dot(t0, t1) / np.linalg.norm(t0) / np.linalg.norm(t1)))
    assert 90.0 <= turn <= 120.0
    # bend radius well above the tube radius: no self-intersection of the sweep
    seg = np.diff(line, axis=0)
    cos_turn = np.sum(seg[1:] * seg[:-1], axis=1) / np.linalg.norm(seg[1:], axis=1) / np.linalg.norm(seg[:-1], axis=1)
    curvature = np.arccos(np.clip(cos_turn, -1, 1)) / (0.5 * (s[2:] - s[:-2]))
    assert 1 / curvature.max() >= 30.0
    # the tips are on the surface, every vertex within the tube radius of the centreline
    tree = cKDTree(phantom.truth.points)
    assert tree.query(line[[0, -1]])[0].max() < 1e-9
    assert cKDTree(line).query(phantom.truth.points)[0].max() < 15.0 + 0.01


def lumen_half_width(phantom):
    """Smallest distance from the centreline (caps excluded) to the truth vertices."""
    line = phantom.centreline
    s = arclength(line)
    inner = line[(s > 16.0) & (s < s[-1] - 16.0)]
    return cKDTree(phantom.truth.points).query(inner)[0].min()


def test_rectum_flattened_section():
    phantom = built("rectum")
    assert phantom.min_curvature_radius < 5.0
    assert phantom.min_curvature_radius == pytest.approx(8.0**2 / 15.0, rel=0.02)
    assert lumen_half_width(phantom) == pytest.approx(8.0, abs=0.25)


def test_pinched_rectum_is_narrower_than_twice_a_wall():
    phantom = built("pinched_rectum")
    half_width = lumen_half_width(phantom)
    assert 3.5 < half_width < 5.5
    assert phantom.min_curvature_radius == pytest.approx(4.0**2 / 13.0, rel=0.02)
    assert phantom.volume < built("rectum").volume


# ----------------------------------------------------------------------------- sampling

def radial(cloud):
    return np.linalg.norm(cloud.points, axis=1) - 20.0


def test_sample_cloud_is_deterministic():
    sphere = built("sphere")
    a = ph.sample_cloud(sphere, 5000, seed=3)
    b = ph.sample_cloud(sphere, 5000, seed=3)
    c = ph.sample_cloud(sphere, 5000, seed=4)
    assert isinstance(a, Cloud) and a.normals is None
    assert a.points.shape == (5000, 3)
    assert np.array_equal(a.points, b.points)
    assert not np.allclose(a.points, c.points)


@pytest.mark.parametrize("name", NAMES)
def test_noise_free_cloud_lies_on_the_truth(name):
    phantom = built(name)
    cloud = ph.sample_cloud(phantom, 3000, noise=0.0, outliers=0.0, seed=1)
    if name == "sphere":
        assert np.abs(radial(cloud)).max() < 0.005
    # on the mesh itself: within the circumradius of a triangle of its nearest vertex
    distance = cKDTree(phantom.truth.points).query(cloud.points)[0]
    assert distance.max() < 0.6


def test_sampling_is_uniform_by_area():
    # on a sphere, z is uniform (Archimedes)
    z = ph.sample_cloud(built("sphere"), 40_000, noise=0.0, outliers=0.0, seed=5).points[:, 2]
    counts = np.histogram(z, bins=8, range=(-20, 20))[0]
    assert np.abs(counts - 5000).max() < 5 * math.sqrt(5000)


def test_noise_and_outliers_on_the_sphere():
    sphere = built("sphere")
    n = 40_000
    clean = ph.sample_cloud(sphere, n, noise=0.3, outliers=0.0, seed=7).points
    noisy = ph.sample_cloud(sphere, n, noise=0.3, outliers=0.01, outlier_distance=4.0, seed=7).points
    moved = np.any(clean != noisy, axis=1)
    assert moved.sum() == round(0.01 * n)
    residual = np.linalg.norm(clean, axis=1) - 20.0
    assert np.std(residual[~moved]) == pytest.approx(0.3, abs=0.03)
    assert np.abs(np.mean(residual[~moved])) < 0.02
    offset = noisy[moved] - clean[moved]
    size = np.linalg.norm(offset, axis=1)
    assert size.min() >= 1.0 and size.max() <= 4.0
    # along the (triangle) normal, i.e. nearly radial, inward and outward
    direction = np.sum(offset / size[:, None] * clean[moved] / np.linalg.norm(clean[moved], axis=1)[:, None], axis=1)
    assert np.abs(direction).min() > 0.99
    assert 0.3 < np.mean(direction > 0) < 0.7
    # without noise, the outliers sit 1-4 mm off the surface and the others on it
    cloud = ph.sample_cloud(sphere, n, noise=0.0, outliers=0.01, seed=7)
    off = np.abs(radial(cloud))
    far = off > 0.5
    assert far.sum() == round(0.01 * n)
    assert off[far].min() > 1.0 - 0.01 and off[far].max() < 4.0 + 0.01
    assert off[~far].max() < 0.005


def test_outlier_extremes():
    sphere = built("sphere")
    cloud = ph.sample_cloud(sphere, 1000, noise=0.0, outliers=1.0, outlier_distance=1.0, seed=2)
    assert np.abs(np.abs(radial(cloud)) - 1.0).max() < 0.005
    assert ph.sample_cloud(sphere, 1, outliers=0.4).points.shape == (1, 3)
    assert ph.sample_cloud(sphere.truth, 10).points.shape == (10, 3)


@pytest.mark.parametrize("kwargs", [
    {"n_points": 0}, {"n_points": -5}, {"n_points": 2.5}, {"n_points": True},
    {"noise": -0.1}, {"noise": float("nan")}, {"outliers": -0.01}, {"outliers": 1.5},
    {"outlier_distance": 0.5}, {"outlier_distance": float("inf")},
])
def test_sample_cloud_rejects_bad_arguments(kwargs):
    with pytest.raises(InputError):
        ph.sample_cloud(built("sphere"), **kwargs)
    with pytest.raises(InputError):
        ph.sample_cloud("not a phantom")


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 300), noise=st.floats(0, 3), outliers=st.floats(0, 1),
       distance=st.floats(1, 10), seed=st.integers(0, 2**32))
def test_sample_cloud_property(n, noise, outliers, distance, seed):
    phantom = built("thin_ellipsoid")
    cloud = ph.sample_cloud(phantom, n, noise=noise, outliers=outliers, outlier_distance=distance, seed=seed)
    assert cloud.points.shape == (n, 3)
    assert np.isfinite(cloud.points).all()
    again = ph.sample_cloud(phantom, n, noise=noise, outliers=outliers, outlier_distance=distance, seed=seed)
    assert np.array_equal(cloud.points, again.points)
    # every point within noise (6 sigma) + outlier distance of the surface
    bound = 6 * noise + (distance if round(outliers * n) else 0) + 0.01
    assert cKDTree(phantom.truth.points).query(cloud.points)[0].max() < bound + 0.35
