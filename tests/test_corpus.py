"""Tests of thickwall.phantoms.corpus: the hard shapes are what their descriptions say."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from thickwall.errors import InputError
from thickwall.mesh import TriangleSurface
from thickwall.mesh.topology import boundary_loops, is_closed_manifold
from thickwall.phantoms import Phantom, corpus, enclosed_volume


@functools.lru_cache(maxsize=None)
def built(name):
    return corpus.CORPUS[name]()


def arclength(line):
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])


@pytest.mark.parametrize("name", list(corpus.CORPUS))
def test_closed_outward_and_volume(name):
    """Watertight, outward, and the mesh encloses the quadrature volume (chord error < 0.2 %)."""
    phantom = built(name)
    assert isinstance(phantom, Phantom) and phantom.name == name and phantom.description
    assert is_closed_manifold(phantom.truth.triangles)
    mesh_volume = enclosed_volume(phantom.truth)
    assert mesh_volume > 0
    assert abs(mesh_volume / phantom.volume - 1) < 2e-3, (mesh_volume, phantom.volume)


@pytest.mark.parametrize("name, low, high", [
    ("s_rectum", 1.9, 2.2),          # edges 8^2 / 15 = 4.27; 2.0 inside the bends where it flattens
    ("tapered_tube", 4.9, 5.1),      # the 5 mm cap
    ("winding_tube", 11.9, 12.1),    # the tube's own radius
    ("haustral_tube", 1.4, 2.1),     # folds w^2 / (2 A) = 2 mm, tighter inside the bend
    ("collapsed_rectum", 0.2, 0.25),  # 2^2 / 18
])
def test_smallest_curvature_radius(name, low, high):
    assert low <= built(name).min_curvature_radius <= high


def test_s_rectum_is_flat_in_the_bending_plane():
    """On the flat middle (s = 70 mm) the section is 16 mm in the bending plane, 30 mm across."""
    p = built("s_rectum")
    line, points = p.centreline, p.truth.points
    owner = cKDTree(line).query(points)[1]
    ring = points[np.abs(arclength(line)[owner] - 70.0) < 0.3]
    t = line[np.argmin(np.abs(arclength(line) - 70.0)) + 1] - line[np.argmin(np.abs(arclength(line) - 70.0))]
    in_plane = np.cross([0.0, 1.0, 0.0], t / np.linalg.norm(t))
    assert 15.9 < np.ptp(ring @ in_plane) < 16.1
    assert 29.9 < np.ptp(ring[:, 1]) < 30.05


def test_s_rectum_bends_both_ways():
    """The tangent turns +90 then -90 degrees in the x-z plane (an S, back to +z)."""
    line = built("s_rectum").centreline
    t = np.diff(line, axis=0)
    angle = np.degrees(np.arctan2(t[:, 0], t[:, 2]))
    assert np.allclose(line[:, 1], 0.0)
    assert 89.0 < angle.max() < 91.0 and abs(angle[-1]) < 1.0 and abs(angle[0]) < 1.0


def test_tapered_tube_radius_grows_from_5_to_40():
    p = built("tapered_tube")
    line, points = p.centreline, p.truth.points
    s = arclength(line)
    owner = cKDTree(line).query(points)[1]
    radius = np.linalg.norm(points - line[owner], axis=1)
    assert abs(radius[(s[owner] > 6) & (s[owner] < 8)].mean() - 5.0) < 0.1
    assert abs(radius[(s[owner] > 118) & (s[owner] < 120)].mean() - 40.0) < 0.2


def test_winding_tube_is_long_and_turns_more_than_a_circle():
    line = built("winding_tube").centreline
    assert arclength(line)[-1] > 300.0
    t = np.diff(line, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    turning = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", t[1:], t[:-1]), -1, 1)).sum())
    assert turning > 360.0, turning
    # the turns stay apart: no self-intersection of the tube (tube radius 12, rise per turn 78 mm)
    far = np.abs(arclength(line)[:, None] - arclength(line)[None, :]) > 80.0
    gap = np.linalg.norm(line[:, None, ::1] - line[None, :, ::1], axis=-1)[far]
    assert gap.min() > 24.0


def test_whole_colon_is_a_metre_long_narrowing_and_never_meets_itself():
    """Caecum to rectum over a metre, radius 25 mm at the caecum, about 27 mm on the ascending
    colon and 12 mm at the rectum; the sweep does not cross itself (the hepatic flexure bends on
    a radius just above the tube's) and distant parts of the colon stay apart."""
    from thickwall.mesh.intersect import self_intersections

    p = built("whole_colon")
    line, points = p.centreline, p.truth.points
    s = arclength(line)
    assert 1000.0 < s[-1] < 1200.0
    owner = cKDTree(line).query(points)[1]
    radius = np.linalg.norm(points - line[owner], axis=1)
    for at, expected in ((30.0, 25.0), (s[-1] - 20.0, 12.0)):
        assert abs(np.median(radius[np.abs(s[owner] - at) < 2.0]) - expected) < 0.5, at
    # between two haustra (25 mm apart, 2 mm deep) at 10 % of the length
    haustrum = radius[np.abs(s[owner] - 0.1 * s[-1]) < 12.5]
    assert abs(haustrum.max() - 27.0) < 0.5 and 24.5 < haustrum.min() < 25.5
    assert len(self_intersections(points, p.truth.triangles)) == 0
    far = np.abs(s[:, None] - s[None, :]) > 150.0
    assert np.linalg.norm(line[:, None] - line[None, :], axis=-1)[far].min() > 2 * 27.0


def test_collapsed_rectum_lumen_nearly_closed():
    """Across the bending plane the organ is 4 mm thick on its collapsed part (60..80 mm)."""
    p = built("collapsed_rectum")
    points = p.truth.points
    s = arclength(p.centreline)
    owner = cKDTree(p.centreline).query(points)[1]
    collapsed = (s[owner] > 62) & (s[owner] < 78)
    assert np.ptp(points[collapsed, 1]) < 4.05


@pytest.mark.parametrize("name", list(corpus.CORPUS))
@pytest.mark.parametrize("ends", [1, 2])
def test_cut_variants_have_boundary_loops(name, ends):
    surface = corpus.cut(name, ends)
    assert isinstance(surface, TriangleSurface)
    loops = boundary_loops(surface.triangles)
    assert len(loops) == ends
    n_theta = corpus.SHAPES[name].n_theta
    assert all(len(loop) == n_theta for loop in loops)


def test_cut_variants_are_outward():
    """Each triangle's normal points away from the centreline (the tube is star-shaped per ring)."""
    surface = corpus.cut("s_rectum", 2)
    line = built("s_rectum").centreline
    tri = surface.points[surface.triangles]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre = tri.mean(axis=1)
    away = centre - line[cKDTree(line).query(centre)[1]]
    assert np.mean(np.einsum("ij,ij->i", normal, away) > 0) > 0.999


def test_cup_is_open_once():
    cup = corpus.cup()
    assert len(boundary_loops(cup.triangles)) == 1


def test_cut_rejects_bad_requests():
    with pytest.raises(InputError):
        corpus.cut("no_such_shape")
    with pytest.raises(InputError):
        corpus.cut("s_rectum", 3)


@pytest.mark.parametrize("name", list(corpus.CORPUS))
def test_label_volume_holds_the_shape(name):
    """The voxelised shape has the shape's volume (within 1 %, voxels of 0.8 mm; 1.5 mm, as
    TotalSegmentator's, for the whole colon), and a voxel is labelled exactly when its centre
    is inside (probed against the true surface)."""
    phantom = built(name)
    voxel = 1.5 if name == "whole_colon" else 0.8
    volume, affine = corpus.label_volume(phantom.truth, voxel)
    assert volume.sum() * voxel ** 3 == pytest.approx(phantom.volume, rel=0.01)
    centres = np.argwhere(np.ones(volume.shape, bool))[::997] * voxel + affine[:3, 3]
    points, triangles = phantom.truth.points, phantom.truth.triangles
    tree = cKDTree(points[triangles].mean(axis=1))
    distance, nearest = tree.query(centres)
    a, b, c = (points[triangles[nearest, k]] for k in range(3))
    side = np.einsum("ij,ij->i", centres - a, np.cross(b - a, c - a))
    clear = distance > 1.0          # far enough from the surface for the nearest triangle to tell the side
    inside = volume.ravel()[::997][clear] == 1
    assert np.array_equal(inside, side[clear] < 0)
