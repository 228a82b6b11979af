"""Tests of thickwall.validate: non-manifold and tangled surfaces are named, clean ones pass, a few crossings are found."""

from pathlib import Path

import numpy as np
import pytest

from thickwall import io, phantoms
from thickwall.errors import GeometryError
from thickwall.mesh import TriangleSurface
from thickwall.mesh.validate import check_surface, crossing_places, surface_defects

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def tetrahedron(a, b, c, d):
    """The four outward faces of a tetrahedron with corners a, b, c and d above abc."""
    return [[a, c, b], [a, b, d], [b, c, d], [c, a, d]]


def sphere(level=3, radius=20.0, centre=(0.0, 0.0, 0.0)):
    v, f = phantoms._icosphere(level)
    return v * radius + np.asarray(centre), f


def mobius(n=24):
    """A Moebius strip: one row of n quads, its two ends glued with a half twist."""
    s = np.arange(n) / n * 2 * np.pi
    points = np.concatenate([np.stack([(10 + w * np.cos(s / 2)) * np.cos(s), (10 + w * np.cos(s / 2)) * np.sin(s),
                                       w * np.sin(s / 2)], axis=1) for w in (-2.0, 2.0)])
    lower, upper = np.arange(n), np.arange(n) + n
    nxt_lower, nxt_upper = np.roll(lower, -1), np.roll(upper, -1)
    nxt_lower[-1], nxt_upper[-1] = upper[0], lower[0]           # the half twist
    tris = np.concatenate([np.stack([lower, nxt_lower, nxt_upper], 1), np.stack([lower, nxt_upper, upper], 1)])
    return points, tris


def test_clean_surfaces_have_no_defects():
    v, f = sphere()
    d = surface_defects(f, len(v))
    assert d.ok and d.describe() == ""
    check_surface(TriangleSurface(v, f))
    tet = np.array(tetrahedron(0, 1, 2, 3))
    assert surface_defects(tet).ok


def test_two_tetrahedra_sharing_an_edge():
    tris = np.array(tetrahedron(0, 1, 2, 3) + tetrahedron(1, 0, 4, 5))
    d = surface_defects(tris)
    assert d.non_manifold_edges.tolist() == [[0, 1]]
    assert len(d.misoriented_edges) == 0 and len(d.pinched_vertices) == 0
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [0, -10, 0], [0, 0, -10.0]])
    with pytest.raises(GeometryError, match=r"not a manifold: 1 edge shared by more than two triangles"):
        check_surface(TriangleSurface(v, tris))


def test_duplicated_triangle_is_non_manifold():
    v, f = sphere(2)
    d = surface_defects(np.concatenate([f, f[:1]]), len(v))
    assert len(d.non_manifold_edges) == 3


def test_flipped_triangle_and_moebius_strip_are_misoriented():
    v, f = sphere(2)
    f = f.copy()
    f[7] = f[7, ::-1]
    d = surface_defects(f, len(v))
    assert len(d.misoriented_edges) == 3 and len(d.non_manifold_edges) == 0
    assert {tuple(e) for e in d.misoriented_edges} == {tuple(sorted(e)) for e in f[7, [[0, 1], [1, 2], [2, 0]]]}
    with pytest.raises(GeometryError, match="3 edges between triangles of opposite orientation"):
        check_surface(TriangleSurface(v, f))
    # no orientation of a Moebius strip's triangles is consistent: flip any of them, a conflict stays
    points, tris = mobius()
    rng = np.random.default_rng(0)
    for _ in range(5):
        flip = rng.random(len(tris)) < 0.5
        flipped = np.where(flip[:, None], tris[:, ::-1], tris)
        assert len(surface_defects(flipped, len(points)).misoriented_edges) >= 1


def test_pinched_vertex_inside_but_not_on_a_boundary():
    # two closed tetrahedra touching at vertex 0: two fans of triangles there
    tris = np.array(tetrahedron(0, 1, 2, 3) + tetrahedron(0, 5, 4, 6))
    d = surface_defects(tris)
    assert d.pinched_vertices.tolist() == [0] and len(d.non_manifold_edges) == len(d.misoriented_edges) == 0
    assert d.describe() == "1 pinched vertex where separate sheets meet"
    # two open fans meeting at a boundary vertex (the rims of a tube touching) are allowed
    fans = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 5], [0, 5, 6]])
    assert surface_defects(fans).ok


def test_a_few_crossings_are_returned_a_tangle_is_refused():
    v, f = sphere(3)
    top = int(np.argmax(v[:, 2]))
    v[top] = [0.2, 0.4, -26.0]                         # pushed through the south pole: still one piece
    pairs = check_surface(TriangleSurface(v, f))       # 9 of 1280 triangles cross: under 1 %
    assert len(pairs) > 0 and len(np.unique(pairs)) < 0.01 * len(f)
    assert np.all(np.isin(np.unique(pairs), np.flatnonzero((f == top).any(axis=1)))
                  | (v[f[np.unique(pairs)]].mean(axis=1)[:, 2] < -15))     # the spike and the pole it pierces
    places = crossing_places(v, f, pairs)
    assert len(places) == 1 and places[0][2] < 0
    a, b = sphere(3), sphere(3, 18.0, (15.0, 2.0, 1.0))   # two overlapping closed spheres in one mesh
    merged = TriangleSurface(np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1] + len(a[0])]))
    assert surface_defects(merged.triangles).ok
    with pytest.raises(GeometryError, match=r"intersects itself too much to be one organ: \d+ pairs of triangles "
                                            r"cross \(\d.* % of its triangles, over 1 %\) in 1 place, around \("):
        check_surface(merged)
    crumpled = sphere(3)[0] + np.random.default_rng(0).normal(scale=1.5, size=a[0].shape)
    with pytest.raises(GeometryError, match="intersects itself too much"):
        check_surface(TriangleSurface(crumpled, a[1]))
    assert len(check_surface(TriangleSurface(*sphere(3)))) == 0


@pytest.mark.parametrize("name", sorted(phantoms.PHANTOMS))
def test_phantom_truths_pass(name):
    check_surface(phantoms.PHANTOMS[name]().truth)


@pytest.mark.parametrize("name", ["colon_segment_open.vtk", "bladder_ct_mask.nii.gz"])
def test_real_surfaces_pass(name):
    path = DATA / name
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    check_surface(io.read(path))
