"""Repairs of input surfaces: small holes and holes touching a rim closed (cut ends only when asked),
crossing triangles dropped, nested and separate pieces named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from thickwall import io, phantoms
from thickwall.errors import GeometryError
from thickwall.mesh import TriangleSurface
from thickwall.pipeline import prepare
from thickwall.mesh.topology import boundary_components, is_closed_manifold
from thickwall.mesh.intersect import self_intersections
from thickwall.mesh.nesting import find_nesting, winding_numbers
from thickwall.mesh.repair import fill_small_holes, fill_touching_holes, remove_crossings, repair_surface
from thickwall.mesh.validate import surface_defects

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _sphere(level=4):
    v, f = phantoms._icosphere(level)
    return 20.0 * v, f


def _closed_and_oriented(surface):
    assert is_closed_manifold(surface.triangles)
    assert surface_defects(surface.triangles, len(surface.points)).ok


def _cup(cut=18.0):
    """An ellipsoid (semi-axes 20, 20, 28 mm) with its top cut off: one open boundary."""
    v, f = _sphere(4)
    v = v * [1.0, 1.0, 1.4]
    keep = v[f].mean(axis=1)[:, 2] < cut
    used = np.unique(f[keep])
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    return TriangleSurface(v[used], remap[f[keep]])


@pytest.mark.parametrize("count", [1, 2])
def test_missing_triangles_are_filled(count):
    """One triangle missing, or two that share an edge: one hole of 3 or 4 edges."""
    v, f = _sphere()
    missing = [7] + [int(k) for k in np.flatnonzero(np.isin(f, f[7]).sum(axis=1) == 2)[: count - 1]]
    holed = TriangleSurface(v, np.delete(f, missing, axis=0))
    filled, holes = fill_small_holes(holed)
    assert holes == 1 and len(filled.points) == len(v) + 1
    assert len(filled.triangles) == len(f) - count + count + 2
    _closed_and_oriented(filled)
    assert phantoms.enclosed_volume(filled) == pytest.approx(phantoms.enclosed_volume(TriangleSurface(v, f)),
                                                            rel=1e-3)


def test_a_cut_end_is_not_a_hole():
    cup = _cup()
    same, holes = fill_small_holes(cup)
    assert holes == 0 and same is cup
    closed, holes = fill_small_holes(cup, max_edges=None, max_share=None)
    assert holes == 1
    _closed_and_oriented(closed)


def test_a_closed_surface_is_left_alone():
    v, f = _sphere()
    surface = TriangleSurface(v, f)
    assert fill_small_holes(surface) == (surface, 0)


def test_prepare_closes_small_holes_and_refuses_one_cut_end():
    v, f = _sphere()
    assert prepare(TriangleSurface(v, np.delete(f, [3], axis=0))).topology == "sphere"
    with pytest.raises(GeometryError, match=r"the surface has 1 open boundary \(\d+ vertices around \(-?0, -?0, 18\)\)"
                                            r".*--topology sphere closes the cuts with caps"):
        prepare(_cup())
    assert prepare(_cup(), "sphere").topology == "sphere"


def test_real_colon_segment_has_one_cut_end():
    """Its second boundary loop is a hole of 4 edges touching the cut rim at one vertex."""
    path = DATA / "colon_segment_open.vtk"
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    surface = io.read(path)
    assert [len(b) for b in boundary_components(surface.triangles, len(surface.points))] == [297, 3]
    filled, holes = fill_small_holes(surface)
    assert holes == 1
    assert [len(b) for b in boundary_components(filled.triangles, len(filled.points))] == [298]
    repaired = repair_surface(io.read(path, scale="0.8,0.8,1"))
    assert [len(b) for b in boundary_components(repaired.triangles, len(repaired.points))] == [298]
    assert surface_defects(repaired.triangles, len(repaired.points)).ok
    with pytest.raises(GeometryError, match="1 open boundary"):
        prepare(surface)


# ----------------------------------------------------------------------------- holes beside a cut end

def _tube(n_u=48, n_v=12, hole=False):
    """An open cylinder (radius 10, 30 long); with ``hole``, a hole of 9 edges touching the bottom rim at a vertex."""
    u, v = np.meshgrid(np.arange(n_u) / n_u * 2 * np.pi, np.linspace(0, 30, n_v), indexing="ij")
    points = np.stack([10 * np.cos(u), 10 * np.sin(u), v], -1).reshape(-1, 3)
    ids = np.arange(n_u * n_v).reshape(n_u, n_v)
    a, b = ids, np.roll(ids, -1, axis=0)
    first = np.stack([a[:, :-1], b[:, :-1], b[:, 1:]], -1)          # (n_u, n_v - 1, 3): has the quad's lower edge
    second = np.stack([a[:, :-1], b[:, 1:], a[:, 1:]], -1)          # touches the row below at a[i, j] only
    keep = np.ones((2, n_u, n_v - 1), dtype=bool)
    if hole:
        keep[:, 3:6, 1] = False                                       # 3 quads above the first row
        keep[1, 3, 0] = False                                        # and one triangle down to the rim
    tris = np.concatenate([first[keep[0]], second[keep[1]]])
    return TriangleSurface(points, tris)


def test_a_hole_touching_the_rim_is_closed(caplog):
    surface = _tube(hole=True)
    assert len(boundary_components(surface.triangles, len(surface.points))) == 3
    assert len(boundary_components(fill_small_holes(surface)[0].triangles, len(surface.points) + 1)) == 3
    with caplog.at_level("WARNING"):
        filled, holes = fill_touching_holes(surface)
    assert holes == 1 and "closed 1 hole touching a larger opening at a vertex, around (" in caplog.text
    assert [len(b) for b in boundary_components(filled.triangles, len(filled.points))] == [48, 48]
    assert surface_defects(filled.triangles, len(filled.points)).ok
    prepared = prepare(surface)
    assert prepared.topology == "cylinder" and [len(r) for r in prepared.rims] == [48, 48]
    # two cut rims touching at a vertex both stay open
    tube = _tube()
    top, bottom = 11, 0                                              # ids[0, -1] and ids[0, 0]
    glued = TriangleSurface(tube.points, np.where(tube.triangles == top, bottom, tube.triangles))
    assert fill_touching_holes(glued)[1] == 0
    caplog.clear()
    with caplog.at_level("WARNING"):
        kept = repair_surface(glued)
    assert "open boundaries touch at 1 vertex, around (10, 0, 0); they are kept as separate cut ends" in caplog.text
    assert len(boundary_components(kept.triangles, len(kept.points))) == 2


# ----------------------------------------------------------------------------- crossings

def test_crossing_triangles_are_dropped_and_the_holes_closed():
    v, f = _sphere(4)
    v[np.argmax(v[:, 2])] = [0.3, 0.5, -25.0]                         # a spike through the south pole
    repaired, places = remove_crossings(TriangleSurface(v, f))
    assert places == 1
    _closed_and_oriented(repaired)
    assert len(self_intersections(repaired.points, repaired.triangles)) == 0
    assert np.linalg.norm(repaired.points, axis=1).max() < 20.01
    assert abs(len(repaired.triangles) - len(f)) <= 12                # a few dropped, their holes fanned
    # on a cut surface the rim stays open
    cup = _cup()
    w = cup.points.copy()
    side = np.argmax(w[:, 0])
    w[side] = [-30.0, 0.3, w[side, 2]]                                # a spike across, through the far wall
    crossing = self_intersections(w, cup.triangles)
    assert len(crossing) > 0
    repaired, _ = remove_crossings(TriangleSurface(w, cup.triangles), crossing)
    assert len(boundary_components(repaired.triangles, len(repaired.points))) == 1


# ----------------------------------------------------------------------------- pieces and nesting

def _pieces(*surfaces):
    points = np.concatenate([s[0] for s in surfaces])
    offsets = np.cumsum([0] + [len(s[0]) for s in surfaces[:-1]])
    return TriangleSurface(points, np.concatenate([s[1] + o for s, o in zip(surfaces, offsets)]))


def test_winding_numbers():
    v, f = _sphere(3)
    w = winding_numbers([[0, 0, 0], [5, 5, 5], [30, 0, 0], [0, 0, -25]], v, f)
    assert np.allclose(w, [1, 1, 0, 0], atol=1e-6)


def test_nested_surfaces_are_named_and_refused_or_the_outer_kept(caplog):
    v, f = _sphere(3)
    nested = _pieces((v, f), (0.6 * v[:, ::-1] + [2.0, 0, 0], f))     # the lumen, wound the other way
    with pytest.raises(GeometryError, match=r"the file holds an outer surface \(642 vertices\) and an inner \(lumen\) "
                                            r"surface inside it \(642 vertices, 100 % of them inside\).*--largest"):
        repair_surface(nested)
    with caplog.at_level("WARNING"):
        kept = repair_surface(nested, largest=True)
    assert "kept the outer one" in caplog.text
    assert np.allclose(np.linalg.norm(kept.points, axis=1), 20.0)
    # two cups cut at one level, the lumen cup inside: the atlas case
    cup = _cup()
    lumen = TriangleSurface(cup.points * [0.75, 0.75, 0.9], cup.triangles[:, ::-1])
    both = _pieces((cup.points, cup.triangles), (lumen.points, lumen.triangles))
    with pytest.raises(GeometryError, match=r"the file holds an outer cup \(\d+ vertices\) and an inner \(lumen\) cup "
                                            r"inside it \(\d+ vertices\) whose rims pair up"):
        repair_surface(both)
    assert len(repair_surface(both, largest=True).points) == len(cup.points)
    longer = _cup(cut=24.0)                                   # a lumen cup reaching 3 mm past the outer rim
    longer = TriangleSurface(longer.points * [0.75, 0.75, 0.9], longer.triangles[:, ::-1])
    found = find_nesting([longer, cup])
    assert found is not None and found.cups and found.outer is cup and 0.5 < found.inside_share < 0.95
    # side by side: separate pieces, not nested
    apart = _pieces((v, f), (0.5 * v + [50.0, 0, 0], f))
    with pytest.raises(GeometryError, match=r"the surface has 2 separate pieces \(642 vertices around \(0, 0, 0\), "
                                            r"642 vertices around \(50, 0, 0\)\); pass --largest"):
        repair_surface(apart)
    # debris is dropped with a warning
    caplog.clear()
    w, g = phantoms._icosphere(0)
    with caplog.at_level("WARNING"):
        alone = repair_surface(_pieces((v, f), (w + [40.0, 0, 0], g)))
    assert len(alone.points) == 642 and "dropped 1 small separate piece" in caplog.text
