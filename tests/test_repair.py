"""Small holes of input surfaces are closed; cut ends are closed only when asked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from thickwall import io, phantoms
from thickwall.errors import GeometryError
from thickwall.mesh import TriangleSurface
from thickwall.pipeline import prepare
from thickwall.mesh.topology import boundary_components, is_closed_manifold
from thickwall.mesh.repair import fill_small_holes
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


def test_prepare_closes_small_holes_and_keeps_one_cut_end_open():
    v, f = _sphere()
    assert prepare(TriangleSurface(v, np.delete(f, [3], axis=0))).topology == "sphere"
    # The B-spline path has no cup topology: refused there, with what to do instead.
    with pytest.raises(GeometryError, match=r"the surface has 1 open boundary \(\d+ vertices around \(-?0, -?0, 18\)\)"
                                            r".*--topology sphere closes the cuts with caps, --path remesh keeps them"):
        prepare(_cup(), path="bspline")
    cup = prepare(_cup())
    assert (cup.topology, cup.path) == ("open", "remesh")
    assert len(boundary_components(cup.surface.triangles, len(cup.surface.points))) == 1
    capped = prepare(_cup(), "sphere")
    assert (capped.topology, capped.path) == ("sphere", "bspline")
    capped = prepare(_cup(), "sphere", path="remesh")
    assert (capped.topology, capped.path) == ("sphere", "remesh")
    assert not boundary_components(capped.surface.triangles, len(capped.surface.points))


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
    with pytest.raises(GeometryError, match="1 open boundary"):
        prepare(surface, path="bspline")
    assert prepare(surface).topology == "open"
