"""The pipeline on shapes the phantoms do not cover: a gut segment winding through 240 degrees."""

from pathlib import Path

import numpy as np
import pytest
import scipy.ndimage as ndi
from scipy.spatial import cKDTree

from thickwall import io, phantoms
from thickwall.errors import GeometryError
from thickwall.mesh.intersect import self_intersections
from thickwall.io.volumes import label_surface
from thickwall.mesh import Cloud, LabelSurface, TriangleSurface
from thickwall.pipeline import Prepared, build_wall, fit_stage, prepare
from thickwall.surface.sample import quad_angles

BEND, TUBE, SPAN, RISE = 40.0, 10.0, np.radians(240), 8.0
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _frame(s):
    centre = np.stack([BEND * np.cos(s), BEND * np.sin(s), RISE * s], axis=-1)
    tangent = np.stack([-BEND * np.sin(s), BEND * np.cos(s), RISE * np.ones_like(s)], axis=-1)
    tangent /= np.linalg.norm(tangent, axis=-1, keepdims=True)
    normal = np.stack([np.cos(s), np.sin(s), 0 * s], axis=-1)
    return centre, normal, np.cross(tangent, normal)


def _tube_points(s, theta):
    centre, normal, binormal = _frame(s)
    return centre + TUBE * (np.cos(theta)[:, None] * normal + np.sin(theta)[:, None] * binormal)


@pytest.fixture(scope="module")
def winding():
    rng = np.random.default_rng(0)
    n = 40_000
    points = _tube_points(rng.random(n) * SPAN, rng.random(n) * 2 * np.pi) + rng.normal(size=(n, 3)) * 0.3
    theta = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    rims = tuple(_tube_points(np.full(200, s), theta) for s in (0.0, SPAN))
    return fit_stage(Prepared(points, "cylinder", rims), 2.0)


def _distance_to_tube(points):
    grid = np.linspace(0, SPAN, 8000)
    centre = _frame(grid)[0]
    _, i = cKDTree(centre).query(points)
    return np.abs(np.linalg.norm(points - centre[i], axis=1) - TUBE)


@pytest.mark.slow
def test_winding_segment_is_fitted(winding):
    """A sigmoid-like segment turning through 240 degrees (and rising): the geodesic parameterisation follows it."""
    d = _distance_to_tube(winding.outer.points)
    assert np.sqrt(np.mean(d**2)) <= 0.15 and d.max() <= 1.0, (np.sqrt(np.mean(d**2)), d.max())
    assert quad_angles(winding.outer.points, winding.outer.quads).min() >= 30


@pytest.mark.slow
def test_winding_segment_wall_is_valid(winding):
    wall = build_wall(winding, 2.0, 2, "mss")
    r = wall.report
    assert r["inverted_cells"] == r["degenerate_cells"] == r["overlapping_cells"] == 0
    assert r["scaled_jacobian"]["min"] >= 0.3
    assert r["thickness"]["share_within_5pct"] >= 0.9


def _open_cylinder(touching: bool):
    n_u, n_v = 24, 12
    u, v = np.meshgrid(np.arange(n_u) / n_u * 2 * np.pi, np.linspace(0, 30, n_v), indexing="ij")
    points = np.stack([10 * np.cos(u), 10 * np.sin(u), v], -1).reshape(-1, 3)
    ids = np.arange(n_u * n_v).reshape(n_u, n_v)
    a, b = ids, np.roll(ids, -1, axis=0)
    tris = np.concatenate([np.stack([a[:, :-1], b[:, :-1], b[:, 1:]], -1).reshape(-1, 3),
                           np.stack([a[:, :-1], b[:, 1:], a[:, 1:]], -1).reshape(-1, 3)])
    if touching:  # glue one vertex of the top rim onto one of the bottom rim
        top = ids[0, -1]
        tris = np.where(tris == top, ids[0, 0], tris)
        points[top] = points[ids[0, 0]]
    return TriangleSurface(points, tris)


@pytest.mark.parametrize("touching", [False, True])
def test_open_surface_gives_two_rims(touching):
    prepared = prepare(_open_cylinder(touching))
    assert prepared.topology == "cylinder"
    assert len(prepared.rims) == 2 and all(len(r) >= 20 for r in prepared.rims)


def test_clouds_that_are_no_organ_are_refused():
    rng = np.random.default_rng(1)
    with pytest.raises(GeometryError, match="coplanar"):
        prepare(Cloud(np.c_[rng.random((2000, 2)) * 50, np.zeros(2000)]))
    with pytest.raises(GeometryError, match="500"):
        prepare(Cloud(rng.random((100, 3))))
    v, f = phantoms._icosphere(2)
    for huge in (Cloud(rng.random((2000, 3)) * 1e300), TriangleSurface(v * 1e300, f)):   # garbage read as floats
        with pytest.raises(GeometryError, match="no organ is that large"):
            prepare(huge)


@pytest.mark.slow
def test_pinched_rectum_keeps_its_lumen_open():
    """A sphincter-like pinch narrower than two walls: a valid closed wall, thickness capped, cavity open."""
    from thickwall import phantoms

    ph = phantoms.pinched_rectum()
    stage = fit_stage(Prepared(phantoms.sample_cloud(ph, 40_000, 0.3, 0.01, 4.0, seed=1).points, "sphere"), 2.0)
    wall = build_wall(stage, 5.5, 3, "mss")
    r = wall.report
    assert r["inverted_cells"] == r["degenerate_cells"] == r["overlapping_cells"] == 0
    assert r["intersections"]["global_self_intersections"] == 0
    assert r["capped"]["capped_share"] > 0 and r["capped"]["largest_shortfall_mm"] > 0
    assert 14.5 <= r["capped"]["inscribed_radius_mm"] <= 15.2      # the round parts, radius 15 mm
    assert wall.mesh.cell_data["capped"].any() and not wall.mesh.cell_data["capped"].all()
    assert not wall.mesh.cell_data["thinned"].any()                 # the mass-spring wall is never thinned
    # Where it was not capped the wall keeps its thickness.
    free = ~(wall.node_thickness < 5.5)
    assert np.mean(np.abs(wall.measured_thickness[free] / 5.5 - 1) <= 0.1) >= 0.95
    # The hexahedra's free faces are two closed surfaces, the outer one and the cavity's,
    # and the cavity encloses a volume.
    _check_two_closed_boundaries(wall.mesh)


@pytest.mark.slow
def test_sheared_quads_are_guarded_too():
    """The rectum stretched twice along z: its quads shear (corners under 19 degrees, where no
    column reaches the guard's scaled Jacobian of 0.32). Left unguarded, 5 inner quads
    folded and 7 cells inverted; held to half their starting values, none does."""
    from thickwall import phantoms

    cloud = phantoms.sample_cloud(phantoms.rectum(), 40_000, noise=0.3, outliers=0.01, seed=2).points * [1, 1, 2.0]
    wall = build_wall(fit_stage(prepare(Cloud(cloud))), 5.5, 3, "mss")
    r = wall.report
    assert r["offset"]["inverted_quads"] == 0
    assert r["inverted_cells"] == r["degenerate_cells"] == r["overlapping_cells"] == 0 and r["valid"]


def _check_two_closed_boundaries(mesh):
    from thickwall.phantoms import enclosed_volume
    from thickwall.mesh.topology import connected_components, is_closed_manifold
    from thickwall.mesh.validate import surface_defects

    # the 6 faces of a VTK hexahedron, each seen from outside the cell
    local = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
    faces = mesh.hexahedra[:, local].reshape(-1, 4)
    keys, counts = np.unique(np.sort(faces, axis=1), axis=0, return_counts=True)
    assert counts.max() == 2                                       # no face shared by three cells
    free = {tuple(k) for k in keys[counts == 1]}
    outer, inner = mesh.outer_faces(), mesh.inner_faces()
    assert free == {tuple(sorted(f)) for f in np.concatenate([outer, inner])}
    n = len(mesh.points)
    both = np.concatenate([outer, inner])
    triangles = np.concatenate([both[:, [0, 1, 2]], both[:, [0, 2, 3]]])
    assert len(np.unique(connected_components(triangles, n)[np.unique(both)])) == 2
    for quads, sign in ((outer, 1.0), (inner, -1.0)):
        tri = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        defects = surface_defects(tri, n)
        assert defects.ok, defects.describe()
        assert is_closed_manifold(tri)
        # the outer surface faces out (positive volume), the cavity's faces into the cavity
        assert sign * enclosed_volume(TriangleSurface(mesh.points, tri)) > 0


def _pushed_through_sphere():
    """The sphere phantom's icosphere (radius 20) with one vertex pushed through the far side."""
    v, f = phantoms._icosphere(4)
    v = 20.0 * v
    v[np.argmax(v[:, 2])] = [0.3, 0.5, -25.0]
    return v, f


def test_a_few_crossings_are_repaired_a_tangle_is_refused(caplog):
    v, f = _pushed_through_sphere()
    with caplog.at_level("WARNING"):
        prepared = prepare(TriangleSurface(v, f))
    assert prepared.topology == "sphere"
    assert "the surface crosses itself in 1 place (7 triangles), around (" in caplog.text
    assert np.linalg.norm(prepared.points, axis=1).max() < 20.01                # the spike is gone
    # two overlapping spheres in one mesh: the crossing is named, not the two pieces
    w, g = phantoms._icosphere(4)
    both = TriangleSurface(np.concatenate([20 * w, 15 * w + [25.0, 0, 0]]), np.concatenate([g, g + len(w)]))
    with pytest.raises(GeometryError, match="intersects itself too much"):
        prepare(both)
    glued = np.concatenate([g, g[:40]])                            # triangles given twice
    with pytest.raises(GeometryError, match="not a manifold: .* shared by more than two triangles"):
        prepare(TriangleSurface(20 * w, glued))


def test_label_surfaces_are_taken_as_they_are():
    """Marching cubes and smoothing of a thin mask can cross two sheets: no reason to refuse the organ."""
    v, f = _pushed_through_sphere()
    assert prepare(LabelSurface(v, f)).topology == "sphere"
    field = ndi.gaussian_filter(np.random.default_rng(1).standard_normal((28, 28, 28)), 1.5)
    mask = np.pad(field[2:-2, 2:-2, 2:-2] > 0.05, 2).astype(np.int32)
    surface = label_surface(mask, np.diag([2.0, 2.0, 2.0, 1.0]))
    assert isinstance(surface, LabelSurface)
    assert len(self_intersections(surface.points, surface.triangles)) > 0   # the smoothing folded it
    assert prepare(surface).topology == "sphere"


@pytest.mark.parametrize("name, asked", [("colon_segment_open.vtk", "sphere"),   # its one cut end capped
                                         ("bladder_ct_mask.nii.gz", None)])
def test_real_data_is_prepared(name, asked):
    path = DATA / name
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    assert prepare(io.read(path), asked).topology == "sphere"


def test_nested_clouds_are_named(caplog):
    """An outer and a lumen surface given as points: named as such, or --largest keeps the outer."""
    rng = np.random.default_rng(0)
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    nested = np.r_[20 * d[:2500], 12 * d[2500:] + [2.0, 0, 0]]
    with pytest.raises(GeometryError, match=r"the points hold an outer surface \(2500 points\) and an inner \(lumen\) "
                                            r"surface inside it \(1500 points, 100 % of them inside its hull\)"):
        prepare(Cloud(nested))
    with caplog.at_level("WARNING"):
        kept = prepare(Cloud(nested), largest=True).points
    assert len(kept) == 2500 and np.allclose(np.linalg.norm(kept, axis=1), 20) and "kept the outer one" in caplog.text
    apart = np.r_[20 * d[:2500], 12 * d[2500:] + [60.0, 0, 0]]
    with pytest.raises(GeometryError, match="the input has 2 separate pieces"):
        prepare(Cloud(apart))
