"""The fields solved in the wall (thickwall.wall.field) and the geometric offset built on them.

Held to closed forms: the signed distance of a sphere, the harmonic field between two
concentric spheres (``u(r) = (1/R - 1/r) / (1/R - 1/r_i)``), radial streamlines; and to the
properties the geometric offset promises by construction: every inner node on its level set
(its distance to the outer surface is its target), no inverted cell where the organ is more
convex than the wall is thick, open walls with their cut ends, curved columns kept by the mesh.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import meshes
from thickwall.errors import GeometryError
from thickwall.mesh import QuadSurface, TriangleSurface
from thickwall.mesh.geometry import closest_points, star_closest_finder
from thickwall.pipeline import build_wall, fit_stage, prepare
from thickwall.wall.field import BandGrid, DistanceBand, distance_band, harmonic_field, slope_limited, trace
from thickwall.wall.field.distance import ascent_pointers_reference, ascent_values
from thickwall.wall.field.grid import _CORNERS
from thickwall.wall.hexmesh import build_hexmesh, end_labels
from thickwall.wall.offset import GeometricOptions, offset_geometric
from thickwall.wall.offset.common import inner_normals
from thickwall.wall.quality import scaled_jacobians

R = 10.0


@pytest.fixture(scope="module")
def sphere():
    v, f = meshes.icosphere(5, R)
    return TriangleSurface(v, f)


@pytest.fixture(scope="module")
def band(sphere):
    seeds = sphere.points[::7]
    return distance_band(sphere, seeds, 0.5, inside=3.0, outside=1.0)


def test_star_finder_matches_exact_closest_points(sphere):
    rng = np.random.default_rng(0)
    q = rng.normal(size=(2000, 3))
    q = q / np.linalg.norm(q, axis=1, keepdims=True) * rng.uniform(6, 12, (2000, 1))
    exact = closest_points(q, sphere.points, sphere.triangles)[0]
    star = star_closest_finder(sphere.points, sphere.triangles)(q)[0]
    assert np.all(star >= exact - 1e-12)
    np.testing.assert_allclose(star, exact, atol=1e-9)


def test_band_is_the_signed_distance_of_the_sphere(band):
    r = np.linalg.norm(band.grid.positions(), axis=1)
    # The icosphere's chords sag by at most edge^2 / 8R (edges ~0.3 mm here).
    np.testing.assert_allclose(band.phi, R - r, atol=3e-3)
    assert band.phi.max() <= 3.0 and band.phi.min() >= -1.0
    # Every node of the shell between the depths is in the band (grown from a seventh of the vertices).
    h = band.grid.h
    assert band.grid.size > 0.9 * 4 * np.pi * R ** 2 * 4.0 / h ** 3 * (1 - 0.15)
    assert not band.beyond.any()


def test_grid_lookups_round_trip(band):
    grid = band.grid
    nodes = np.arange(0, grid.size, 97)
    assert np.array_equal(grid.find(grid.index[nodes]), nodes)
    assert np.all(grid.find(np.array([-1, grid.index.max() + 1])) == -1)
    values = grid.positions() @ np.array([1.0, -2.0, 0.5])         # linear: interpolated exactly
    inside = grid.positions(nodes[:50]) + 0.3 * grid.h
    got, complete = grid.interpolate(values, inside)
    np.testing.assert_allclose(got[complete], (inside @ np.array([1.0, -2.0, 0.5]))[complete], atol=1e-9)
    assert complete.mean() > 0.5


def _random_band(seed: int, fill: float) -> BandGrid:
    """A band of a random share ``fill`` of the nodes of a random box (odd sizes: blocks cut by its faces)."""
    rng = np.random.default_rng(seed)
    shape = rng.integers(1, 23, 3)
    keep = rng.random(int(shape.prod())) < fill
    return BandGrid(rng.normal(size=3), float(rng.uniform(0.3, 2.0)), shape, np.flatnonzero(keep).astype(np.int64))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
def test_the_compiled_lookups_are_the_sorted_searches(seed, fill):
    # The block table against a binary search of the sorted indices, and the voxel corners
    # against their numpy form: the same band positions, bit-identical weights, inside the box,
    # on its faces and outside it.
    grid = _random_band(seed, fill)
    rng = np.random.default_rng(seed + 1)
    total = int(grid.shape.prod())
    linear = rng.integers(-3, total + 3, 500)
    np.testing.assert_array_equal(grid.find(linear), grid.find_sorted(linear))
    np.testing.assert_array_equal(grid.find(grid.index), np.arange(grid.size))
    points = grid.origin + rng.uniform(-1.5, grid.shape + 0.5, (300, 3)) * grid.h
    nodes, weights = grid.corners(points)
    local = (points - grid.origin) / grid.h
    base = np.floor(local).astype(np.int64)
    frac = local - base
    expected = grid.find_sorted(grid.linear(base[:, None, :] + _CORNERS[None]))
    np.testing.assert_array_equal(nodes, expected)
    np.testing.assert_array_equal(weights, np.where(_CORNERS[None] == 1, frac[:, None, :],
                                                    1 - frac[:, None, :]).prod(axis=2))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.2, 1.0))
def test_the_compiled_ascent_is_its_numpy_reference(seed, fill):
    # Random heights (ties included: a few levels only) on a random band, some nodes past a
    # cut rim: every node points to the same neighbour as the numpy version, and the ascent's
    # end value is the value at the end of that pointer chain.
    grid = _random_band(seed, fill)
    rng = np.random.default_rng(seed + 2)
    n = grid.size
    phi = np.round(rng.uniform(-1.0, 3.0, n), 1)
    band = DistanceBand(grid, phi, np.zeros((n, 3)), np.zeros(n, np.int64), np.full((n, 3), 1 / 3),
                        rng.random(n) < 0.1)
    from thickwall.wall.field.distance import _ascent_pointers
    up = _ascent_pointers(grid.index, *grid.table, phi, band.beyond)
    np.testing.assert_array_equal(up, ascent_pointers_reference(band))
    end = up.copy()
    for _ in range(n + 1):
        end = end[end]
    np.testing.assert_array_equal(ascent_values(band), phi[end])


def test_harmonic_field_between_concentric_spheres(band):
    t = 2.0
    field = harmonic_field(band, np.full(band.grid.size, t))
    r = np.linalg.norm(band.grid.positions(), axis=1)
    exact = (1 / R - 1 / r) / (1 / R - 1 / (R - t))
    inside = field.domain
    assert inside.sum() > 1000
    assert np.abs(field.u[inside] - exact[inside]).max() < 0.02
    assert field.residual < 1e-6 and field.iterations < 200


def test_the_harmonic_field_is_the_same_whatever_the_blas_threads(band):
    # OpenBLAS splits a dot product longer than 10 000 between its threads: without the solve on
    # one thread, the field's last bits (and later the wall's decisions) follow the thread count
    from threadpoolctl import threadpool_info, threadpool_limits

    t = 2.0
    with threadpool_limits(2, user_api="blas"):
        if max((i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"), default=1) < 2:
            pytest.skip("BLAS runs one thread here")
        two = harmonic_field(band, np.full(band.grid.size, t))
    with threadpool_limits(1, user_api="blas"):
        one = harmonic_field(band, np.full(band.grid.size, t))
    assert one.domain.sum() > 10_000
    assert np.array_equal(one.u, two.u) and one.iterations == two.iterations


def test_streamlines_are_radial_and_end_on_their_levels(sphere, band):
    t = 2.0
    field = harmonic_field(band, np.full(band.grid.size, t))
    starts = sphere.points[::50]
    levels = np.array([0.0, 0.25, 1.0])
    columns, stalled = trace(field, starts, levels, 0.1)
    assert not stalled.any()
    radial = columns[-1] - columns[0]
    cosine = np.einsum("nd,nd->n", radial, -starts) / np.linalg.norm(radial, axis=1) / R
    assert cosine.min() > 0.995
    # Each streamline meets u = c where the exact field is c (to the grid's accuracy).
    r = np.linalg.norm(columns[1], axis=1)
    exact = (1 / R - 1 / r) / (1 / R - 1 / (R - t))
    assert np.abs(exact - 0.25).max() < 0.03
    assert np.abs(np.linalg.norm(columns[-1], axis=1) - (R - t)).max() < 0.1


def test_a_streamline_ends_at_the_inner_level_where_u_stays_under_one(sphere, band):
    # u interpolated across a slit the grid does not resolve stays under 1 though the streamline
    # is on the inner surface: it ends there (the level's zero), it does not stall.
    from dataclasses import replace
    from thickwall.wall.field.harmonic import _gradient
    t = 2.0
    field = harmonic_field(band, np.full(band.grid.size, t))
    u = 0.9 * np.clip(band.phi / t, 0.0, 1.0)               # 0.9 from phi = T on: never 1
    field = replace(field, u=u, gradient=_gradient(band, u))
    columns, stalled = trace(field, sphere.points[::50], np.array([0.0, 0.5, 1.0]), 0.1)
    assert not stalled.any()
    depth = R - np.linalg.norm(columns[-1], axis=1)
    assert np.abs(depth - t).max() < 0.1                      # at phi = T to the grid's accuracy
    r = np.linalg.norm(columns[1], axis=1)
    assert np.abs(R - r - 0.5 * t / 0.9).max() < 0.05        # the middle level still where u = 0.5


def test_a_band_too_large_is_refused(sphere):
    with pytest.raises(GeometryError, match="grid nodes"):
        distance_band(sphere, sphere.points, 0.05, inside=3.0, outside=0.5, max_nodes=10_000)


def test_a_band_far_over_its_budget_is_refused_before_it_is_grown(sphere):
    """A band whose volume is over 16 budgets (the sphere's 1 257 mm^2, 3.5 mm deep, at 0.02 mm:
    about 5.5e8 nodes for 1.2e7) is refused at once, in a few megabytes; grown, it took the
    budget's 12 million nodes (about a gigabyte) before it was found too large."""
    import tracemalloc

    tracemalloc.start()
    try:
        with pytest.raises(GeometryError, match="about 5.5e"):
            distance_band(sphere, sphere.points, 0.02, inside=3.0, outside=0.5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50e6


def test_the_band_grown_in_chunks_is_the_band(sphere, band, monkeypatch):
    """Measured a few thousand frontier nodes at a time, the band is node for node the same."""
    import thickwall.wall.field.distance as distance

    monkeypatch.setattr(distance, "BAND_CHUNK", 2_000)
    chunked = distance_band(sphere, sphere.points[::7], 0.5, inside=3.0, outside=1.0)
    assert np.array_equal(chunked.grid.index, band.grid.index)
    for name in ("phi", "foot", "triangle", "weights", "beyond"):
        assert np.array_equal(getattr(chunked, name), getattr(band, name)), name


def _box_stage(edge_radius: float):
    """A 30 x 30 x 12 mm box with rounded edges of ``edge_radius`` (sharper than the wall), remeshed."""
    v, f = meshes.icosphere(5, 1.0)
    half = np.array([15.0, 15.0, 6.0]) - edge_radius
    # A rounded box: the sphere of radius r swept over the inner box (Minkowski sum).
    points = np.sign(v) * half + edge_radius * v
    return fit_stage(prepare(TriangleSurface(points, f)), 2.0)


@pytest.mark.xfail(strict=True, reason="known limit (issue 21, left open): on a box whose rounded edges and "
                   "corners are sharper than the wall, where the thickness plan caps 13 % of the nodes, "
                   "streamlines leave the band and the wall is invalid")
def test_geometric_wall_on_a_rounded_box():
    wall = build_wall(_box_stage(1.0), 3.0, 3, "geometric")
    assert wall.report["valid"] and wall.report["offset"]["stalled_streamlines"] == 0


def _levels_face_out(mesh, n):
    levels = mesh.points[:len(mesh.points) // n * n].reshape(-1, n, 3)
    q = mesh.surface_quads
    reference = np.cross(levels[0][q[:, 2]] - levels[0][q[:, 0]], levels[0][q[:, 3]] - levels[0][q[:, 1]])
    for points in levels:
        normals = np.cross(points[q[:, 2]] - points[q[:, 0]], points[q[:, 3]] - points[q[:, 1]])
        assert np.all(np.einsum("md,md->m", normals, reference) > 0)


def test_geometric_wall_on_an_open_tube_keeps_its_cut_ends():
    v, f = meshes.cylinder(n_around=96, n_height=41, radius=12.0, height=60.0)
    stage = fit_stage(prepare(TriangleSurface(v, f)), 2.0)
    wall = build_wall(stage, 2.5, 2, "geometric")
    assert wall.report["valid"] and wall.report["scaled_jacobian"]["min"] >= 0.5, wall.report["scaled_jacobian"]
    labels = end_labels(wall.mesh)
    assert set(np.unique(labels)) == {0, 1, 2}
    # The rim columns stay in their cut planes (z = 0 and z = 60).
    rim = wall.mesh.points[labels > 0]
    assert np.minimum(np.abs(rim[:, 2]), np.abs(rim[:, 2] - 60.0)).max() < 0.05
    # Each inner node 2.5 mm inside its foot on the reference triangulation, whose facets lie up to
    # 0.1 mm inside the 12 mm cylinder where the remesh's 2 mm triangles span it.
    ref = stage.outer_reference
    _, foot, *_ = closest_points(wall.inner.points, ref.points, ref.triangles)
    r = np.linalg.norm(wall.inner.points[:, :2], axis=1)
    assert np.abs(r - (np.linalg.norm(foot[:, :2], axis=1) - 2.5)).max() < 0.05
    assert np.abs(r - 9.5).max() < 0.15
    # By construction every inner node lies on its level set: 2.5 mm from the outer surface.
    assert wall.report["offset"]["level_error_mm"]["max"] < 1e-3
    assert wall.report["thickness_vs_target"]["share_within_5pct"] == 1.0
    _levels_face_out(wall.mesh, len(wall.inner.points))


def test_geometric_wall_follows_a_thickness_map_and_20_node_cells():
    v, f = meshes.icosphere(4, 15.0)
    stage = fit_stage(prepare(TriangleSurface(v, f)), 2.0)

    class Map:                                   # 2 mm at the bottom, 4 mm at the top
        points = np.array([[0, 0, -15.0], [0, 0, 15.0], [15.0, 0, 0], [-15.0, 0, 0], [0, 15.0, 0], [0, -15.0, 0]])
        thickness = np.array([2.0, 4.0, 3.0, 3.0, 3.0, 3.0])
        source = "test"

    wall = build_wall(stage, None, 2, "geometric", thickness_map=Map(), order=2)
    assert wall.report["valid"] and wall.report["quadratic"]["inverted_cells"] == 0
    # On the level set of the target at its own foot, which the map moves a little from the outer node's.
    np.testing.assert_allclose(wall.measured_thickness, wall.node_thickness, rtol=0.02)
    assert wall.report["thickness_vs_target"]["share_within_5pct"] == 1.0
    assert wall.node_thickness.min() < 2.5 and wall.node_thickness.max() > 3.5


def test_build_hexmesh_takes_curved_columns():
    v, q = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]]), np.array([[0, 1, 2, 3]])
    outer = QuadSurface(v, q, np.tile([0, 0, 1.0], (4, 1)))
    inner = outer.with_points(v - [0, 0, 1.0], outer.normals)
    columns = np.stack([v, v - [0.1, 0, 0.5], v - [0, 0, 1.0]])
    mesh = build_hexmesh(outer, inner, 2, columns)
    np.testing.assert_array_equal(mesh.points[4:8], columns[1])
    with pytest.raises(GeometryError, match="columns must have shape"):
        build_hexmesh(outer, inner, 3, columns)


def test_geometric_options_are_checked():
    with pytest.raises(GeometryError):
        GeometricOptions(across=0.5)
    with pytest.raises(GeometryError):
        GeometricOptions(step_share=0)


def test_offset_geometric_on_the_sphere_is_the_concentric_shell(sphere):
    stage = fit_stage(prepare(sphere), 2.0)
    outer = stage.outer
    result = offset_geometric(outer, stage.outer_reference, np.full(len(outer.points), 2.0), np.linspace(0, 1, 3))
    r = np.linalg.norm(result.inner.points, axis=1)
    assert np.abs(r - (R - 2.0)).max() < 0.05               # the remeshed icosphere's chords sag by up to 0.03
    depth = closest_points(result.inner.points, stage.outer_reference.points, stage.outer_reference.triangles)[0]
    np.testing.assert_allclose(depth, 2.0, atol=1e-3)
    np.testing.assert_allclose(inner_normals(result.inner.points, outer.quads, outer.normals),
                               result.inner.normals)


def test_a_fine_grid_takes_no_thick_organ_for_a_thin_section():
    """With a grid finer than half the gap, the band reaches deeper than ``T + gap / 2 + h``.

    An ascent that ends at the band's inner edge says the organ is at least that deep; a band
    only ``2 h`` deeper than the wall made every node of a thick organ look thin, and the field's
    inner surface was then the medial surface of each bump's ridge, not ``phi = T``: inverted
    columns (the shared real rectum at 1 mm quads, 3370 of them straight from the streamlines).
    """
    v, f = meshes.bumpy_sphere(5)
    stage = fit_stage(prepare(TriangleSurface(8.0 * v, f)), 2.0)
    outer = stage.outer
    result = offset_geometric(outer, stage.outer_reference, np.full(len(outer.points), 3.0), np.linspace(0, 1, 4),
                              options=GeometricOptions(across=8), gap=1.0)
    assert result.report["grid_mm"] < 0.5                  # finer than half the gap
    assert result.report["thin_section_nodes"] == 0 and result.report["stalled_streamlines"] == 0
    worst = scaled_jacobians(*_column_cells(result.columns, outer.quads)).min()
    assert worst > 0.2                                     # was -0.03, two inverted cells


def _column_cells(columns, quads):
    n = columns.shape[1]
    cells = np.concatenate([np.concatenate([quads + (l + 1) * n, quads + l * n], axis=1)
                            for l in range(columns.shape[0] - 1)])
    return columns.reshape(-1, 3), cells


def test_a_stalled_streamline_goes_straight_on_to_the_inner_surface():
    # Columns from a 15 mm sphere to its 3 mm level set (G = 12 - |x|, grad G = -x / |x|),
    # as trace leaves them when they stop: reached levels, then the stop point repeated.
    from thickwall.wall.offset.geometric import _finish_stalled
    rng = np.random.default_rng(4)
    n = rng.normal(size=(6, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    levels = np.array([0.0, 0.5, 1.0])
    start = 15.0 * n
    columns = np.repeat(start[None], 3, axis=0)
    columns[1:, :2] = 14.0 * n[:2]            # stopped 1 mm in, before the middle level
    columns[1, 2:4] = 13.5 * n[2:4]           # reached the middle level ...
    columns[2, 2:4] = 13.0 * n[2:4]           # ... and stopped 2 mm in
    # columns 4, 5 never moved: the inward normal, from their depth

    def level_at(x):
        r = np.linalg.norm(x, axis=1)
        return 12.0 - r, -x / r[:, None]

    done = _finish_stalled(columns, n, levels, level_at, np.full(6, 2.9), 0.5, 4)
    np.testing.assert_allclose(np.linalg.norm(done[-1], axis=1), 12.0, atol=1e-9)      # on the inner surface
    np.testing.assert_allclose(done[-1] / 12.0, n, atol=1e-9)                            # straight on, radially
    np.testing.assert_allclose(np.linalg.norm(done[1], axis=1), 13.5, atol=1e-9)        # levels by fraction
    np.testing.assert_array_equal(done[0], start)
    np.testing.assert_array_equal(done[1, 2:4], columns[1, 2:4])                         # reached: kept


def test_a_streamline_that_wandered_off_goes_straight_on_from_its_last_level():
    # One that reached the middle level radially, then slid 8 mm sideways (along a slit thinner
    # than the grid, say) before it stopped: finished along its chord to that level, not to the stop.
    from thickwall.wall.offset.geometric import _finish_stalled
    n = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    levels = np.array([0.0, 0.5, 1.0])
    columns = np.stack([15.0 * n, 13.5 * n, 13.2 * n + np.array([[8.0, 0.0, 0.0], [0.0, 8.0, 0.0]])])

    def level_at(x):
        r = np.linalg.norm(x, axis=1)
        return 12.0 - r, -x / r[:, None]

    done = _finish_stalled(columns, n, levels, level_at, np.full(2, 3.0), 0.5, 4)
    np.testing.assert_allclose(done[-1], 12.0 * n, atol=1e-9)
    np.testing.assert_array_equal(done[1], columns[1])
    # one that stopped near its last level keeps its own chord, as before
    near = columns.copy()
    near[2] = 13.0 * n
    np.testing.assert_allclose(_finish_stalled(near, n, levels, level_at, np.full(2, 3.0), 0.5, 4)[-1], 12.0 * n,
                               atol=1e-9)


def _plate(k: int):
    """A flat k x k grid of 1 mm quads at z = 0, facing +z: points, (k, k) node ids, quads, the QuadSurface."""
    i, j = np.meshgrid(np.arange(float(k)), np.arange(float(k)), indexing="ij")
    v = np.column_stack([i.ravel(), j.ravel(), np.zeros(k * k)])
    idx = np.arange(k * k).reshape(k, k)
    q = np.column_stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()])
    return v, idx, q, QuadSurface(v, q, np.tile([0, 0, 1.0], (k * k, 1)))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 31), share=st.floats(0.05, 1.0))
def test_the_optimisers_node_sets_are_greedy_and_share_no_quad(seed, share):
    from thickwall.wall.offset.geometric import _independent_sets

    # a 12 x 12 grid of quads, a random share of its nodes in a random order
    side = 13
    index = np.arange(side * side).reshape(side, side)
    quads = np.stack([index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]], axis=-1).reshape(-1, 4)
    rng = np.random.default_rng(seed)
    nodes = rng.permutation(side * side)[:max(1, int(share * side * side))]
    sets = _independent_sets(quads, nodes, side * side)
    assert sorted(np.concatenate(sets).tolist()) == sorted(nodes.tolist())
    rank = {int(k): i for i, k in enumerate(nodes)}
    neighbours = [set() for _ in range(side * side)]
    for q in quads:
        for a in q:
            neighbours[a].update(int(b) for b in q if b != a)
    for s, members in enumerate(sets):
        assert [rank[int(k)] for k in members] == sorted(rank[int(k)] for k in members)   # in the given order
        chosen = set(members.tolist())
        assert all(not (neighbours[k] & chosen) for k in chosen)                            # no shared quad
        for k in members:                                   # greedy: each earlier set blocked it
            assert all(neighbours[k] & set(earlier.tolist()) for earlier in sets[:s])


def test_layer_nodes_of_poor_cells_move_to_raise_them_and_nothing_else_moves():
    from thickwall.wall.offset.geometric import _cell_jacobians, _optimise_layers
    # A 6 x 6 grid of 1 mm quads, a wall 2 mm deep in two layers; one layer node pushed 0.8 mm aside.
    v, idx, q, outer = _plate(6)
    columns = np.stack([v, v - [0, 0, 1.0], v - [0, 0, 2.0]])
    columns[1, idx[2, 3]] += [0.8, 0.3, 0.0]
    before = _cell_jacobians(columns, q)
    assert before.min() < 0.3
    done, moved = _optimise_layers(outer, columns, goal=0.3, rounds=8)
    after = _cell_jacobians(done, q)
    assert moved >= 1 and after.min() > 0.5 > 0.3 > before.min()             # past the goal, then it stops
    np.testing.assert_array_equal(done[[0, 2]], columns[[0, 2]])          # outer and inner sides stay
    rim = np.concatenate([idx[0], idx[-1], idx[:, 0], idx[:, -1]])
    np.testing.assert_array_equal(done[1, rim], columns[1, rim])            # so do the rims
    # One layer: nothing to move.
    assert _optimise_layers(outer, columns[[0, 2]], 0.3, 8)[1] == 0


def test_the_default_optimiser_goal_reaches_the_cells_between_03_and_05():
    """The geometric offset's optimisers aim at 0.5 (GeometricOptions.optimise_goal, the
    relaxation's goal): an inner node whose worst cell is 0.3-0.5 is moved (at a goal of 0.3 it
    was left), on its level set, and no cell ends worse than the worst was."""
    from thickwall.wall.offset.geometric import GeometricOptions, _cell_jacobians, _optimise
    v, idx, q, outer = _plate(6)
    columns = np.stack([v, v - [0, 0, 1.0], v - [0, 0, 2.0]])
    columns[1:, idx[2, 3]] += np.array([[0.25, 0.125, 0.0], [0.5, 0.25, 0.0]])  # a leaning column
    before = _cell_jacobians(columns, q)
    assert 0.3 < before.min() < 0.5
    levels = np.array([0.0, 0.5, 1.0])

    def snap(points):
        out = np.array(points, float)
        out[:, 2] = -2.0
        return out

    assert _optimise(outer, columns, levels, snap, 0.3, 8)[1] == 0
    goal = GeometricOptions().optimise_goal
    assert goal == GeometricOptions().relax_goal == 0.5
    done, moved = _optimise(outer, columns, levels, snap, goal, 8)
    after = _cell_jacobians(done, q)
    assert moved >= 1 and after.min() > before.min() + 0.1
    np.testing.assert_allclose(done[-1, :, 2], -2.0)                         # on the inner surface
    np.testing.assert_array_equal(done[0], columns[0])                       # the outer side stays


@pytest.mark.parametrize("reported", [1, 0])
def test_the_optimisers_run_again_after_the_patch_untangler_moved_nodes(sphere, monkeypatch, reported):
    """The patch untangler's smooth penalty can leave cells it did not aim at under 0.5 (on a
    real rectum's wall the columns under 0.5 rose 952 -> 1003 through it); the monotone
    optimisers run again after it wherever it moved nodes, so no wall ends on that. Here a
    stand-in untangler shears one column (its cells 0.3-0.5): raised again when it says it moved
    nodes, left when it says none."""
    from thickwall.wall.offset import geometric

    stage = fit_stage(prepare(sphere), 2.0)
    outer = stage.outer
    levels = np.linspace(0, 1, 3)
    node = int(np.argmax(outer.points[:, 2]))
    real = geometric.untangle_patches
    seen = {}

    def shearing(columns, quads, snap, goal, **kwargs):
        columns, moved = real(columns, quads, snap, goal, **kwargs)
        columns = columns.copy()
        inner = columns[-1, node]
        sheared = inner + [0.7, 0.35, 0.0]
        sheared *= np.linalg.norm(inner) / np.linalg.norm(sheared)          # on the inner sphere
        columns[:, node] += levels[:, None] * (sheared - inner)
        seen["worst"] = scaled_jacobians(*_column_cells(columns, quads)).min()
        return columns, moved + reported

    monkeypatch.setattr(geometric, "untangle_patches", shearing)
    result = offset_geometric(outer, stage.outer_reference, np.full(len(outer.points), 2.0), levels)
    worst = scaled_jacobians(*_column_cells(result.columns, outer.quads)).min()
    assert 0.3 < seen["worst"] < 0.5
    if reported:
        assert worst > 0.5
        np.testing.assert_allclose(np.linalg.norm(result.columns[-1], axis=1), R - 2.0, atol=0.2)   # within 10 % of d
    else:
        assert worst == pytest.approx(seen["worst"])


# Shakes under which keeping a move by the worst cell alone inverted more cells (60 -> 73, ...).
@pytest.mark.parametrize("scale, seed", [(0.45, 12), (0.45, 22), (0.45, 39), (0.6, 10), (0.6, 21), (0.3, 0)])
def test_the_layer_optimiser_never_inverts_more_cells_nor_lowers_the_worst(scale, seed):
    from thickwall.wall.offset.geometric import _optimise_layers
    # Layer nodes of a 3-layer wall on a 7 x 7 grid shaken hard enough to invert some cells.
    rng = np.random.default_rng(seed)
    v, idx, q, outer = _plate(7)
    columns = np.stack([v - [0, 0, d] for d in (0.0, 1.0, 2.0, 3.0)])
    columns[1:3] += rng.normal(scale=scale, size=(2, 49, 3))

    def cells(c):
        return scaled_jacobians(*_column_cells(c, q))

    before = cells(columns)
    assert np.sum(before <= 0) > 0
    done, moved = _optimise_layers(outer, columns, goal=0.3, rounds=8)
    after = cells(done)
    assert moved > 0
    assert np.sum(after <= 0) <= np.sum(before <= 0)
    assert after.min() >= before.min() - 1e-12


@pytest.mark.parametrize("seed", range(4))
def test_crowded_ends_that_lost_their_order_are_re_placed_without_a_fold(seed):
    from thickwall.wall.offset.geometric import _cell_jacobians, _untangle
    # A 15 x 15 grid of 1 mm quads, a 3 mm wall in three layers; the inner ends of a 3 x 3 block
    # crowded into 0.2 mm and shuffled, as streamlines that meet in a crease of the inner surface.
    rng = np.random.default_rng(seed)
    v, idx, q, outer = _plate(15)
    inner = v - [0, 0, 3.0]
    block = idx[6:9, 6:9].ravel()
    inner[block, :2] = [7.0, 7.0] + rng.permutation(0.2 * (inner[block, :2] - [7.0, 7.0]))
    levels = np.linspace(0, 1, 4)
    columns = v[None] + levels[:, None, None] * (inner - v)[None]
    before = _cell_jacobians(columns, q)
    assert (before <= 0).sum() > 0

    def snap(points):                                          # the inner surface: z = -3
        return np.column_stack([points[:, :2], np.full(len(points), -3.0)])

    done, moved = _untangle(outer, columns, levels, snap)
    after = _cell_jacobians(done, q)
    assert moved > 0 and after.min() > 0.2
    np.testing.assert_allclose(done[-1][:, 2], -3.0)               # still on the level set
    np.testing.assert_array_equal(done[0], columns[0])              # the outer side stays
    rim = np.concatenate([idx[0], idx[-1], idx[:, 0], idx[:, -1]])
    np.testing.assert_array_equal(done[:, rim], columns[:, rim])
    # nodes more than 4 rings (edges) from the inverted columns stay
    bad = np.unique(q[before <= 0])
    rings = np.abs(v[:, None, :2] - v[bad][None, :, :2]).sum(axis=2)
    far = rings.min(axis=1) > 4
    assert far.sum() > 40
    np.testing.assert_array_equal(done[:, far], columns[:, far])
    # Nothing inverted: nothing moves.
    straight = v[None] + levels[:, None, None] * (v - [0, 0, 3.0] - v)[None]
    assert _untangle(outer, straight, levels, snap)[1] == 0


def _slit_end(seed: int):
    """The end of a flattened section: a U of radius 3 mm (flanks 6 mm long) around the tip of a
    slit lumen 0.6 mm wide, 8 mm along z; the columns straight to their closest points, then a
    block of ends at the tip shuffled (streamlines crowding into the slit's tip lose their order)."""
    rng = np.random.default_rng(seed)
    flank = np.arange(-6.0, 0.0, 1.0)
    angles = np.radians(np.arange(-90.0, 91.0, 15.0))
    section = np.concatenate([np.column_stack([flank, np.full(len(flank), -3.0)]),
                              3.0 * np.column_stack([np.cos(angles), np.sin(angles)]),
                              np.column_stack([flank[::-1], np.full(len(flank), 3.0)])])
    k, m = len(section), 9
    v = np.array([[x, y, float(z)] for x, y in section for z in range(m)])
    idx = np.arange(k * m).reshape(k, m)
    q = np.column_stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()])
    half = 0.3

    def level_at(x):
        # the lumen: within ``half`` of the half-plane y = 0, x <= 0 (negative in the wall)
        foot = np.column_stack([np.minimum(x[:, 0], 0.0), np.zeros(len(x)), x[:, 2]])
        gap = x - foot
        d = np.linalg.norm(gap, axis=1)
        return half - d, -gap / np.maximum(d, 1e-12)[:, None]

    ends = v.copy()
    value, gradient = level_at(v)
    ends -= value[:, None] * gradient / np.einsum("nd,nd->n", gradient, gradient)[:, None]
    tip = idx[7:12, 3:6].ravel()                      # the U's middle: five angles, three rings along z
    order = rng.permutation(len(tip))
    ends[tip] = ends[tip][order]
    ends[tip, 2] = v[tip, 2]                          # shuffled across the tip only, each at its own z
    outer_normals = np.zeros_like(v)
    outer_normals[:, :2] = np.where(v[:, :1] >= 0, section.repeat(m, axis=0) / 3.0,
                                    np.column_stack([np.zeros(k * m), np.sign(v[:, 1])]))
    return v, idx, q, QuadSurface(v, q, outer_normals), ends, level_at


@pytest.mark.parametrize("seed", range(3))
def test_a_fan_into_the_tip_of_a_slit_is_re_placed_by_its_rings_affine_map(seed):
    from thickwall.wall.offset.geometric import _cell_jacobians, _project, _untangle
    v, idx, q, outer, ends, level_at = _slit_end(seed)
    levels = np.linspace(0, 1, 4)
    columns = v[None] + levels[:, None, None] * (ends - v)[None]
    before = _cell_jacobians(columns, q)
    assert (before <= 0).sum() > 0

    def snap(points):                    # along the inward direction of the section, as a streamline would
        inward = -np.column_stack([points[:, 0], points[:, 1], np.zeros(len(points))])
        inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-12)
        x = points.copy()
        for _ in range(20):
            value, gradient = level_at(x)
            x += np.clip(-value / np.maximum(np.einsum("nd,nd->n", gradient, inward), 0.3), -0.5, 0.5)[:, None] * inward
        return x

    def project(points):
        return _project(points, level_at, 0.5, 20)

    done, moved = _untangle(outer, columns, levels, snap, project)
    after = _cell_jacobians(done, q)
    # Tutte's embedding alone unfolds it too, but leaves a cell of 0.16 at the tip: the fan's
    # contraction is the ring's affine map, whose cells are all over 0.5.
    assert moved > 0 and after.min() > 0.5
    np.testing.assert_allclose(level_at(done[-1])[0], 0.0, atol=1e-6)      # on the level set
    np.testing.assert_array_equal(done[0], columns[0])                       # the outer side stays
    rim = np.concatenate([idx[0], idx[-1], idx[:, 0], idx[:, -1]])
    np.testing.assert_array_equal(done[:, rim], columns[:, rim])


def _box_band(phi: np.ndarray, h: float = 0.5) -> DistanceBand:
    """A band holding every node of a box grid, with the given ``phi`` (shape of the box)."""
    shape = np.array(phi.shape)
    n = phi.size
    grid = BandGrid(np.zeros(3), h, shape, np.arange(n, dtype=np.int64))
    return DistanceBand(grid, phi.ravel().astype(float), np.zeros((n, 3)), np.zeros(n, np.int64),
                        np.full((n, 3), 1 / 3), np.zeros(n, bool))


@pytest.mark.parametrize("seed", range(4))
def test_slope_limited_is_the_min_plus_transform_along_axis_paths(seed):
    rng = np.random.default_rng(seed)
    band = _box_band(np.ones((6, 5, 4)))
    values = rng.uniform(1.0, 5.0, band.grid.size)
    slope = rng.uniform(0.2, 1.5)
    limited = slope_limited(band, values, slope)
    ijk = band.grid.ijk(band.grid.index)
    # Every node is inside: the shortest axis path is the L1 distance.
    l1 = np.abs(ijk[:, None, :] - ijk[None, :, :]).sum(axis=2) * band.grid.h
    np.testing.assert_allclose(limited, (values[None, :] + slope * l1).min(axis=1), rtol=0, atol=1e-9)
    assert np.all(limited <= values + 1e-12)
    for axis in range(3):
        j = band.grid.neighbour(np.arange(band.grid.size), axis, 1)
        ok = j >= 0
        assert np.all(np.abs(limited[ok] - limited[j[ok]]) <= slope * band.grid.h + 1e-9)


def test_slope_limited_passes_nothing_across_the_outside():
    # Two slabs of organ with a layer of outside between them: a low value in one does not
    # lower the other, however close; a uniform field is returned as it is.
    phi = np.ones((7, 3, 3))
    phi[3] = -0.2
    band = _box_band(phi)
    values = np.full(band.grid.size, 4.0)
    np.testing.assert_array_equal(slope_limited(band, values, 0.5), values)
    low = band.grid.linear(np.array([[2, 1, 1]]))[0]
    values[low] = 1.0
    limited = slope_limited(band, values, 0.5)
    ijk = band.grid.ijk(band.grid.index)
    assert limited[low] == 1.0
    # the outside node next to it is lowered (it borders the organ), the slab beyond it is not
    assert limited[band.grid.linear(np.array([[3, 1, 1]]))[0]] == pytest.approx(1.25)
    np.testing.assert_array_equal(limited[ijk[:, 0] >= 4], 4.0)
    assert np.all(limited[ijk[:, 0] <= 2] < 4.0)
    with pytest.raises(GeometryError):
        slope_limited(band, values, 0.0)


def test_the_band_grid_is_anchored_at_whole_spacings_so_its_depth_does_not_move_it():
    rng = np.random.default_rng(3)
    points = rng.uniform(-20.0, 35.0, size=(50, 3))
    h = 0.37
    shallow, _ = BandGrid.covering(points, h, 2.0)
    deep, shape = BandGrid.covering(points, h, 3.3)
    for origin in (shallow, deep):
        np.testing.assert_allclose(origin / h, np.rint(origin / h), atol=1e-9)      # whole spacings from zero
    np.testing.assert_allclose((shallow - deep) / h, np.rint((shallow - deep) / h), atol=1e-9)
    assert np.all(deep <= points.min(axis=0) - 3.3) and np.all(deep + h * (shape - 1) >= points.max(axis=0) + 3.3)


def test_the_gap_kept_open_is_at_least_two_voxels():
    from thickwall.wall.offset.geometric import open_gap
    assert open_gap(0.6, 0.75) == pytest.approx(1.5)
    assert open_gap(2.0, 0.75) == pytest.approx(2.0)


def _folding_where_deeper_than(monkeypatch, patch, depth_limit):
    """Make ``_columns`` fold the columns of ``patch`` (inner ends pushed out through the outer
    surface) wherever their target depth is over ``depth_limit``."""
    from thickwall.wall.offset import geometric

    real = geometric._columns

    def folding(outer, field, levels, level_at, depth, h, options, **kwargs):
        columns, inner, stats = real(outer, field, levels, level_at, depth, h, options, **kwargs)
        fold = patch[depth[patch] > depth_limit]
        columns = columns.copy()
        columns[1:, fold] = columns[0, fold] + 0.5 * (columns[0, fold] - columns[-1, fold])
        return columns, outer.with_points(columns[-1], inner.normals), stats

    monkeypatch.setattr(geometric, "_columns", folding)


def test_the_wall_is_thinned_where_its_columns_fold_and_only_there(sphere, monkeypatch, caplog):
    stage = fit_stage(prepare(sphere), 1.0)
    outer = stage.outer
    patch = np.flatnonzero(outer.points[:, 0] > 0.985 * R)        # a cap of under 1 % of the nodes
    assert 0 < len(patch) < 0.01 * len(outer.points)
    _folding_where_deeper_than(monkeypatch, patch, 1.7)
    with caplog.at_level("WARNING"):
        result = offset_geometric(outer, stage.outer_reference, np.full(len(outer.points), 2.0), np.linspace(0, 1, 3))
    assert "thinned at" in caplog.text
    assert scaled_jacobians(*_column_cells(result.columns, outer.quads)).min() > 0.2
    assert result.report["thinned_to_mm"] == pytest.approx(1.6) and result.report["thinned_nodes"] >= len(patch)
    depth = closest_points(result.columns[-1], stage.outer_reference.points, stage.outer_reference.triangles)[0]
    np.testing.assert_allclose(depth[patch], 1.6, atol=2e-3)
    far = outer.points[:, 0] < 0.5 * R                            # beyond the slope limit's reach
    np.testing.assert_allclose(depth[far], 2.0, atol=2e-3)
    np.testing.assert_allclose(result.target, 2.0)                 # the thinned nodes keep (and miss) their target
    assert result.thinned[patch].all() and not result.thinned[far].any()
    assert result.report["thinned_nodes"] == int(result.thinned.sum())


def _mended_and_spoiled(monkeypatch, outer):
    """Two folded caps of ``outer`` (the sphere's): thinning mends the first (it folds only deeper
    than 1.7 mm) and spoils the second (thinned under 1.7 mm, a fold three times as wide).
    Returns the nodes of the first, of the second and of the second's wider fold."""
    from thickwall.wall.offset import geometric

    mended = np.flatnonzero(outer.points[:, 0] > 0.985 * R)
    spoiled = np.flatnonzero(outer.points[:, 0] < -0.985 * R)
    wide = np.flatnonzero(outer.points[:, 0] < -0.95 * R)
    assert 3 * len(spoiled) < len(wide) < 0.05 * len(outer.points)
    real = geometric._columns

    def folding(outer, field, levels, level_at, depth, h, options, **kwargs):
        columns, inner, stats = real(outer, field, levels, level_at, depth, h, options, **kwargs)
        fold = np.concatenate([mended[depth[mended] > 1.7], spoiled[depth[spoiled] > 1.7],
                               wide if (depth[spoiled] < 1.7).any() else []]).astype(int)
        columns = columns.copy()
        columns[1:, fold] = columns[0, fold] + 0.5 * (columns[0, fold] - columns[-1, fold])
        return columns, outer.with_points(columns[-1], inner.normals), stats

    monkeypatch.setattr(geometric, "_columns", folding)
    return mended, spoiled, wide


def test_a_thinning_round_keeps_the_sites_it_mends_and_not_those_it_spoils(sphere, monkeypatch, caplog):
    # The round as a whole is worse, so a round judged only by its totals would keep both
    # folds; judged by region, the first is thinned and mended, the second keeps its depth
    # (and its fold).
    stage = fit_stage(prepare(sphere), 1.0)
    outer = stage.outer
    mended, spoiled, wide = _mended_and_spoiled(monkeypatch, outer)
    with caplog.at_level("WARNING"):
        result = offset_geometric(outer, stage.outer_reference, np.full(len(outer.points), 2.0), np.linspace(0, 1, 3))
    assert "thinned at" in caplog.text
    depth = closest_points(result.columns[-1], stage.outer_reference.points, stage.outer_reference.triangles)[0]
    np.testing.assert_allclose(depth[mended], 1.6, atol=2e-3)
    assert result.thinned[mended].all() and not result.thinned[wide].any()
    worst = scaled_jacobians(*_column_cells(result.columns, outer.quads)).reshape(2, -1).min(axis=0)
    on_mended = np.isin(outer.quads, mended).any(axis=1)
    on_spoiled = np.isin(outer.quads, spoiled).any(axis=1)
    assert worst[on_mended].min() > 0.2 and worst[on_spoiled].min() < 0      # the second fold is left
    assert not (worst[np.isin(outer.quads, wide).any(axis=1) & ~on_spoiled] < 0).any()   # and not widened


def test_no_field_outlives_its_solve_while_the_thinning_rounds_solve_again(sphere, monkeypatch):
    # Each round solves the field again while it keeps the wall it may fall back to: only that
    # wall, not the fields it came from (at 1 mm quads of a real rectum three fields alive at
    # once were the memory peak).
    import gc
    import weakref

    from thickwall.wall.offset import geometric

    stage = fit_stage(prepare(sphere), 1.0)
    outer = stage.outer
    _mended_and_spoiled(monkeypatch, outer)
    real, fields, alive = geometric.harmonic_field, [], []

    def tracked(*args, **kwargs):
        gc.collect()
        alive.append(sum(ref() is not None for ref in fields))
        field = real(*args, **kwargs)
        fields.append(weakref.ref(field))
        return field

    monkeypatch.setattr(geometric, "harmonic_field", tracked)
    result = offset_geometric(outer, stage.outer_reference, np.full(len(outer.points), 2.0), np.linspace(0, 1, 3))
    assert len(alive) >= 3 and result.report["thinned_nodes"] > 0   # the first solve, a round's and its rescue
    assert alive == [0] * len(alive)
    assert result.report["wall_nodes"] > 0 and result.report["solver_iterations"] > 0


def test_the_regions_a_thinning_round_made_worse_are_its_pieces_with_more_invalid_quads():
    from thickwall.wall.offset.geometric import _worse_regions

    # A strip of 6 quads over nodes 0-13 (top row 0-6, bottom 7-13); two pieces of changed nodes.
    quads = np.array([[k, k + 1, k + 8, k + 7] for k in range(6)])
    changed = np.zeros(14, bool)
    changed[[0, 7]] = True                        # piece one: quad 0
    changed[[4, 5, 11, 12]] = True                # piece two: quads 3, 4, 5
    none = np.zeros(6, bool)

    def masks(invalid, failing):
        i, f = none.copy(), none.copy()
        i[invalid], f[failing] = True, True
        return (int(i.sum()), int((f | i).sum()), f | i, i)

    before = masks([], [0, 4])
    # piece one mended, piece two folded where it was poor: piece two is worse
    worse = _worse_regions(quads, changed, before, masks([4], [4]))
    assert worse.tolist() == [False] * 4 + [True, True] + [False] * 5 + [True, True, False]
    # fewer invalid quads outweighs more poor ones; more poor ones alone are no worse, nor the same counts
    assert not _worse_regions(quads, changed, masks([4], [0, 4]), masks([], [0, 3, 4, 5])).any()
    assert not _worse_regions(quads, changed, masks([], [0]), masks([], [0, 3, 4, 5])).any()
    assert not _worse_regions(quads, changed, before, before).any()
    assert not _worse_regions(quads, np.zeros(14, bool), before, masks([0], [0])).any()


def test_a_wall_that_would_need_more_than_its_budget_thinned_is_left_as_it_is(sphere, monkeypatch, caplog):
    stage = fit_stage(prepare(sphere), 2.0)
    outer = stage.outer
    patch = np.flatnonzero(outer.points[:, 0] > 0.6 * R)          # a fifth of the nodes
    _folding_where_deeper_than(monkeypatch, patch, 1.7)
    with caplog.at_level("WARNING"):
        result = offset_geometric(outer, stage.outer_reference, np.full(len(outer.points), 2.0), np.linspace(0, 1, 3),
                                  options=GeometricOptions(thin_budget=0.05))
    assert "not thinned" in caplog.text and result.report["thinned_nodes"] == 0
    assert scaled_jacobians(*_column_cells(result.columns, outer.quads)).min() < 0     # still folded
    with pytest.raises(GeometryError):
        GeometricOptions(thin_factor=1.0)
