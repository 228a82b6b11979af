"""Acceptance checks of thickwall.fit: accuracy on exact and noisy phantoms, robustness, invariance.

The thresholds here are the project's acceptance criteria; do not loosen them.
The 40K-point phantom tests are marked ``slow`` (about 2-3 s per fit); fits are
computed once per module and shared between tests.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import shared_fits
from thickwall.surface import fit
from thickwall.mesh import geometry
from thickwall import phantoms
from thickwall.errors import GeometryError
from thickwall.surface.sample import sample_quads

slow = pytest.mark.slow

RADIUS = 20.0
PHANTOM_NAMES = ["sphere", "bladder", "rectum"]
CLOUD = dict(noise=0.3, outliers=0.01, outlier_distance=4.0, seed=1)
N_POINTS = 40_000
N_TRUTH_SAMPLES = 20_000

RMS_LIMIT = 0.15   # mm, both ways
MAX_LIMIT = 1.0    # mm, both ways
VOLUME_LIMIT = 0.005
OUTLIER_SHARE = 0.80
# The fit is an iterative non-convex optimisation: round-off from reordering moves it to a
# neighbouring optimum. Its error statistics (about 0.04 mm) agree within 3 %; the
# thickness statistics of the finished wall are held to 1 % in test_pipeline.
INVARIANCE = 0.03


# ----------------------------------------------------------------------------- shared data

def sphere_points(n, seed=0, radius=RADIUS):
    """``n`` exact points uniform on a sphere of ``radius`` about the origin."""
    rng = np.random.default_rng(seed)
    p = rng.standard_normal((n, 3))
    return radius * p / np.linalg.norm(p, axis=1)[:, None]


def phantom(name):
    return shared_fits.phantom(name)        # phantoms.PHANTOMS[name](), built once


@functools.lru_cache(maxsize=None)
def cloud(name, outliers=CLOUD["outliers"]):
    kwargs = dict(CLOUD, outliers=outliers)
    points = phantoms.sample_cloud(phantom(name), N_POINTS, **kwargs).points
    points.setflags(write=False)
    return points


def fitted(name):
    # fit.fit_surface(cloud(name)), the fit of fit_stage: fitted once for this file, test_offset and test_sample
    return shared_fits.phantom_stage(name, N_POINTS, **CLOUD).fit


def fitted_to_true(surface, truth_points, truth_triangles):
    """Distances of the fit's 1 mm quad samples to the true surface."""
    samples = sample_quads(surface, 1.0).points
    return geometry.closest_points(samples, truth_points, truth_triangles)[0]


def true_to_fitted(surface, truth_points, seed=0):
    """Distances of a subsample of the true vertices to their foot points on the fit."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(truth_points), min(N_TRUTH_SAMPLES, len(truth_points)), replace=False)
    queries = truth_points[pick]
    _, foot = fit.project(surface, queries)
    return np.linalg.norm(foot - queries, axis=1)


@functools.lru_cache(maxsize=None)
def errors(name):
    ph, result = phantom(name), fitted(name)
    return {"fitted_to_true": fit.distance_stats(fitted_to_true(result.surface, ph.truth.points, ph.truth.triangles)),
            "true_to_fitted": fit.distance_stats(true_to_fitted(result.surface, ph.truth.points))}


@pytest.fixture(scope="module", params=PHANTOM_NAMES)
def name(request):
    return request.param


@pytest.fixture(scope="module")
def clean_sphere():
    return shared_fits.exact_sphere_stage().fit     # fit_surface(sphere_points(10_000, seed=0)), fitted once


# ----------------------------------------------------------------------------- exact sphere

def test_exact_sphere_radius_error(clean_sphere):
    """10K noise-free points on a sphere of radius 20: radius error <= 0.01 mm everywhere."""
    surface = clean_sphere.surface
    rng = np.random.default_rng(42)
    n = 60_000
    u = np.concatenate([rng.random(n), np.linspace(0, 1, 500, endpoint=False), np.linspace(0, 1, 500, endpoint=False),
                        rng.random(1000)])
    v = np.concatenate([rng.random(n), np.zeros(500), np.ones(500), rng.choice([1e-4, 1 - 1e-4, 0.01, 0.99], 1000)])
    error = np.abs(np.linalg.norm(surface.evaluate(u, v), axis=1) - RADIUS)
    assert error.max() <= 0.01, (f"radius error max {error.max():.5f} mm (rms {np.sqrt(np.mean(error**2)):.5f}), "
                                 f"at poles {error[n:n + 1000].max():.5f}")
    assert clean_sphere.report["erroneous_points"] == 0
    assert abs(fit.surface_volume(surface) / (4 / 3 * np.pi * RADIUS**3) - 1) < 1e-3


def test_exact_sphere_normals_are_radial(clean_sphere):
    surface = clean_sphere.surface
    rng = np.random.default_rng(0)
    u, v = rng.random(5000), np.concatenate([rng.random(4900), np.zeros(50), np.ones(50)])
    p, n = surface.evaluate(u, v), surface.normals(u, v)
    radial = p / np.linalg.norm(p, axis=1)[:, None]
    assert np.einsum("nk,nk->n", n, radial).min() > 0.999


# ----------------------------------------------------------------------------- noisy phantoms

@slow
def test_fitted_to_true_distance(name):
    stats = errors(name)["fitted_to_true"]
    assert stats["rms"] <= RMS_LIMIT and stats["max"] <= MAX_LIMIT, f"{name}: fitted -> true {stats}"


@slow
def test_true_to_fitted_distance(name):
    stats = errors(name)["true_to_fitted"]
    assert stats["rms"] <= RMS_LIMIT and stats["max"] <= MAX_LIMIT, f"{name}: true -> fitted {stats}"


@slow
@pytest.mark.parametrize("name", ["bladder", "rectum"])
def test_heavy_noise_is_faired_away(name):
    """1 mm noise (a coarse MRI segmentation) is held to the same limits as 0.3 mm.

    With the fairing weight capped where the noise reaches a tenth of the control spacing,
    the bladder's fit kept wrinkles of under 1 mm radius (0.37 mm RMS from the truth) and
    its wall came out with overlapping cells.
    """
    ph = phantom(name)
    result = fit.fit_surface(phantoms.sample_cloud(ph, N_POINTS, **{**CLOUD, "noise": 1.0}).points)
    stats = fit.distance_stats(fitted_to_true(result.surface, ph.truth.points, ph.truth.triangles))
    assert stats["rms"] <= RMS_LIMIT and stats["max"] <= MAX_LIMIT, f"{name}: fitted -> true {stats}"


@slow
def test_enclosed_volume(name):
    volume = fit.surface_volume(fitted(name).surface)
    relative = volume / phantom(name).volume - 1
    assert abs(relative) <= VOLUME_LIMIT, f"{name}: volume {volume:.1f} vs {phantom(name).volume:.1f} ({relative:+.3%})"
    assert fitted(name).report["volume_mm3"] == pytest.approx(volume)


@slow
def test_report_keys(name):
    result = fitted(name)
    report = result.report
    for key in ("data_to_surface_inliers", "surface_to_data"):
        for stat in ("rms", "p95", "max"):
            assert np.isfinite(report[key][stat]) and report[key][stat] >= 0, (key, stat)
        assert report[key]["rms"] <= report[key]["max"]
    n_u, n_v = report["control_net"]
    assert (n_u, n_v) == result.surface.control.shape[:2]
    # Noise alone leaves no structure in the residuals: the phantoms keep their first net.
    assert report["refinements"] == [] and report["patch_chi2"] < 1.5
    assert report["erroneous_points"] == int(np.sum(result.weights == 0))
    assert report["points"] == N_POINTS
    assert result.uv.shape == (N_POINTS, 2) and result.residuals.shape == (N_POINTS,)
    assert result.weights.shape == (N_POINTS,) and np.all((result.weights >= 0) & (result.weights <= 1))
    assert result.surface.topology == "sphere"


@slow
def test_outliers_are_flagged(name):
    noisy, clean = cloud(name), cloud(name, outliers=0.0)
    moved = np.any(noisy != clean, axis=1)
    assert moved.sum() == round(CLOUD["outliers"] * N_POINTS)
    weights = fitted(name).weights
    flagged = float(np.mean(weights[moved] == 0))
    assert flagged >= OUTLIER_SHARE, f"{name}: only {flagged:.1%} of the {moved.sum()} outliers have weight 0"
    # and the flagged points are mostly true outliers or far-off noise, not good data
    assert np.mean(weights[~moved] == 0) < 0.01


# ----------------------------------------------------------------------------- invariance

INVARIANT_NAME = "bladder"
MOTIONS = {
    "translation": (np.eye(3), np.array([35.0, -120.0, 48.5])),
    "rotation+translation": (Rotation.from_rotvec(0.9 * np.array([1.0, 2.0, -0.5]) / np.sqrt(5.25)).as_matrix(),
                             np.array([-25.0, 40.0, 60.0])),
}


def _relative(a, b):
    # The maximum is one extreme sample and moves with any round-off in the fit, so the
    # invariance is judged on the statistics of the whole error distribution.
    return {k: a[k] / b[k] - 1 for k in ("rms", "p95")}


@slow
@pytest.mark.parametrize("motion", sorted(MOTIONS))
def test_rigid_motion_moves_the_fit(motion):
    R, t = MOTIONS[motion]
    ph = phantom(INVARIANT_NAME)
    moved = fit.fit_surface(cloud(INVARIANT_NAME) @ R.T + t)
    stats = fit.distance_stats(fitted_to_true(moved.surface, ph.truth.points @ R.T + t, ph.truth.triangles))
    base = errors(INVARIANT_NAME)["fitted_to_true"]
    rel = _relative(stats, base)
    assert all(abs(x) <= INVARIANCE for x in rel.values()), (
        f"{motion}: relative change {rel}; control net {moved.report['control_net']} "
        f"vs {fitted(INVARIANT_NAME).report['control_net']}")


@slow
def test_permutation_gives_the_same_fit():
    ph = phantom(INVARIANT_NAME)
    order = np.random.default_rng(7).permutation(N_POINTS)
    permuted = fit.fit_surface(cloud(INVARIANT_NAME)[order])
    stats = fit.distance_stats(fitted_to_true(permuted.surface, ph.truth.points, ph.truth.triangles))
    rel = _relative(stats, errors(INVARIANT_NAME)["fitted_to_true"])
    assert all(abs(x) <= INVARIANCE for x in rel.values()), f"permutation: relative change {rel}"
    base = fitted(INVARIANT_NAME)
    assert permuted.report["control_net"] == base.report["control_net"]
    rms = permuted.report["data_to_surface_inliers"]["rms"] / base.report["data_to_surface_inliers"]["rms"] - 1
    assert abs(rms) <= INVARIANCE
    # the per-point results follow the points
    assert np.mean(permuted.weights == 0) == pytest.approx(np.mean(base.weights == 0), abs=1e-3)


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("n", [0, 1, 10, 499])
def test_too_few_points(n):
    with pytest.raises(GeometryError):
        fit.fit_surface(sphere_points(n) if n else np.zeros((0, 3)))


@pytest.mark.parametrize("shape", [(1000,), (1000, 2), (1000, 4), (10, 100, 3)])
def test_bad_point_array_shape(shape):
    with pytest.raises(GeometryError):
        fit.fit_surface(np.ones(shape))


def test_500_points_are_enough():
    result = fit.fit_surface(sphere_points(500, seed=3))
    r = np.linalg.norm(result.surface.evaluate(np.random.default_rng(0).random(1000),
                                               np.random.default_rng(1).random(1000)), axis=1)
    assert np.abs(r - RADIUS).max() < 0.5


# ----------------------------------------------------------------------------- helpers of fit

def test_distance_stats():
    stats = fit.distance_stats(np.array([-3.0, 0.0, 4.0, 0.0]))
    assert stats["n"] == 4 and stats["max"] == 4.0
    assert stats["rms"] == pytest.approx(np.sqrt(25 / 4)) and stats["mean_squared"] == pytest.approx(25 / 4)


def test_fit_parameters_reproduces_a_spline(clean_sphere):
    """Sampling a spline and fitting it back at the sampled parameters returns it."""
    surface = clean_sphere.surface
    grid = fit.dense_grid(surface, 4 * surface.n_u, 4 * surface.n_v)
    again = fit.fit_parameters(surface.evaluate(grid[:, 0], grid[:, 1]), grid, surface.n_u, surface.n_v, "sphere",
                               fairing=0.0)
    np.testing.assert_allclose(again.control, surface.control, atol=1e-8)


def test_project_finds_foot_points(clean_sphere):
    surface = clean_sphere.surface
    rng = np.random.default_rng(5)
    uv = np.stack([rng.random(3000), rng.uniform(0.02, 0.98, 3000)], 1)
    on = surface.evaluate(uv[:, 0], uv[:, 1])
    off = on + 0.5 * surface.normals(uv[:, 0], uv[:, 1])
    found_uv, foot = fit.project(surface, off)
    np.testing.assert_allclose(foot, surface.evaluate(found_uv[:, 0], found_uv[:, 1]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(off - foot, axis=1), 0.5, atol=1e-4)
