"""The thickness plan: the largest inscribed sphere, walls too thick for any lumen, the
gradient limit that spreads a cap, the thin-section test and the capped share.

Fitted phantoms of known inscribed radius: the sphere of radius 20 mm (10K noise-free
points) and the thin ellipsoid of semi-axes 15, 10 and 3.5 mm (20K points, sigma 0.3 mm,
1 % erroneous), both at the default spacing of 2 mm.
"""

import re

import numpy as np
import pytest

import shared_fits
from thickwall import phantoms
from thickwall.errors import GeometryError
from thickwall.mesh import QuadSurface, TriangleSurface
from thickwall.mesh.geometry import triangle_areas, vertex_normals
from thickwall.pipeline import Prepared, build_wall, fit_stage
from thickwall.surface.sample import sample_quads
from thickwall.wall.thickness import (MATERIAL, gradient_limited, inscribed_radius, inward_widths, plan_thickness,
                                     thin_sections)


@pytest.fixture(scope="module")
def sphere_stage():
    return shared_fits.exact_sphere_stage()      # 10K noise-free points (default_rng(0)), 2 mm, fitted once


@pytest.fixture(scope="module")
def ellipsoid_stage():
    cloud = phantoms.sample_cloud(phantoms.thin_ellipsoid(), 20_000, 0.3, 0.01, seed=1)
    return fit_stage(Prepared(cloud.points, "sphere"), 2.0)


def test_inscribed_radius_of_the_sphere(sphere_stage):
    # the rays alone (no deepest reach) find the centre
    radius = inscribed_radius(sphere_stage.outer, sphere_stage.outer_reference)
    assert 19.8 <= radius <= 20.1, radius
    plan = plan_thickness(sphere_stage.outer, sphere_stage.outer_reference, 3.0)
    assert plan.inscribed_radius == pytest.approx(radius, abs=0.1)
    assert plan.summary()["inscribed_radius_mm"] == plan.inscribed_radius
    assert not plan.capped.any()


@pytest.mark.parametrize("spacing", [2.0, 3.0, 4.0, 6.0])
def test_coarse_quads_see_no_narrow_lumen(sphere_stage, spacing):
    """Where the reference's chords pass a hair inside the outer nodes the rays enter them first:
    that is no opposite wall (it capped the whole sphere to 5 % of the wall at 4 mm quads)."""
    outer, fine = sample_quads(sphere_stage.surface, spacing), sample_quads(sphere_stage.surface, spacing / 4)
    plan = plan_thickness(outer, TriangleSurface(fine.points, fine.triangles()), 1.5)
    assert not plan.capped.any()
    assert np.all(np.isinf(plan.width))        # no opposite wall within two walls and the gap


def test_inscribed_radius_of_the_thin_ellipsoid(ellipsoid_stage):
    radius = inscribed_radius(ellipsoid_stage.outer, ellipsoid_stage.outer_reference)
    assert 3.3 <= radius <= 3.7, radius


def test_a_wall_thinner_than_the_inscribed_radius_is_planned(ellipsoid_stage):
    plan = plan_thickness(ellipsoid_stage.outer, ellipsoid_stage.outer_reference, 3.0)
    assert 3.3 <= plan.inscribed_radius <= 3.7
    assert plan.target.max() > 0.5 * 3.0       # somewhere most of the wall is kept


@pytest.mark.parametrize("thickness", [5.0, 3.8, 1e6])
def test_a_wall_as_thick_as_the_organ_is_refused(ellipsoid_stage, thickness):
    with pytest.raises(GeometryError, match=re.escape(f"a wall of {thickness:g} mm leaves no lumen anywhere: ")
                       + r"the largest sphere inside the organ has a radius of about 3\.[3-7]"):
        plan_thickness(ellipsoid_stage.outer, ellipsoid_stage.outer_reference, thickness)


def test_build_wall_refuses_before_offsetting(sphere_stage):
    with pytest.raises(GeometryError, match="no lumen anywhere"):
        build_wall(sphere_stage, 20.5, 2, "normal")


# ----------------------------------------------------------------------------- gradient limit

def grid_quads(n):
    """A flat n x n grid of unit quads: points (n*n, 3), quads ((n-1)^2, 4)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    points = np.stack([i.ravel(), j.ravel(), np.zeros(n * n)], axis=1).astype(float)
    idx = np.arange(n * n).reshape(n, n)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return points, quads


def test_gradient_limit_is_the_min_plus_transform():
    """min_j (t_j + slope * path(i, j)) on the quad edges, checked against Floyd-Warshall."""
    from scipy.sparse.csgraph import floyd_warshall
    from thickwall.wall.thickness import _edge_graph

    points, quads = grid_quads(7)
    target = np.random.default_rng(3).uniform(0.5, 5.0, len(points))
    target[[5, 30]] = [0.1, 0.3]
    out = gradient_limited(target, points, quads, 0.4)
    paths = floyd_warshall(_edge_graph(points, quads), directed=False)
    assert np.allclose(out, (target[None, :] + 0.4 * paths).min(axis=1))
    # the limit holds along every edge, and nothing is raised
    e = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]]])
    assert np.all(np.abs(out[e[:, 0]] - out[e[:, 1]]) <= 0.4 * 1.0 + 1e-12)
    assert np.all(out <= target)


def test_a_cap_spreads_by_the_slope_not_by_rings():
    """One capped node of a flat grid: its neighbours rise by slope x distance and the nodes
    farther than (d - cap) / slope keep the full wall (ten rounds of averaging touched all)."""
    points, quads = grid_quads(21)
    target = np.full(len(points), 5.5)
    centre = 10 * 21 + 10
    target[centre] = 1.5
    out = gradient_limited(target, points, quads, 0.5)
    path = np.abs(points - points[centre])[:, :2].sum(axis=1)      # edges of a grid: Manhattan paths
    assert np.allclose(out, np.minimum(5.5, 1.5 + 0.5 * path))
    assert np.all(out[path >= 8] == 5.5)          # (5.5 - 1.5) / 0.5 = 8 edges out, the wall is whole


def test_plan_rejects_a_bad_slope(sphere_stage):
    with pytest.raises(GeometryError, match="slope"):
        plan_thickness(sphere_stage.outer, sphere_stage.outer_reference, 3.0, slope=0.0)


# ----------------------------------------------------------------------------- thin sections

def test_probes_that_pass_near_the_surface_are_no_thin_section(sphere_stage, ellipsoid_stage):
    """Normals tilted 80 degrees off the sphere's pass within 3 mm of its surface, on one
    side: no thin section. Along the thin ellipsoid's long axis the probes run between its
    faces, 3.5 mm away on both sides: a thin section."""
    outer = sphere_stage.outer
    n = outer.normals
    tangent = np.cross(n, [0.3, 0.5, 0.8])
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    grazing = QuadSurface(outer.points, outer.quads, np.cos(np.radians(80)) * n + np.sin(np.radians(80)) * tangent)
    # (a QuadSurface checks the shapes; the tilted normals are unit)
    nodes = np.arange(0, len(n), 7)
    two_sided, depth = thin_sections(grazing.points[nodes], grazing.normals[nodes], sphere_stage.outer_reference,
                                     np.full(len(nodes), 6.0))
    assert np.percentile(depth, 90) < 3.0 and not two_sided.any()
    e = ellipsoid_stage.outer
    tips = np.flatnonzero(np.abs(e.normals[:, 0]) > np.cos(np.radians(10)))   # normals along the long axis
    two_sided, depth = thin_sections(e.points[tips], e.normals[tips], ellipsoid_stage.outer_reference,
                                     np.full(len(tips), 12.0))
    assert two_sided.all() and np.all(depth < 3.8)


# ----------------------------------------------------------------------------- capped share

def vertex_areas(points, triangles):
    a = triangle_areas(points, triangles) / 3.0
    return np.bincount(triangles.ravel(), np.repeat(a, 3), len(points))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["collapsed_rectum"])     # pinched_rectum: 8.2 % for 4.4 % (25 s more)
def test_capped_share_is_the_share_narrower_than_two_walls(name):
    """The capped share (by area) is close to the share whose lumen, by rays along the true
    inward normals of the truth, is narrower than 2 d + gap, not ten rings more.

    Measured (d = 5.5 mm, gap 1.1 mm, 40K points, noise 0.3 mm, 1 % outliers; 20K truth
    vertices): pinched rectum 8.2 % capped for 4.4 % narrow by rays (plus 0.9 % thin
    sections seen along their length, which rays do not see; ten rounds of averaging:
    31.8 %); collapsed rectum 22.0 % for 20.5 % (plus 2.1 %; before: 43.9 %).
    """
    from thickwall.phantoms import corpus

    phantom = (corpus.CORPUS.get(name) or phantoms.PHANTOMS[name])()
    stage = fit_stage(Prepared(phantoms.sample_cloud(phantom, 40_000, 0.3, 0.01, 4.0, seed=1).points, "sphere"), 2.0)
    d = 5.5
    plan = plan_thickness(stage.outer, stage.outer_reference, d)
    truth = phantom.truth
    some = np.random.default_rng(0).choice(len(truth.points), 20_000, replace=False)
    normals = vertex_normals(truth.points, truth.triangles)[some]
    width = inward_widths(truth.points[some], normals, truth, 2.2 * d)
    area = vertex_areas(truth.points, truth.triangles)[some]
    narrow = area[width < 2 * d + plan.gap].sum() / area.sum()
    node_area = vertex_areas(stage.outer.points, stage.outer.triangles())
    capped = node_area[plan.capped].sum() / node_area.sum()
    assert narrow > 0.02
    assert 0.8 * narrow <= capped <= narrow + 0.05, (capped, narrow)
    assert np.array_equal(plan.capped, plan.target < d * (1 - MATERIAL))
    assert plan.summary()["capped_share"] == pytest.approx(np.mean(plan.capped))
