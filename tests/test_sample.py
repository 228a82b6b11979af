"""Tests of thickwall.sample: the all-quad outer surface (O-grid caps) and dense samples."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import shared_fits
from thickwall.surface import fit
from thickwall import phantoms
from thickwall.mesh import topology
from thickwall.surface.bspline import BSplineSurface
from thickwall.errors import GeometryError
from thickwall.mesh import TriangleSurface
from thickwall.surface.sample import DEFAULT_SPACING, MAX_SAMPLES, check_sample_count, dense_samples, quad_angles, \
    sample_quads

PHANTOM_NAMES = ["sphere", "bladder", "rectum"]
CYLINDER_RADIUS, CYLINDER_LENGTH = 10.0, 50.0


# ----------------------------------------------------------------------------- shared fits

@functools.lru_cache(maxsize=None)
def fitted_surface(name):
    """fit_surface of the 40K-point noisy cloud of a phantom (computed once per session, with test_fit's and
    test_offset's: shared_fits)."""
    return shared_fits.phantom_stage(name, 40_000, noise=0.3, outliers=0.01, outlier_distance=4.0, seed=1).fit.surface


@functools.lru_cache(maxsize=None)
def cylinder_surface(n_u=24, n_v=10):
    """A cylinder-topology spline (radius 10, length 50 along z) fitted at known (u, v)."""
    rng = np.random.default_rng(0)
    uu, vv = np.meshgrid(np.arange(120) / 120, np.linspace(0.0, 1.0, 80), indexing="ij")
    u = np.concatenate([uu.ravel(), rng.random(2000)])
    v = np.concatenate([vv.ravel(), rng.random(2000)])
    theta = 2 * np.pi * u  # S_u x S_v = (e_theta x e_z) > 0: outward
    points = np.stack([CYLINDER_RADIUS * np.cos(theta), CYLINDER_RADIUS * np.sin(theta), CYLINDER_LENGTH * v], 1)
    fitted = fit.fit_parameters(points, np.stack([u, v], 1), n_u, n_v, "cylinder")
    return BSplineSurface(fitted.control, "cylinder")


@functools.lru_cache(maxsize=None)
def quads_of(name, spacing=DEFAULT_SPACING):
    surface = cylinder_surface() if name == "cylinder" else fitted_surface(name)
    return surface, sample_quads(surface, spacing)


@pytest.fixture(scope="module", params=PHANTOM_NAMES)
def closed(request):
    return quads_of(request.param)


def directed_edges(quads):
    return np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]]])


def quad_normals(points, quads):
    """Unnormalised vector-area normal of each quad (diagonals cross product / 2)."""
    p = points[quads]
    return 0.5 * np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])


def boundary_loops_of_quads(quads):
    """Loops of the edges used by one quad only, each as an array of nodes (in order)."""
    edges = directed_edges(quads)
    keys, counts = np.unique(np.sort(edges, axis=1), axis=0, return_counts=True)
    single = {tuple(k) for k in keys[counts == 1]}
    succ = {}
    for a, b in edges:
        if (min(a, b), max(a, b)) in single:
            assert a not in succ, f"node {a} has two outgoing boundary edges"
            succ[int(a)] = int(b)
    loops, seen = [], set()
    for start in succ:
        if start in seen:
            continue
        loop, node = [], start
        while node not in seen:
            seen.add(node)
            loop.append(node)
            node = succ[node]
        assert node == start, "boundary edges do not close into loops"
        loops.append(np.array(loop))
    return loops


# ----------------------------------------------------------------------------- closed surfaces

def test_closed_and_consistently_oriented(closed):
    _, q = closed
    edges = directed_edges(q.quads)
    _, undirected = np.unique(np.sort(edges, axis=1), axis=0, return_counts=True)
    assert np.all(undirected == 2), f"edges used by {sorted(set(undirected.tolist()))} quads"
    _, directed = np.unique(edges, axis=0, return_counts=True)
    assert np.all(directed == 1), "a directed edge appears twice: inconsistent orientation"
    assert boundary_loops_of_quads(q.quads) == []
    assert topology.is_closed_manifold(q.triangles())
    # every node is used, and the mesh is one piece
    assert np.array_equal(np.unique(q.quads), np.arange(len(q.points)))
    assert len(np.unique(topology.connected_components(q.triangles(), len(q.points)))) == 1


def test_quads_are_not_degenerate(closed):
    _, q = closed
    assert np.all([len(set(row)) == 4 for row in q.quads.tolist()]), "a quad repeats a node"
    p = q.points[q.quads]
    tri_a = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    tri_b = 0.5 * np.linalg.norm(np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]), axis=1)
    area = np.linalg.norm(quad_normals(q.points, q.quads), axis=1)
    assert area.min() > 0 and tri_a.min() > 0 and tri_b.min() > 0
    assert area.min() > 0.05 * DEFAULT_SPACING**2, f"smallest quad area {area.min():.3g} mm^2"
    # no two nodes at the same place (a collapsed pole would do that)
    d = np.linalg.norm(q.points[q.quads] - np.roll(q.points[q.quads], 1, axis=1), axis=2)
    assert d.min() > 1e-3


def test_outward_orientation(closed):
    surface, q = closed
    volume = phantoms.enclosed_volume(TriangleSurface(q.points, q.triangles()))
    assert volume > 0
    assert volume == pytest.approx(fit.surface_volume(surface), rel=0.02)
    face = quad_normals(q.points, q.quads)
    face /= np.linalg.norm(face, axis=1)[:, None]
    agree = np.einsum("mk,mck->mc", face, q.normals[q.quads])
    assert agree.min() > 0.5, f"a quad normal is {np.degrees(np.arccos(agree.min())):.1f} deg from a node normal"
    # node normals are the spline's outward unit normals
    np.testing.assert_allclose(np.linalg.norm(q.normals, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(q.normals, surface.normals(q.uv[:, 0], q.uv[:, 1]), atol=1e-12)


def test_min_angle(closed):
    _, q = closed
    angles = quad_angles(q.points, q.quads)
    assert angles.shape == q.quads.shape
    assert angles.min() >= 30.0, f"smallest quad angle {angles.min():.2f} deg"
    assert angles.max() < 180.0
    # a planar quad's angles sum to 360; ours are nearly planar
    assert np.abs(angles.sum(axis=1) - 360.0).max() < 10.0


def test_nodes_lie_on_the_spline(closed):
    surface, q = closed
    assert q.uv is not None and q.uv.shape == (len(q.points), 2)
    # u may come out as exactly 1.0 (np.mod of a tiny negative angle); it is the same point as u = 0
    assert np.all((q.uv >= 0) & (q.uv <= 1))
    np.testing.assert_allclose(surface.evaluate(q.uv[:, 0], q.uv[:, 1]), q.points, rtol=0, atol=1e-10)
    # independent of the stored uv: the foot point of every node is the node itself
    _, foot = fit.project(surface, q.points, q.uv)
    assert np.linalg.norm(foot - q.points, axis=1).max() < 1e-8


def test_mean_edge_length(closed):
    _, q = closed
    e = q.edges()
    length = np.linalg.norm(q.points[e[:, 0]] - q.points[e[:, 1]], axis=1)
    assert abs(length.mean() / DEFAULT_SPACING - 1) <= 0.25, f"mean edge {length.mean():.3f} mm"
    assert length.max() < 2 * DEFAULT_SPACING


def test_spacing_controls_resolution():
    surface = fitted_surface("sphere")
    coarse, fine = sample_quads(surface, 4.0), sample_quads(surface, 1.0)
    assert len(fine.quads) > 8 * len(coarse.quads)
    for q, spacing in ((coarse, 4.0), (fine, 1.0)):
        e = q.edges()
        mean = np.linalg.norm(q.points[e[:, 0]] - q.points[e[:, 1]], axis=1).mean()
        assert abs(mean / spacing - 1) <= 0.25


def test_sampling_is_deterministic():
    surface = fitted_surface("bladder")
    a, b = sample_quads(surface, 2.0), sample_quads(surface, 2.0)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.quads, b.quads)


# ----------------------------------------------------------------------------- open (cylinder) surface

def test_cylinder_spline_is_a_cylinder():
    surface = cylinder_surface()
    rng = np.random.default_rng(1)
    p = surface.evaluate(rng.random(5000), rng.random(5000))
    assert np.abs(np.hypot(p[:, 0], p[:, 1]) - CYLINDER_RADIUS).max() < 0.01
    assert p[:, 2].min() > -0.01 and p[:, 2].max() < CYLINDER_LENGTH + 0.01


def test_cylinder_gives_open_mesh_with_two_rims():
    surface, q = quads_of("cylinder")
    edges = directed_edges(q.quads)
    _, undirected = np.unique(np.sort(edges, axis=1), axis=0, return_counts=True)
    assert set(undirected.tolist()) == {1, 2}
    _, directed = np.unique(edges, axis=0, return_counts=True)
    assert np.all(directed == 1)
    loops = boundary_loops_of_quads(q.quads)
    assert len(loops) == 2
    assert len(topology.boundary_loops(q.triangles())) == 2
    # the two loops are the rims v = 0 and v = 1, at z = 0 and z = 50
    rims = sorted(np.unique(q.uv[loop, 1]).tolist() for loop in loops)
    assert rims == [[0.0], [1.0]]
    for loop in loops:
        z = q.points[loop, 2]
        assert np.ptp(z) < 0.01 and (abs(z.mean()) < 0.01 or abs(z.mean() - CYLINDER_LENGTH) < 0.01)
        assert np.abs(np.hypot(q.points[loop, 0], q.points[loop, 1]) - CYLINDER_RADIUS).max() < 0.01
    # outward, well shaped, on the spline
    face = quad_normals(q.points, q.quads)
    centre = q.points[q.quads].mean(axis=1)
    assert np.all(np.einsum("mk,mk->m", face[:, :2], centre[:, :2]) > 0)
    assert quad_angles(q.points, q.quads).min() >= 30.0
    np.testing.assert_allclose(surface.evaluate(q.uv[:, 0], q.uv[:, 1]), q.points, atol=1e-10)
    e = q.edges()
    length = np.linalg.norm(q.points[e[:, 0]] - q.points[e[:, 1]], axis=1)
    assert abs(length.mean() / DEFAULT_SPACING - 1) <= 0.25


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("spacing", [0.0, -1.0, -0.0, float("nan"), float("inf"), -float("inf")])
def test_bad_spacing(spacing):
    with pytest.raises(GeometryError):
        sample_quads(cylinder_surface(), spacing)


def test_spacing_too_coarse():
    with pytest.raises(GeometryError):
        sample_quads(cylinder_surface(), 1000.0)


def test_spacing_too_fine_is_refused_before_allocating():
    """The cylinder is 63 x 50 mm: 0.01 mm would be 3e7 points, far beyond MAX_SAMPLES."""
    surface = cylinder_surface()
    assert MAX_SAMPLES < 63 * 50 / 0.01**2
    for sampler in (sample_quads, dense_samples):
        with pytest.raises(GeometryError, match=r"sampling every 0\.01 mm would take about .* points"):
            sampler(surface, 0.01)
    with pytest.raises(GeometryError, match="a 1 micrometre wall would take about .*; choose a thicker wall"):
        check_sample_count(surface, 0.0002, "a 1 micrometre wall", "choose a thicker wall")
    check_sample_count(surface, 0.5)                  # 126 x 100 points: fine
    assert len(dense_samples(surface, 0.1)[0]) <= MAX_SAMPLES


# ----------------------------------------------------------------------------- dense samples

@pytest.mark.parametrize("name", ["sphere", "rectum", "cylinder"])
def test_dense_samples_lie_on_the_surface(name):
    surface = cylinder_surface() if name == "cylinder" else fitted_surface(name)
    points, normals, uv = dense_samples(surface, 0.5)
    assert points.shape == normals.shape == (len(uv), 3) and uv.shape[1] == 2
    np.testing.assert_allclose(surface.evaluate(uv[:, 0], uv[:, 1]), points, rtol=0, atol=1e-10)
    np.testing.assert_allclose(surface.normals(uv[:, 0], uv[:, 1]), normals, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    # independent of uv: re-projecting the samples onto the spline does not move them
    _, foot = fit.project(surface, points, uv)
    assert np.linalg.norm(foot - points, axis=1).max() < 1e-8
    # samples cover the surface: every 2 mm quad node has a dense sample within ~ the spacing
    from scipy.spatial import cKDTree
    nodes = sample_quads(surface, 2.0).points
    assert cKDTree(points).query(nodes)[0].max() < 1.0


def narrowing_capsule_surface():
    """A closed spline, fitted at known parameters, of a straight tube 300 mm tip to tip whose
    radius falls from 25 mm (on 0..60 mm) to 10 mm (from 240 mm), hemispherical caps."""
    from thickwall.phantoms.tubes import tube_mesh

    def axes(s):
        r = np.interp(s, [0.0, 60.0, 240.0, 300.0], [25.0, 25.0, 10.0, 10.0])
        return r, r

    _, _, _, grid, line = tube_mesh(axes, 1.0, 96, tangent=lambda s: np.broadcast_to([0.0, 0.0, 1.0], np.shape(s) + (3,)),
                                    length=300.0, radii=(25.0, 10.0))
    meridian = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(grid, axis=0), axis=2).mean(axis=1))])
    to_tips = [np.linalg.norm(grid[k] - line[k], axis=1).mean() for k in (0, -1)]
    v = (meridian + to_tips[0]) / (meridian[-1] + sum(to_tips))
    uu, vv = np.meshgrid(np.arange(grid.shape[1]) / grid.shape[1], v)
    points = np.concatenate([grid.reshape(-1, 3), line[[0, -1]]])
    uv = np.concatenate([np.stack([uu.ravel(), vv.ravel()], 1), [[0.0, 0.0], [0.0, 1.0]]])
    return fit.fit_parameters(points, uv, 24, 60, "sphere")


def test_a_narrowing_tube_keeps_square_quads_at_its_narrow_end():
    """Columns are counted on the widest ring (25 mm); on the 10 mm end the quads are 0.4 as
    wide. The rows come closer there and the south cap stops where the end turns into tube:
    no corner under 40 degrees, no quad over 3 times longer than wide (before: the cap spread
    over the whole narrow part, corners of 17 degrees and quads 8.5 times longer than wide)."""
    outer = sample_quads(narrowing_capsule_surface(), 2.0)
    assert len(topology.quad_boundary_edges(outer.quads)) == 0
    p = outer.points[outer.quads]
    edges = np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2)
    assert quad_angles(outer.points, outer.quads).min() > 40.0
    assert (edges.max(axis=1) / edges.min(axis=1)).max() < 3.0
