"""The remesh path on hard triangle-surface shapes: open walls, valid cells, right thickness.

Each shape is a triangle surface made here, with known geometry, built end to end by the
pipeline (``prepare -> fit_stage -> build_wall``, default path: remesh):

* a tube cut at both ends whose radius goes from 5 to 40 mm,
* a helical tube 320 mm long that winds through two full turns, cut at both ends,
* a cup (an ellipsoid cut at one end),
* a coarse cup of about 500 vertices and 5 mm edges (a body atlas's resolution),
* a tube cut at both ends with a wide hole in its side (three rims).

The flared tube's input has 64 vertices round every ring (edges of 0.5 to 4 mm); with
160 (0.2 mm edges along its narrow rim) the quads next to that rim get worse and the
minimum scaled Jacobian falls to about 0.14.

Each must give 0 inverted / degenerate / overlapping cells, a minimum scaled Jacobian of
at least 0.2, one END per cut rim, an outer surface within 0.3 mm RMS and 1.5 mm (99th
percentile) of the input, and at least 90 % of the wall within 10 % of its thickness.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from thickwall import phantoms
from thickwall.errors import GeometryError
from thickwall.mesh import Cloud, TriangleSurface
from thickwall.mesh.geometry import closest_points
from thickwall.mesh.topology import boundary_components, boundary_edges, quad_boundary_edges
from thickwall.pipeline import build_wall, fit_stage, prepare
from thickwall.surface.quadsmooth import corner_sines
from thickwall.surface.quadsplit import pair_triangles, split_faces
from thickwall.surface.remesh import remesh_quads


def sweep(centre: np.ndarray, radius: np.ndarray, n_theta: int) -> TriangleSurface:
    """An open tube: circles of ``radius`` (k,) around the centreline ``centre`` (k, 3), outward triangles."""
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.cross(tangent[0], [0.0, 0.0, 1.0] if abs(tangent[0, 2]) < 0.9 else [1.0, 0.0, 0.0])
    frames = []
    for t in tangent:                                    # parallel transport of the section's frame
        normal = normal - (normal @ t) * t
        normal /= np.linalg.norm(normal)
        frames.append((normal, np.cross(t, normal)))
    a = 2 * np.pi * np.arange(n_theta) / n_theta
    rings = [c + r * (np.cos(a)[:, None] * n + np.sin(a)[:, None] * b) for c, r, (n, b) in zip(centre, radius, frames)]
    points = np.concatenate(rings)
    i, j = np.meshgrid(np.arange(n_theta), np.arange(len(centre) - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    k = lambda ii, jj: jj * n_theta + ii % n_theta
    triangles = np.concatenate([np.stack([k(i, j), k(i + 1, j), k(i + 1, j + 1)], 1),
                                np.stack([k(i, j), k(i + 1, j + 1), k(i, j + 1)], 1)])
    return TriangleSurface(points, triangles)


def flared_tube() -> TriangleSurface:
    z = np.linspace(0.0, 100.0, 101)
    return sweep(np.stack([np.zeros_like(z), np.zeros_like(z), z], 1), 5.0 + 0.35 * z, 64)


def winding_tube() -> TriangleSurface:
    """Two turns of a helix (radius 25 mm, pitch 30 mm): 320 mm of centreline, 720 degrees."""
    s = np.linspace(0.0, 4 * np.pi, 321)
    return sweep(np.stack([25 * np.cos(s), 25 * np.sin(s), 30 * s / (2 * np.pi)], 1), np.full(len(s), 8.0), 48)


def cup(level: int, radius: float) -> TriangleSurface:
    """An ellipsoid (radius, radius, 1.4 radius) with its top cut off."""
    v, f = phantoms._icosphere(level)
    v = radius * v * [1.0, 1.0, 1.4]
    f = f[v[f].mean(axis=1)[:, 2] < 0.9 * radius]
    used, f = np.unique(f, return_inverse=True)
    return TriangleSurface(v[used], f.reshape(-1, 3))


@functools.lru_cache(maxsize=None)
def cup_stage(level: int, radius: float):
    """``fit_stage(prepare(cup(level, radius)), 2.0)``: remeshed once for the tests of the same cup."""
    return fit_stage(prepare(cup(level, radius)), 2.0)


def build(surface: TriangleSurface, thickness: float, layers: int = 2, stage=None):
    """``fit_stage(prepare(surface), 2.0)`` (or ``stage``, the one of that surface) and its wall."""
    stage = fit_stage(prepare(surface), 2.0) if stage is None else stage
    assert stage.path == "remesh" and stage.fit is None
    return stage, build_wall(stage, thickness, layers)


def check(surface, stage, wall, ends: int):
    report = wall.report
    assert (report["inverted_cells"], report["degenerate_cells"], report["overlapping_cells"]) == (0, 0, 0)
    assert report["scaled_jacobian"]["min"] >= 0.2
    labels = wall.mesh.point_data["end"]
    assert set(np.unique(labels)) == set(range(ends + 1))
    error = stage.report["data_to_surface_inliers"]
    assert error["rms"] <= 0.3 and error["p99"] <= 1.5, error
    assert report["thickness_vs_target"]["share_within_10pct"] >= 0.9, report["thickness_vs_target"]
    # Every outer node lies on the input surface.
    assert closest_points(stage.outer.points, surface.points, surface.triangles)[0].max() < 1e-6


@pytest.mark.slow
def test_tube_from_5_to_40_mm_radius():
    surface = flared_tube()
    stage, wall = build(surface, 2.0)
    check(surface, stage, wall, ends=2)
    # End 1 is the wide rim (more nodes); its nodes stay at z = 100.
    outer_end1 = wall.mesh.points[:len(stage.outer.points)][wall.mesh.point_data["end"][:len(stage.outer.points)] == 1]
    assert np.allclose(outer_end1[:, 2], 100.0, atol=1e-6)
    # The wall ends flat: the rim nodes through the wall stay near the cut planes z = 0
    # and z = 100 (the flared side's normal leans 19 degrees out of them).
    rim = wall.mesh.point_data["end"] > 0
    off_plane = np.abs(np.abs(wall.mesh.points[rim, 2] - 50.0) - 50.0)
    assert np.percentile(off_plane, 90) < 0.15 * 2.0 and off_plane.max() < 0.5 * 2.0


@pytest.mark.slow
def test_long_winding_tube():
    surface = winding_tube()
    stage, wall = build(surface, 2.0)
    check(surface, stage, wall, ends=2)


def test_cup_is_built_open():
    surface = cup(4, 20.0)
    stage, wall = build(surface, 3.0, stage=cup_stage(4, 20.0))
    check(surface, stage, wall, ends=1)
    assert stage.prepared.topology == "open"


def test_coarse_cup():
    surface = cup(3, 30.0)
    edges = np.linalg.norm(surface.points[surface.triangles] - surface.points[np.roll(surface.triangles, 1, 1)], axis=2)
    assert 400 <= len(np.unique(surface.triangles)) <= 600 and 4.0 <= np.median(edges) <= 6.0
    stage, wall = build(surface, 3.0, stage=cup_stage(3, 30.0))
    check(surface, stage, wall, ends=1)


def test_pairing_and_split_keep_orientation_and_area():
    v, f = phantoms._icosphere(2)
    paired, single = pair_triangles(v, f)
    assert 2 * len(paired) + len(single) == len(f) and len(paired) > 0.3 * len(f)
    points, quads = split_faces(v, [single, paired])
    assert len(quads) == 3 * len(single) + 4 * len(paired)
    tri = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    area = lambda p, t: 0.5 * np.linalg.norm(np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]), axis=1).sum()
    volume = lambda p, t: np.einsum("mk,mk->m", p[t[:, 0]], np.cross(p[t[:, 1]], p[t[:, 2]])).sum() / 6
    assert np.isclose(volume(points, tri), volume(v, f), rtol=1e-2)   # same orientation (the pairs fold a little)
    assert abs(area(points, tri) / area(v, f) - 1) < 1e-2
    assert len(quad_boundary_edges(quads)) == 0
    # All triangles of a triangle split in three: exactly the same surface.
    points, quads = split_faces(v, [f])
    tri = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    assert np.isclose(area(points, tri), area(v, f)) and np.isclose(volume(points, tri), volume(v, f))


def test_remeshed_quads_are_good_and_open_where_the_input_is():
    surface = cup(4, 20.0)
    remeshed = remesh_quads(surface, 2.0)
    outer = remeshed.outer
    sines = corner_sines(outer.points, outer.quads, outer.normals)
    assert sines.min() > 0.3                                    # every corner between 17 and 163 degrees
    rim = np.unique(quad_boundary_edges(outer.quads))
    assert len(boundary_components(remeshed.reference.triangles, len(outer.points))) == 1
    # Rim nodes lie on the input rim (a zigzag), but where a ragged rim quad was cut off,
    # within a quad of it.
    edges = boundary_edges(surface.triangles)
    segments = surface.points[edges[:, 0]], surface.points[edges[:, 1]]
    t = np.clip(np.einsum("nsk,sk->ns", outer.points[rim, None] - segments[0], segments[1] - segments[0])
                / np.sum((segments[1] - segments[0]) ** 2, axis=1), 0, 1)
    foot = segments[0] + t[..., None] * (segments[1] - segments[0])
    distance = np.linalg.norm(foot - outer.points[rim, None], axis=2).min(axis=1)
    assert np.percentile(distance, 90) < 1e-6 and distance.max() < 2.0
    # Outward: normals point away from the axis on the side.
    side = np.abs(outer.points[:, 2]) < 10
    assert np.all(np.einsum("nk,nk->n", outer.normals[side, :2], outer.points[side, :2]) > 0)


def test_stage_projects_onto_the_outer_surface_on_both_paths():
    surface = cup(4, 20.0)
    stage = cup_stage(4, 20.0)          # fit_stage(prepare(surface), 2.0)
    rng = np.random.default_rng(1)
    points = stage.outer.points[rng.choice(len(stage.outer.points), 50)] + rng.normal(0, 0.3, (50, 3))
    foot, normals = stage.project(points)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    # The foot point is the closest point of the outer quads, and the offset is along the normal there.
    assert np.allclose(closest_points(points, stage.outer_reference.points, stage.outer_reference.triangles)[1], foot)
    samples, sample_normals = stage.dense_samples(0.5)
    assert len(samples) > 4 * len(stage.outer.points)
    assert closest_points(samples, stage.outer_reference.points, stage.outer_reference.triangles)[0].max() < 0.2
    with pytest.raises(GeometryError, match="no B-spline|has none"):
        build_wall(stage, 3.0, 2, "bspline")
    with pytest.raises(GeometryError, match="remesh path needs a triangle surface"):
        prepare(Cloud(surface.points), route="remesh")


def test_three_cut_ends_all_stay_open(caplog):
    """A tube cut at both ends with a wide hole in its side: three rims, three ENDs."""
    z = np.linspace(0.0, 60.0, 61)
    tube = sweep(np.stack([np.zeros_like(z), np.zeros_like(z), z], 1), np.full(len(z), 10.0), 64)
    centres = tube.points[tube.triangles].mean(axis=1)
    side = np.linalg.norm(centres - [10.0, 0.0, 30.0], axis=1) < 5.0
    used, triangles = np.unique(tube.triangles[~side], return_inverse=True)
    surface = TriangleSurface(tube.points[used], triangles.reshape(-1, 3))
    assert len(boundary_components(surface.triangles, len(surface.points))) == 3
    with caplog.at_level("INFO", logger="thickwall.pipeline"):
        stage, wall = build(surface, 2.0)
    assert "3 open boundaries" in caplog.text
    assert stage.prepared.topology == "open"
    check(surface, stage, wall, ends=3)


def test_twenty_node_cells_on_a_remeshed_cup():
    """--order 2 on the remesh path: outer mid-edge nodes on the outer quads, cells not inverted."""
    stage = cup_stage(3, 30.0)          # fit_stage(prepare(cup(3, 30.0)), 2.0)
    wall = build_wall(stage, 3.0, 2, order=2)
    mesh = wall.mesh
    assert mesh.order == 2 and wall.report["quadratic"]["inverted_cells"] == 0
    outer_cells = mesh.layer == 0
    mids = np.unique(mesh.hexahedra[outer_cells][:, 12:16])      # mid-edge nodes of the outer faces (edges 4-5 .. 7-4)
    reference = stage.outer_reference
    distance = closest_points(mesh.points[mids], reference.points, reference.triangles)[0]
    # On the surface itself (a chord's middle would sag below it), not merely near it.
    assert np.percentile(distance, 99) < 1e-6 and distance.max() < 0.05, (np.percentile(distance, 99), distance.max())


def test_a_spacing_far_too_fine_is_refused_before_remeshing():
    surface = cup(3, 30.0)
    big = TriangleSurface(surface.points * 1e3, surface.triangles)     # 60 m across
    with pytest.raises(GeometryError, match="would take about"):
        fit_stage(prepare(big), 2.0)


def test_optimisation_untangles_quads_folded_over_a_node():
    """A node pushed past its neighbour folds two quads; their own normals fold with them, so
    the corners are judged about the surface's normal and the fold is undone."""
    from thickwall.mesh.geometry import closest_point_finder
    from thickwall.surface.remesh import _optimise

    n = 9
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    plane = np.stack([i.ravel(), j.ravel(), np.zeros(n * n)], axis=1) * 1.0
    cells = (i[:-1, :-1] * n + j[:-1, :-1]).ravel()
    quads = np.stack([cells, cells + n, cells + n + 1, cells + 1], axis=1)     # counter-clockwise about +z
    source = TriangleSurface(plane, np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))
    points = plane.copy()
    middle = 4 * n + 4
    points[middle, 0] += 1.4                                    # past its neighbour at x = 5
    up = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    assert corner_sines(points, quads, up).min() < 0            # folded
    finder = closest_point_finder(source.points, source.triangles, weights=True)
    fixed = _optimise(points, quads, source, finder)
    assert corner_sines(fixed, quads, up).min() > 0.3
    assert np.abs(fixed[:, 2]).max() < 1e-9                     # still on the plane


def test_isotropic_remesh_ignores_other_pymeshlab_calls_in_the_process():
    """pymeshlab takes a filter's last values as the defaults of its next call: the remesh
    passes all of them, so a user's own call with other values changes nothing."""
    import pymeshlab

    from thickwall.surface.remesh import isotropic_remesh

    surface = cup(3, 20.0)
    before = isotropic_remesh(surface, 6.0)
    other = pymeshlab.MeshSet()
    other.add_mesh(pymeshlab.Mesh(surface.points, surface.triangles.astype(np.int32)))
    other.meshing_isotropic_explicit_remeshing(iterations=1, adaptive=True, checksurfdist=False, reprojectflag=False,
                                               smoothflag=False, swapflag=False)
    after = isotropic_remesh(surface, 6.0)
    assert np.array_equal(before.triangles, after.triangles) and np.allclose(before.points, after.points)


@pytest.mark.parametrize("corner, cut", [(169.5, True), (165.0, False)])
def test_a_rim_quad_whose_corner_alone_holds_its_cell_under_0_2_is_cut_off(corner, cut):
    """A hexahedron's scaled Jacobian at a corner is at most the sine of its outer face's angle
    there: a rim quad with a corner of 169.5 degrees (sine 0.18) is cut off, one of 165 (0.26) kept."""
    from thickwall.surface.remesh import _rim_quads_to_keep
    # A 4 x 2 grid of 1 mm quads at z = 0; its corner node (0, 0) moved towards the diagonal of its
    # quad so that the quad's corner there is ``corner`` degrees (the rim runs almost straight on).
    i, j = np.meshgrid(np.arange(5.0), np.arange(3.0), indexing="ij")
    points = np.column_stack([i.ravel(), j.ravel(), np.zeros(15)])
    idx = np.arange(15).reshape(5, 3)
    quads = np.column_stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()])
    half = np.radians(corner) / 2           # the corner at (s, s), its edges to (1, 0) and (0, 1)
    s = 0.5 - np.sqrt(0.5) / np.tan(half) / np.sqrt(2)
    points[idx[0, 0]] = [s, s, 0.0]
    u, v = points[idx[1, 0]] - points[idx[0, 0]], points[idx[0, 1]] - points[idx[0, 0]]
    assert np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v))) == pytest.approx(corner)
    kept = _rim_quads_to_keep(points, quads)
    assert kept[0] == (not cut) and kept[1:].all()


def test_triangle_quality_is_one_for_equilateral_and_zero_for_flat_triangles():
    from thickwall.mesh.geometry import triangle_quality

    points = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [2, 0, 0], [0, 0, 0]], float)
    got = triangle_quality(points, np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]]))
    assert np.allclose(got, [1.0, 0.0, 0.0])


@pytest.mark.parametrize("median, edge, passes", [(0.5, 4.0, [1.0, 2.0, 4.0]), (0.7, 4.0, [1.4, 2.8, 4.0]),
                                                   (2.5, 4.0, [4.0]), (6.0, 4.0, [4.0])])
def test_a_remesh_in_passes_at_most_doubles_its_edge_each_pass(median, edge, passes):
    """From the input's median edge, each pass's edge at most twice the last's, the last the one asked."""
    from thickwall.surface.remesh import REMESH_GROWTH, remesh_edges

    # Right isosceles triangles of legs ``median``: two of three edges at the median.
    points = np.array([[0, 0, 0], [median, 0, 0], [0, median, 0], [median, median, 0]], float)
    got = remesh_edges(TriangleSurface(points, np.array([[0, 1, 2], [1, 3, 2], [0, 1, 3]])), edge)
    assert np.allclose(got, passes)
    assert all(b <= REMESH_GROWTH * a + 1e-12 for a, b in zip([median] + got[:-1], got))


def test_a_finely_triangulated_tube_is_remeshed_again_in_passes_without_slivers():
    """The corpus's haustral tube cut at both ends (edges of 0.35-1 mm) remeshed to 4 mm: one pass
    leaves 1569 of 3638 triangles of quality under 0.5; the remesh is done again in passes that at most
    double the edge, which leave none, and the cut ends stay two on the surface."""
    from thickwall.phantoms import corpus
    from thickwall.mesh.geometry import triangle_quality
    from thickwall.surface.remesh import SLIVER_QUALITY, _isotropic, isotropic_remesh

    surface = corpus.cut("haustral_tube", 2)
    once = _isotropic(surface, [4.0], 8)
    assert np.mean(triangle_quality(once.points, once.triangles) < SLIVER_QUALITY) > 0.3   # the premise
    remeshed = isotropic_remesh(surface, 4.0)
    quality = triangle_quality(remeshed.points, remeshed.triangles)
    assert np.mean(quality < SLIVER_QUALITY) < 0.01 and np.median(quality) > 0.8
    assert len(boundary_components(remeshed.triangles, len(remeshed.points))) == 2
    assert closest_points(remeshed.points, surface.points, surface.triangles)[0].max() < 1.0


def test_a_remesh_without_slivers_is_kept_from_its_one_pass():
    """A cup the one pass meshes well (a few slivers at its rim) is not remeshed again in passes."""
    from thickwall.mesh.geometry import triangle_quality
    from thickwall.surface.remesh import SLIVER_QUALITY, SLIVER_SHARE, _isotropic, isotropic_remesh, remesh_edges

    surface = cup(5, 20.0)
    assert len(remesh_edges(surface, 6.0)) > 1                                   # passes there would be
    once = _isotropic(surface, [6.0], 8)
    assert np.mean(triangle_quality(once.points, once.triangles) < SLIVER_QUALITY) <= SLIVER_SHARE
    again = isotropic_remesh(surface, 6.0)
    assert np.array_equal(once.triangles, again.triangles) and np.allclose(once.points, again.points)
