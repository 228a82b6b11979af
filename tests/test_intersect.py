"""Tests of thickwall.intersect (rays, self-intersections, crossings) against brute force."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thickwall.mesh import intersect

from meshes import icosphere, grid, box, bumpy_sphere, merge, brute_rays, brute_pairs, as_set, moller_trumbore_rays

RNG = np.random.default_rng(12345)


# ------------------------------------------------------------------------- rays


def test_ray_hits_matches_brute_force():
    v, f = merge(bumpy_sphere(2), icosphere(2, 0.4, (0.3, 0.2, 1.8)))
    o = RNG.uniform(-2, 2.5, size=(400, 3))
    d = RNG.normal(size=(400, 3))
    lmax = RNG.uniform(0.05, 3.0, 400)
    np.testing.assert_allclose(intersect.ray_hits(o, d, v, f, lmax), brute_rays(o, d, v, f, lmax), rtol=1e-12)
    o = v[RNG.integers(0, len(v), 200)]             # rays starting on the surface, any direction
    d = RNG.normal(size=(200, 3))
    np.testing.assert_allclose(intersect.ray_hits(o, d, v, f, 1.0), brute_rays(o, d, v, f, 1.0), rtol=1e-12)


def test_ray_hits_analytic():
    v, f = box(3)
    d = RNG.normal(size=(500, 3))
    hit = intersect.ray_hits(np.zeros((500, 3)), d, v, f, 10.0)
    np.testing.assert_allclose(hit, np.linalg.norm(d, axis=1) / np.abs(d).max(axis=1), rtol=1e-12)
    assert np.all(np.isinf(intersect.ray_hits(np.zeros((500, 3)), d, v, f, 0.99)))       # too short
    aim = np.concatenate([v, v[f].mean(axis=1), (v[f[:, 0]] + v[f[:, 1]]) / 2])  # at vertices and edges
    hit = intersect.ray_hits(np.zeros((len(aim), 3)), aim, v, f, 10.0)
    np.testing.assert_allclose(hit, np.linalg.norm(aim, axis=1), rtol=1e-12)
    vs, fs = icosphere(4, radius=5.0)
    sag = 5.0 - np.linalg.norm(vs[fs].mean(axis=1), axis=1).min()
    hit = intersect.ray_hits(np.zeros((500, 3)), d, vs, fs, 20.0)
    assert np.all((hit <= 5.0 + 1e-12) & (hit >= 5.0 - sag - 1e-12))
    # from the surface inwards: the start triangle is ignored, the far side is hit at ~ diameter
    o = vs[:50]
    hit = intersect.ray_hits(o, -o, vs, fs, 20.0)
    assert np.all(np.abs(hit - 10.0) <= 2 * sag + 1e-9)
    assert np.all(np.isinf(intersect.ray_hits(o, o, vs, fs, 20.0)))                      # outwards: nothing
    assert np.all(np.isinf(intersect.ray_hits(o + 20.0, o, vs, fs, 20.0)))               # away, outside


def test_ray_hits_exits_only():
    """Only the triangles a ray leaves through: from a hair outside the sphere, inwards, the far side."""
    vs, fs = icosphere(4, radius=5.0)
    centres = vs[fs].mean(axis=1)
    outward = centres / np.linalg.norm(centres, axis=1, keepdims=True)
    o = 5.0 * outward[:100] + 1e-3 * outward[:100]                 # just outside the chord of each face
    near = intersect.ray_hits(o, -outward[:100], vs, fs, 20.0)
    far = intersect.ray_hits(o, -outward[:100], vs, fs, 20.0, exits_only=True)
    assert np.all(near < 0.1) and np.all(np.abs(far - 10.0) < 0.1)
    d = RNG.normal(size=(300, 3))                                    # from inside, every hit is an exit
    np.testing.assert_array_equal(intersect.ray_hits(np.zeros((300, 3)), d, vs, fs, 20.0, exits_only=True),
                                  intersect.ray_hits(np.zeros((300, 3)), d, vs, fs, 20.0))
    assert np.all(np.isinf(intersect.ray_hits(o + 20.0 * outward[:100], -outward[:100], vs, fs, 10.0, exits_only=True)))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shift=st.floats(-1e3, 1e3), scale=st.floats(0.01, 100.0),
       on_surface=st.booleans(), exits_only=st.booleans(), axis_aligned=st.booleans())
def test_ray_hits_kernel_matches_every_pair(seed, shift, scale, on_surface, exits_only, axis_aligned):
    """The hierarchy's descent (thickwall.mesh.kernels.bvh_first_hits) finds the first hit an
    exhaustive test of every ray against every triangle finds, also for rays that start on
    the surface, only exits, and directions along the axes (flat slabs)."""
    rng = np.random.default_rng(seed)
    v, f = merge(bumpy_sphere(1), icosphere(1, 0.4, (0.3, 0.2, 1.8)))
    v = v * scale + shift
    n = 120
    o = v[rng.integers(0, len(v), n)] if on_surface else rng.uniform(-2, 2.5, (n, 3)) * scale + shift
    d = np.eye(3)[rng.integers(0, 3, n)] * rng.choice([-1.0, 1.0], (n, 1)) if axis_aligned \
        else rng.normal(size=(n, 3))
    lmax = rng.uniform(0.05, 4.0, n) * scale
    ignore = 1e-6 * scale
    np.testing.assert_allclose(intersect.ray_hits(o, d, v, f, lmax, ignore_within=ignore, exits_only=exits_only),
                               moller_trumbore_rays(o, d, v, f, lmax, ignore, exits_only), rtol=1e-9)


# ----------------------------------------------------------------- intersections


def test_no_self_intersections_on_sphere_and_box():
    assert intersect.self_intersections(*icosphere(3)).shape == (0, 2)
    assert intersect.self_intersections(*box(3)).shape == (0, 2)
    assert intersect.self_intersections(*bumpy_sphere(3)).shape == (0, 2)


def test_self_intersections_two_overlapping_spheres():
    a = icosphere(2, 1.0)
    b = icosphere(2, 0.9, (1.1, 0.13, 0.07))
    v, f = merge(a, b)
    pairs = intersect.self_intersections(v, f)
    assert len(pairs) > 0 and pairs.dtype.kind == "i"
    assert np.all(pairs[:, 0] < pairs[:, 1])
    n = len(a[1])
    assert np.all((pairs[:, 0] < n) & (pairs[:, 1] >= n))         # always one of each sphere
    assert as_set(pairs) == brute_pairs(v, f, v, f, exclude_shared=True)
    cross = intersect.surfaces_intersect(*a, *b)
    assert as_set(cross) == {(i, j - n) for i, j in as_set(pairs)}


def test_self_intersections_vertex_pushed_through():
    v, f = icosphere(3)
    top = int(np.argmax(v[:, 2]))
    v = v.copy()
    v[top] = [0.01, 0.02, -1.3]                     # through the south pole region
    pairs = intersect.self_intersections(v, f)
    assert len(pairs) > 0
    assert as_set(pairs) == brute_pairs(v, f, v, f, exclude_shared=True)
    incident = np.any(f == top, axis=1)
    assert np.all(incident[pairs[:, 0]] | incident[pairs[:, 1]])


def test_surfaces_intersect():
    a, b = icosphere(3, 1.0), icosphere(3, 1.05)
    assert intersect.surfaces_intersect(*a, *b).shape == (0, 2)
    c = icosphere(2, 0.8, (0.9, -0.2, 0.3))
    pairs = intersect.surfaces_intersect(*a, *c)
    assert len(pairs) > 0
    assert as_set(pairs) == brute_pairs(*a, *c)
    # touching (a shared face, coplanar) is not an intersection
    v, f = grid(5)
    assert intersect.surfaces_intersect(v, f, v + [0, 0, 1e-13], f).shape == (0, 2)
    flat = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    for tip, crosses in ((0.0, False), (1e-12, False), (-1e-7, True)):   # a vertex onto the face
        upright = np.array([[0.25, 0.25, tip], [0.3, 0.1, 1.0], [0.1, 0.4, 1.0]])
        assert len(intersect.surfaces_intersect(*flat, upright, [[0, 1, 2]])) == crosses
    through_edge = np.array([[0.625, 0.625, -1.0], [0.375, 0.375, 1.0], [1.0, 1.0, 0.5]])  # edges cross
    assert len(intersect.surfaces_intersect(*flat, through_edge, [[0, 1, 2]])) == 0
    assert len(intersect.surfaces_intersect(*flat, through_edge - [0.01, 0.01, 0], [[0, 1, 2]])) == 1
    edge_on = np.array([[-0.5, 0.3, 0.0], [1.5, 0.3, 0.0], [0.5, 0.3, 1.0]])  # an edge in the face's plane
    assert len(intersect.surfaces_intersect(*flat, edge_on, [[0, 1, 2]])) == 0
