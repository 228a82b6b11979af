"""Acceptance checks of the offset methods (thickwall.offset) through pipeline.build_wall.

The thresholds here are the project's acceptance criteria; do not loosen them.

* Spherical shell (radius 20 mm, 10K noise-free points, spacing 2 mm, d = 3 mm,
  3 layers, mss): every inner node at radius 17 +- 0.05 mm; the summed exact hex volume
  within 0.5 % of 4/3 pi (20^3 - 17^3). The polyhedral (chord) error of 2 mm quads is
  about -0.33 %, inside the limit, so the check is made at the default spacing 2.0.
* Rectum (d = 5.5 mm, 3 layers) and bladder (d = 3.5 mm, 2 layers) phantoms, 40K points,
  sigma 0.3 mm, 1 % erroneous points, mss: no inverted, degenerate or overlapping cell;
  min scaled Jacobian >= 0.3; >= 95 % of the inner nodes within +-10 % of d and >= 90 %
  within +-5 %, measured to the fitted surface and to the phantom's true surface.
* Rectum, normal and bspline offsets: they fold (inverted cells, self-intersections), and
  mss has strictly fewer invalid cells.

Fits and walls are computed once per module; the phantom ones are marked ``slow``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import shared_fits
from thickwall.surface import fit
from thickwall.errors import GeometryError
from thickwall.mesh import QuadSurface
from thickwall.wall.offset import METHODS, MSSOptions, offset_normal
from thickwall.pipeline import build_wall, check_wall_options
from thickwall.wall.quality import DEGENERATE
from thickwall.surface.sample import sample_quads
from thickwall.wall.quality import hex_volumes

slow = pytest.mark.slow

R_OUT, D_SPHERE = 20.0, 3.0
R_IN = R_OUT - D_SPHERE
SHELL_VOLUME = 4.0 / 3.0 * math.pi * (R_OUT**3 - R_IN**3)
RADIUS_TOLERANCE = 0.05   # mm
VOLUME_TOLERANCE = 0.005
MIN_JACOBIAN = 0.3
SHARE_10PCT = 0.95
SHARE_5PCT = 0.90

CASES = {"rectum": (5.5, 3), "bladder": (3.5, 2)}
CLOUD = dict(n_points=40_000, noise=0.3, outliers=0.01, outlier_distance=4.0, seed=1)




def sphere_points(n, radius=R_OUT, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.standard_normal((n, 3))
    return radius * p / np.linalg.norm(p, axis=1, keepdims=True)


def invalid_cells(wall) -> int:
    """Cells that are inverted, degenerate or overlapping (each counted once)."""
    sj = wall.mesh.cell_data["scaled_jacobian"]
    return int(np.sum((sj < DEGENERATE) | (wall.mesh.cell_data["overlapping"] > 0)))


def summary(report, key="thickness") -> str:
    t = report[key]
    return (f"inverted {report['inverted_cells']}, degenerate {report['degenerate_cells']}, "
            f"overlapping {report['overlapping_cells']}, min SJ {report['scaled_jacobian']['min']:.4f}, "
            f"{key}: min {t['min']:.3f} max {t['max']:.3f} mean {t['mean']:.3f} std {t['std']:.3f}, "
            f"+-5 % {100 * t['share_within_5pct']:.2f} %, +-10 % {100 * t['share_within_10pct']:.2f} %")


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def sphere_stage():
    return shared_fits.exact_sphere_stage()     # fit_stage(Prepared(sphere_points(10_000), "sphere"), 2.0), once


@pytest.fixture(scope="module")
def sphere_wall(sphere_stage):
    assert shared_fits.SPHERE_RADIUS == R_OUT
    return shared_fits.exact_sphere_wall()      # build_wall(sphere_stage, D_SPHERE, 3, "mss"), once


@pytest.fixture(scope="module")
def phantom_data():
    cache = {}

    def get(name):
        if name not in cache:
            # fit_stage(Prepared(phantoms.sample_cloud(ph, **CLOUD).points, "sphere"), 2.0): fitted once for
            # this file, test_fit and test_sample
            cache[name] = (shared_fits.phantom(name), shared_fits.phantom_stage(name, **CLOUD))
        return cache[name]
    return get


@pytest.fixture(scope="module")
def walls(phantom_data):
    cache = {}

    def get(name, method):
        if (name, method) not in cache:
            ph, stage = phantom_data(name)
            d, layers = CASES[name]
            cache[name, method] = build_wall(stage, d, layers, method, truth=ph.truth)
        return cache[name, method]
    return get


# ----------------------------------------------------------------------------- spherical shell

def test_sphere_inner_radius(sphere_wall):
    r = np.linalg.norm(sphere_wall.inner.points, axis=1)
    worst = float(np.abs(r - R_IN).max())
    assert worst <= RADIUS_TOLERANCE, f"inner radius {r.min():.4f}..{r.max():.4f} mm"


def test_sphere_wall_volume(sphere_wall):
    """Summed exact hex volume within 0.5 % of 4/3 pi (20^3 - 17^3) at the default 2 mm spacing.

    Measured: -0.33 % at 2 mm (and -0.11 % at 1 mm): the chord error of inscribed quads.
    """
    vol = hex_volumes(sphere_wall.mesh.points, sphere_wall.mesh.hexahedra)
    assert np.all(vol > 0)
    error = vol.sum() / SHELL_VOLUME - 1.0
    assert abs(error) <= VOLUME_TOLERANCE, f"wall volume {vol.sum():.1f} mm^3, error {100 * error:.3f} %"


def test_sphere_wall_valid(sphere_wall):
    r = sphere_wall.report
    assert r["valid"], summary(r)
    assert r["scaled_jacobian"]["min"] >= MIN_JACOBIAN, summary(r)
    assert r["thickness"]["share_within_5pct"] == 1.0, summary(r)
    assert r["layers"] == 3 and r["cells"] == 3 * len(sphere_wall.mesh.surface_quads)


# ----------------------------------------------------------------------------- phantoms, mss

@slow
@pytest.mark.parametrize("name", list(CASES))
def test_mss_no_inverted_cells(walls, name):
    r = walls(name, "mss").report
    assert r["inverted_cells"] == 0, summary(r)


@slow
@pytest.mark.parametrize("name", list(CASES))
def test_mss_no_degenerate_cells(walls, name):
    r = walls(name, "mss").report
    assert r["degenerate_cells"] == 0, summary(r)


@slow
@pytest.mark.parametrize("name", list(CASES))
def test_mss_no_overlapping_cells(walls, name):
    r = walls(name, "mss").report
    assert r["overlapping_cells"] == 0, f"{summary(r)}; intersections {r['intersections']}"


@slow
@pytest.mark.parametrize("name", list(CASES))
def test_mss_min_scaled_jacobian(walls, name):
    r = walls(name, "mss").report
    assert r["scaled_jacobian"]["min"] >= MIN_JACOBIAN, summary(r)


@slow
@pytest.mark.parametrize("key", ["thickness", "thickness_to_truth"])
@pytest.mark.parametrize("name", list(CASES))
def test_mss_thickness_shares(walls, name, key):
    r = walls(name, "mss").report
    t = r[key]
    assert t["nominal_mm"] == CASES[name][0]
    assert t["share_within_10pct"] >= SHARE_10PCT, summary(r, key)
    assert t["share_within_5pct"] >= SHARE_5PCT, summary(r, key)


@slow
@pytest.mark.parametrize("name", list(CASES))
def test_mss_converged(walls, name):
    offset = walls(name, "mss").report["offset"]
    assert offset["converged"], offset
    assert offset["inverted_quads"] == 0, offset


@slow
def test_inscribed_radius_of_the_rectum(walls):
    """The largest sphere inside the rectum is that of its round parts and caps (radius 15 mm)."""
    assert 14.5 <= walls("rectum", "mss").report["capped"]["inscribed_radius_mm"] <= 15.2


# ----------------------------------------------------------------------------- rectum, baselines

@slow
@pytest.mark.parametrize("method", ["normal", "bspline"])
def test_baselines_fold_on_the_rectum(walls, method):
    r = walls("rectum", method).report
    crossings = r["intersections"]["local_self_intersections"] + r["intersections"]["global_self_intersections"]
    assert r["inverted_cells"] > 0, summary(r)
    assert crossings > 0, r["intersections"]
    assert not r["valid"]


@slow
@pytest.mark.parametrize("method", ["normal", "bspline"])
def test_mss_strictly_better_on_the_rectum(walls, method):
    mss, other = walls("rectum", "mss"), walls("rectum", method)
    assert invalid_cells(mss) < invalid_cells(other), (invalid_cells(mss), invalid_cells(other))
    assert mss.report["inverted_cells"] < other.report["inverted_cells"]
    assert mss.report["scaled_jacobian"]["min"] > other.report["scaled_jacobian"]["min"]


# ----------------------------------------------------------------------------- properties

@pytest.mark.parametrize("bad", [
    dict(lattice=0.0), dict(lattice=-0.1), dict(lattice=float("nan")), dict(external=0.0),
    dict(damping_ratio=-1.0), dict(stiffening=0.0), dict(max_stiffening=-2.0), dict(tolerance=0.0),
    dict(min_ratio=0.0), dict(min_ratio=1.5), dict(min_ratio=float("nan")), dict(pretension=-0.1),
    dict(pretension=0.5), dict(spread=0.0), dict(spread=1.0), dict(floor_jacobian=-0.1),
    dict(crease_ratio=-0.1), dict(crease_ratio=1.5), dict(crease_jacobian=1.0), dict(crease_jacobian=float("nan")),
], ids=lambda bad: ",".join(f"{k}={v}" for k, v in bad.items()))
def test_mss_options_reject_bad_values(bad):
    with pytest.raises(GeometryError):
        MSSOptions(**bad)


@pytest.mark.parametrize("bad", [
    dict(check_every=0), dict(projection_every=0), dict(max_steps=0), dict(max_steps=2.5),
    dict(max_move=0.0), dict(max_move=-0.02), dict(own_point=-1.0),
], ids=lambda bad: ",".join(f"{k}={v}" for k, v in bad.items()))
def test_mss_options_reject_bad_step_settings(bad):
    """Options no run can use must be refused up front, not crash (ZeroDivisionError, TypeError)
    or silently give a wall a fraction of the asked thickness that still reports ``valid``."""
    with pytest.raises(GeometryError):
        MSSOptions(**bad)


def test_guard_keeps_cells_above_the_floor_unless_they_start_near_it():
    """A cell that starts at a scaled Jacobian of 0.29 is held above 0.22, not let down to half (0.145)."""
    from thickwall.wall.offset.mss import _guard_thresholds
    from thickwall.wall.offset.common import quad_normals
    from thickwall.wall.quality import scaled_jacobians

    outer = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    quads = np.arange(4)[None]
    results = {}
    for lean in (0.0, 3.3, 8.0):                  # columns leaning along x: the start cell shears
        inner = outer - [[-lean * 0.05, 0, 0.05]] * 4
        start = scaled_jacobians(np.concatenate([inner, outer]), np.array([[0, 1, 2, 3, 4, 5, 6, 7]]))[0]
        _, min_jacobians = _guard_thresholds(inner, outer, quads, quad_normals(outer, quads), 0.1, 0.32, 0.22)
        results[lean] = (start, min_jacobians[0])
    assert results[0.0][1] == pytest.approx(0.32)                   # a good cell: the option's threshold
    start, held = results[3.3]
    assert 0.24 < start < 0.45 and held == pytest.approx(0.22)     # not half of its start
    start, held = results[8.0]
    assert start < 0.2 and held == pytest.approx(0.9 * start)      # starts near the floor: just below its start


@pytest.mark.parametrize("radius, expected", [(1.5, True), (2.4, True), (4.0, False), (1e6, False)])
def test_crease_cells_are_those_over_edges_sharper_than_the_wall(radius, expected):
    """On a cylinder of radius r with its normals as columns, a wall of t = 1.5 ends on
    (r - t) / r of each quad's area: under 0.6 (a crease of the inner level set, or none
    left at all) for r < 3.75, over it beyond; a plane (r -> infinity) has none."""
    from thickwall.wall.offset.mss import crease_cells
    from thickwall.wall.offset.common import quad_normals

    n_u, n_v = 24, 6
    theta = 2 * np.pi * np.arange(n_u) / n_u
    z = np.arange(n_v, dtype=float)
    points = np.stack([radius * np.cos(theta)[:, None] + 0 * z, radius * np.sin(theta)[:, None] + 0 * z,
                       0 * theta[:, None] + z], axis=2).reshape(-1, 3)
    normals = np.stack([np.cos(theta)[:, None] + 0 * z, np.sin(theta)[:, None] + 0 * z, 0 * theta[:, None] + 0 * z],
                       axis=2).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v - 1), indexing="ij")
    a = (i * n_v + j).ravel()
    b = (((i + 1) % n_u) * n_v + j).ravel()
    quads = np.stack([a, b, b + 1, a + 1], axis=1)              # outward: u then z
    reference = quad_normals(points, quads)
    assert np.all(np.einsum("mk,mk->m", reference, normals[quads].mean(axis=1)) > 0)
    crease = crease_cells(points, normals, np.full(len(points), 1.5), quads, reference, 0.6)
    assert np.all(crease == expected)


def test_mss_options_defaults_accepted():
    options = MSSOptions()
    assert options.max_steps >= 1 and options.check_every >= 1


def test_offset_normal_exact_sphere_nodes():
    """Nodes and normals of an exact sphere: p - t n lies at radius r - t to round-off."""
    rng = np.random.default_rng(2)
    n = rng.standard_normal((400, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    quads = np.arange(400).reshape(100, 4)
    outer = QuadSurface(R_OUT * n, quads, n)
    t = rng.uniform(0.5, 5.0, 400)
    inner = offset_normal(outer, t)
    np.testing.assert_allclose(np.linalg.norm(inner.points, axis=1), R_OUT - t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(inner.quads, outer.quads)


def test_offset_normal_of_a_fitted_sphere(sphere_stage):
    """On the fitted sphere: |p - t n| = |p| - t up to the fit's normal error, and r - t to the fit accuracy."""
    outer = sphere_stage.outer
    inner = offset_normal(outer, np.full(len(outer.points), D_SPHERE))
    r_out = np.linalg.norm(outer.points, axis=1)
    r_in = np.linalg.norm(inner.points, axis=1)
    assert np.abs(r_in - (r_out - D_SPHERE)).max() < 5e-4
    assert np.abs(r_in - R_IN).max() < 0.02
    assert np.abs(r_out - R_OUT).max() < 0.02


@pytest.mark.parametrize("method", METHODS)
def test_build_wall_is_deterministic(sphere_stage, sphere_wall, method):
    first = sphere_wall if method == "mss" else build_wall(sphere_stage, D_SPHERE, 3, method)
    again = build_wall(sphere_stage, D_SPHERE, 3, method)
    assert first.inner.points.tobytes() == again.inner.points.tobytes()
    assert np.array_equal(first.mesh.hexahedra, again.mesh.hexahedra)
    assert first.mesh.points.tobytes() == again.mesh.points.tobytes()


@pytest.mark.parametrize("thickness, layers, method", [
    (0.0, 3, "mss"), (-1.0, 3, "mss"), (float("nan"), 3, "mss"), (float("inf"), 3, "mss"),
    (3.0, 0, "mss"), (3.0, 65, "mss"), (3.0, 2.5, "mss"), (3.0, True, "mss"), (3.0, 3, "laplace"),
])
def test_build_wall_rejects_bad_options(sphere_stage, thickness, layers, method):
    with pytest.raises(GeometryError):
        build_wall(sphere_stage, thickness, layers, method)


@pytest.mark.parametrize("method", METHODS)
def test_build_wall_rejects_flat_cells(sphere_stage, method):
    """2 mm quads: a wall of 0.004 mm in 2 layers makes cells 1000 times wider than thick; 0.003 mm more."""
    with pytest.raises(GeometryError, match=r"cells 1\.33e\+03 times wider than thick \(at most 1000\)"):
        build_wall(sphere_stage, 0.003, 2, method)
    check_wall_options(0.004, 2, method, sphere_stage.spacing)


def test_every_method_on_the_shell(sphere_stage):
    """Same grid, three methods: all keep the grid and give the sphere its 3 mm wall."""
    for method in METHODS:
        wall = build_wall(sphere_stage, D_SPHERE, 2, method)
        np.testing.assert_array_equal(wall.inner.quads, sphere_stage.outer.quads)
        assert wall.report["valid"], (method, summary(wall.report))
        assert abs(wall.report["thickness"]["mean"] - D_SPHERE) < 0.01, method


def test_fitted_sphere_sampling_is_the_default(sphere_stage):
    assert sphere_stage.spacing == 2.0
    ref = sample_quads(sphere_stage.surface, 2.0)
    np.testing.assert_array_equal(ref.points, sphere_stage.outer.points)
    assert fit.surface_volume(sphere_stage.surface) == pytest.approx(4 / 3 * math.pi * R_OUT**3, rel=1e-3)


@pytest.mark.slow
def test_crease_guard_serves_remeshed_quads_only():
    """The S-bent rectum phantom's surface, remeshed (no ``uv``), has crease cells guarded at
    0.25 over its 4.3 mm edges; its B-spline grid (``uv`` known) keeps 0.32 everywhere."""
    from thickwall.phantoms import corpus
    from thickwall.pipeline import fit_stage, prepare

    remeshed = fit_stage(prepare(corpus.s_rectum().truth), 2.0)
    assert remeshed.outer.uv is None
    wall = build_wall(remeshed, 5.5, 3)
    assert wall.report["offset"]["crease_cells"] > 0 and wall.report["valid"]
    assert wall.report["scaled_jacobian"]["min"] >= 0.25 - 1e-6
    grid = shared_fits.phantom_stage("rectum")
    assert grid.outer.uv is not None
    assert build_wall(grid, 5.5, 3).report["offset"]["crease_cells"] == 0
