"""The compiled loops of the mass-spring offset against their numpy definitions."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from thickwall.wall.offset import kernels
from thickwall.wall.offset.common import quad_normals, quads_keep_orientation
from thickwall.wall.quality import scaled_jacobians

QUAD = np.array([[0, 1, 2, 3]], dtype=np.int64)
SQUARE = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])


def readonly(a):
    """``a``, read-only: offset_mss passes the outer points so, and a writable array would make numba
    compile close_pairs a second time (some 7 s on a fresh cache) for the same code."""
    a.setflags(write=False)
    return a


def numpy_cell_ok(inner, outer, quads, min_sine, min_jacobian):
    """The guard's test written with the library's numpy functions."""
    cells = np.concatenate([quads, quads + len(inner)], axis=1)
    sj = scaled_jacobians(np.concatenate([inner, outer]), cells)
    turn = quads_keep_orientation(inner, quads, quad_normals(outer, quads), min_sine) if min_sine > 0 else True
    return (sj >= min_jacobian) & turn


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 1.5), st.sampled_from([0.0, 0.05, 0.2]),
       st.sampled_from([0.0, 0.32, 0.6]))
def test_cell_ok_matches_scaled_jacobian_and_oriented_angles(seed, jitter, min_sine, min_jacobian):
    # The outer face is a unit square at z = 1 (normal +z); the inner face is a jittered
    # copy at z = 0, so the cells range from cubes to badly folded ones.
    rng = np.random.default_rng(seed)
    outer = SQUARE + [0, 0, 1]
    inner = SQUARE + jitter * rng.normal(size=(4, 3))
    expected = numpy_cell_ok(inner, outer, QUAD, min_sine, min_jacobian)
    got = kernels.cells_ok(inner, outer, QUAD, quad_normals(outer, QUAD), min_sine, min_jacobian)
    # Equal unless the test sits on a rounding edge of its threshold.
    cells = np.concatenate([QUAD, QUAD + 4], axis=1)
    sj = scaled_jacobians(np.concatenate([inner, outer]), cells)[0]
    if abs(sj - min_jacobian) > 1e-9:
        assert got[0] == expected[0]


def test_cell_ok_on_a_cube_and_a_flipped_cell():
    outer = SQUARE + [0, 0, 1]
    normals = quad_normals(outer, QUAD)
    assert kernels.cells_ok(SQUARE.copy(), outer, QUAD, normals, 0.1, 0.99)[0]
    flipped = SQUARE[[0, 3, 2, 1]].copy()  # the inner face turns the other way
    assert not kernels.cells_ok(flipped, outer, QUAD, normals, 0.0, 0.0)[0]
    pushed_through = SQUARE + [0, 0, 2.0]  # the inner face beyond the outer one
    assert not kernels.cells_ok(pushed_through, outer, QUAD, normals, 0.0, 0.0)[0]


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.05, 0.5), st.floats(0.0, 0.3))
def test_close_pairs_are_exactly_the_pairs_within_the_radius(seed, radius, exclusion):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, size=(400, 3))
    outer = readonly(x + rng.normal(scale=0.05, size=x.shape))
    got = kernels.close_pairs(x, outer, radius, exclusion)
    assert np.all(got[:, 0] < got[:, 1])
    want = cKDTree(x).query_pairs(radius, output_type="ndarray")
    want = want[np.linalg.norm(outer[want[:, 0]] - outer[want[:, 1]], axis=1) > exclusion]
    assert {tuple(p) for p in got} == {tuple(p) for p in np.sort(want, axis=1)}


def test_close_pairs_of_a_flat_cloud():
    # A zero extent along one axis must not break the cell list.
    x = np.stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)], axis=1)
    pairs = kernels.close_pairs(x, readonly(x.copy()), 0.03, 0.0)
    assert len(pairs) == 49


def test_track_nearest_walks_to_the_nearest_sample_of_a_plane_grid():
    g = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0), indexing="ij"), axis=-1).reshape(-1, 2)
    samples = np.c_[g, np.zeros(len(g))]
    neighbours = cKDTree(samples).query(samples, k=9)[1][:, 1:].astype(np.int64)
    rng = np.random.default_rng(3)
    x = np.c_[rng.uniform(2, 27, size=(100, 2)), rng.uniform(1, 4, size=100)]
    nearest = np.zeros(len(x), np.int64)  # every walk starts at the far corner
    kernels.track_nearest(x, nearest, samples, neighbours)
    d_walk = np.linalg.norm(samples[nearest] - x, axis=1)
    d_true = cKDTree(samples).query(x)[0]
    np.testing.assert_allclose(d_walk, d_true, atol=1e-12)


@given(st.integers(0, 2**31 - 1), st.floats(0.001, 0.5))
@settings(max_examples=30, deadline=None)
def test_follow_nearest_skips_only_what_a_walk_would_keep(seed, step):
    """Particles drifting over a bumpy sheet: skipping by the slack gives the same samples as walking."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0), indexing="ij"), axis=-1).reshape(-1, 2)
    samples = np.c_[g + rng.normal(0, 0.2, g.shape), rng.normal(0, 0.3, len(g))]
    neighbours = cKDTree(samples).query(samples, k=9)[1][:, 1:].astype(np.int64)
    x = np.c_[rng.uniform(3, 16, size=(60, 2)), rng.uniform(0.5, 3, size=60)]
    walked, followed = np.zeros(len(x), np.int64), np.zeros(len(x), np.int64)
    anchor, slack = x.copy(), np.zeros(len(x))
    skipped = 0
    for _ in range(20):
        x += rng.normal(0, step, x.shape)
        kernels.track_nearest(x, walked, samples, neighbours)
        before = anchor.copy()
        kernels.follow_nearest(x, followed, samples, neighbours, anchor, slack)
        skipped += int(np.sum(np.all(anchor == before, axis=1)))
        np.testing.assert_array_equal(followed, walked)
    if step < 0.01:
        assert skipped > 0
