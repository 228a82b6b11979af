"""The thickness plan's estimate of the largest inscribed sphere, and walls too thick for any lumen.

Fitted phantoms of known inscribed radius: the sphere of radius 20 mm (10K noise-free
points) and the thin ellipsoid of semi-axes 15, 10 and 3.5 mm (20K points, sigma 0.3 mm,
1 % erroneous), both at the default spacing of 2 mm.
"""

import re

import numpy as np
import pytest

from thickwall import phantoms
from thickwall.errors import GeometryError
from thickwall.mesh import TriangleSurface
from thickwall.pipeline import Prepared, build_wall, fit_stage
from thickwall.surface.sample import sample_quads
from thickwall.wall.thickness import inscribed_radius, plan_thickness


@pytest.fixture(scope="module")
def sphere_stage():
    p = np.random.default_rng(0).standard_normal((10_000, 3))
    return fit_stage(Prepared(20.0 * p / np.linalg.norm(p, axis=1, keepdims=True), "sphere"), 2.0)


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
