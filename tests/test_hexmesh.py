"""thickwall.wall.hexmesh.build_hexmesh on an analytic spherical shell.

The outer skin is the all-quad mesh that :func:`thickwall.sample.sample_quads` gives for a
B-spline fitted to noise-free points of a sphere, with every node projected radially onto
the exact sphere of radius 20 mm; the inner skin is the same nodes on the sphere of
radius 17 mm. So every node of the wall lies exactly on a sphere of known radius and the
only volume error left is the polyhedral (chord) error of the quads.

Volumes are "exact" hexahedron volumes: each cell split into 6 tetrahedra about its 0-6
diagonal (exact for planar faces), cross-checked against the volume of the trilinear map
(2 x 2 x 2 Gauss points integrate its Jacobian determinant exactly).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import shared_fits
from thickwall.errors import GeometryError
from thickwall.wall.hexmesh import MAX_LAYERS, build_hexmesh
from thickwall.mesh import QuadSurface
from thickwall.surface.sample import sample_quads
from thickwall.wall.quality import hex_volumes as tet_volumes

R_OUT, R_IN = 20.0, 17.0
SHELL_VOLUME = 4.0 / 3.0 * math.pi * (R_OUT**3 - R_IN**3)

# Reference coordinates of the VTK_HEXAHEDRON corners (mesh.HEX_VTK_ORDER).
VTK_CORNERS = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                        [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)


# ----------------------------------------------------------------------------- helpers



def _shape_gradients(xi):
    """d N_i / d(xi, eta, zeta) of the 8 trilinear shape functions at ``xi``: (8, 3)."""
    x, y, z = xi
    c = VTK_CORNERS
    return np.stack([c[:, 0] * (1 + c[:, 1] * y) * (1 + c[:, 2] * z),
                     c[:, 1] * (1 + c[:, 0] * x) * (1 + c[:, 2] * z),
                     c[:, 2] * (1 + c[:, 0] * x) * (1 + c[:, 1] * y)], axis=1) / 8.0


def trilinear_jacobians(points, hexahedra, xi):
    """Jacobian matrices (m, 3, 3) of the trilinear map of VTK hexahedra at reference point ``xi``."""
    p = np.asarray(points)[np.asarray(hexahedra)]
    return np.einsum("mik,ij->mkj", p, _shape_gradients(xi))


def trilinear_volumes(points, hexahedra):
    """Volume of the trilinear map of each hexahedron (2x2x2 Gauss: exact for det J)."""
    g = 1.0 / math.sqrt(3.0)
    vol = 0.0
    for x in (-g, g):
        for y in (-g, g):
            for z in (-g, g):
                vol = vol + np.linalg.det(trilinear_jacobians(points, hexahedra, (x, y, z)))
    return vol


def corner_determinants(points, hexahedra):
    """det J of the trilinear map at the 8 corners: (m, 8); all > 0 iff VTK order and not inverted."""
    return np.stack([np.linalg.det(trilinear_jacobians(points, hexahedra, c)) for c in VTK_CORNERS], axis=1)


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def sphere_surface():
    """A closed B-spline fitted to 10,000 noise-free points of the sphere of radius 20 (fitted once: shared_fits)."""
    return shared_fits.exact_sphere_stage().fit.surface


def exact_shell(surface, spacing):
    """Outer and inner skins on the exact spheres of radii 20 and 17, on the grid of sample_quads."""
    sampled = sample_quads(surface, spacing)
    u = sampled.points / np.linalg.norm(sampled.points, axis=1, keepdims=True)
    outer = QuadSurface(R_OUT * u, sampled.quads, u, sampled.uv)
    inner = outer.with_points(R_IN * u, u)
    return outer, inner


@pytest.fixture(scope="module")
def shell(sphere_surface):
    return exact_shell(sphere_surface, 1.0)


@pytest.fixture(scope="module", params=[1, 3])
def wall(request, shell):
    outer, inner = shell
    return request.param, build_hexmesh(outer, inner, request.param)


# ----------------------------------------------------------------------------- tests

def test_shell_skins_are_exact(shell):
    outer, inner = shell
    np.testing.assert_allclose(np.linalg.norm(outer.points, axis=1), R_OUT, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(inner.points, axis=1), R_IN, rtol=0, atol=1e-12)
    # outward quads: the right-hand normal of every quad points away from the centre
    p = outer.points[outer.quads]
    face = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    assert np.all(np.einsum("mk,mk->m", face, p.mean(axis=1)) > 0)


def test_sizes_and_layer_ids(wall, shell):
    layers, mesh = wall
    outer, _ = shell
    n, m = len(outer.points), len(outer.quads)
    assert mesh.points.shape == ((layers + 1) * n, 3)
    assert mesh.hexahedra.shape == (layers * m, 8)
    assert mesh.n_layers == layers
    np.testing.assert_array_equal(np.unique(mesh.layer), np.arange(layers))
    np.testing.assert_array_equal(np.bincount(mesh.layer), np.full(layers, m))
    np.testing.assert_array_equal(mesh.surface_quads, outer.quads)
    # every node is used, none twice within a cell
    assert np.array_equal(np.unique(mesh.hexahedra), np.arange(len(mesh.points)))
    assert all(len(set(c)) == 8 for c in mesh.hexahedra[:: max(1, len(mesh.hexahedra) // 500)])


def test_outer_and_inner_nodes_match_the_skins(wall, shell):
    layers, mesh = wall
    outer, inner = shell
    assert len(mesh.outer_nodes) == len(mesh.inner_nodes) == len(outer.points)
    assert len(np.intersect1d(mesh.outer_nodes, mesh.inner_nodes)) == 0
    np.testing.assert_array_equal(mesh.points[mesh.outer_nodes], outer.points)
    np.testing.assert_allclose(mesh.points[mesh.inner_nodes], inner.points, rtol=0, atol=1e-12)
    # the boundary faces: outer faces face outwards, inner faces face the lumen
    for faces, sign in ((mesh.outer_faces(), 1.0), (mesh.inner_faces(), -1.0)):
        p = mesh.points[faces]
        normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
        assert np.all(sign * np.einsum("mk,mk->m", normal, p.mean(axis=1)) > 0)


def test_layers_are_linear_interpolation(wall):
    """Node level l lies on the sphere of radius 20 - 3 l / L (outer and inner are collinear with 0)."""
    layers, mesh = wall
    radius = np.linalg.norm(mesh.points, axis=1).reshape(layers + 1, -1)
    expected = R_OUT - (R_OUT - R_IN) * np.arange(layers + 1) / layers
    np.testing.assert_allclose(radius, np.broadcast_to(expected[:, None], radius.shape), rtol=0, atol=1e-10)
    # cells of layer l have their outer side (nodes 4-7) on level l and inner side (0-3) on level l+1
    r_cells = np.linalg.norm(mesh.points[mesh.hexahedra], axis=2)
    np.testing.assert_allclose(r_cells[:, 4:], expected[mesh.layer][:, None].repeat(4, 1), atol=1e-10)
    np.testing.assert_allclose(r_cells[:, :4], expected[mesh.layer + 1][:, None].repeat(4, 1), atol=1e-10)


def test_vtk_node_order_positive_jacobian_everywhere(wall):
    """det J of the trilinear map (VTK corner coordinates) is positive at every corner of every cell."""
    _, mesh = wall
    det = corner_determinants(mesh.points, mesh.hexahedra)
    assert det.min() > 0, f"{np.sum(det.min(axis=1) <= 0)} cells with a non-positive corner Jacobian"
    assert np.all(tet_volumes(mesh.points, mesh.hexahedra) > 0)


def test_exact_volume_helpers_agree_on_a_box():
    box = VTK_CORNERS * [1.5, 0.5, 2.0] + [3.0, -1.0, 7.0]
    hexes = np.arange(8)[None]
    assert tet_volumes(box, hexes)[0] == pytest.approx(3.0 * 1.0 * 4.0, rel=1e-14)
    assert trilinear_volumes(box, hexes)[0] == pytest.approx(12.0, rel=1e-14)
    # a non-affine cell: the two volumes differ only by the non-planarity of its faces
    rng = np.random.default_rng(3)
    cells = VTK_CORNERS + 0.05 * rng.standard_normal((8, 3))
    assert tet_volumes(cells, hexes)[0] == pytest.approx(trilinear_volumes(cells, hexes)[0], rel=1e-2)


def test_shell_volume_at_1mm(sphere_surface, shell):
    """Summed exact hex volume within 0.5 % of 4/3 pi (20^3 - 17^3) at 1 mm quads.

    Measured (tet split): -0.11 % at spacing 1.0 and -0.33 % at spacing 2.0: the skins are
    polyhedra inscribed in the spheres, so the volume is below the analytic one by the chord
    error, which falls as spacing^2 (checked below).
    """
    outer, inner = shell
    mesh = build_hexmesh(outer, inner, 3)
    tet = tet_volumes(mesh.points, mesh.hexahedra).sum()
    tri = trilinear_volumes(mesh.points, mesh.hexahedra).sum()
    assert tet == pytest.approx(tri, rel=1e-4)
    error = tet / SHELL_VOLUME - 1.0
    assert abs(error) <= 0.005, f"volume error {100 * error:.3f} %"
    assert error < 0  # inscribed polyhedra

    coarse = build_hexmesh(*exact_shell(sphere_surface, 2.0), 3)
    error_2 = tet_volumes(coarse.points, coarse.hexahedra).sum() / SHELL_VOLUME - 1.0
    assert error_2 < error < 0
    assert 2.5 < error_2 / error < 6.0, (error_2, error)  # second order in the spacing


def test_layer_volumes_add_up(shell):
    outer, inner = shell
    one = build_hexmesh(outer, inner, 1)
    five = build_hexmesh(outer, inner, 5)
    v1 = tet_volumes(one.points, one.hexahedra).sum()
    v5 = tet_volumes(five.points, five.hexahedra)
    assert v5.sum() == pytest.approx(v1, rel=2e-4)
    # layer volumes shrink inwards (r^2 dr)
    per_layer = np.bincount(five.layer, v5)
    assert np.all(np.diff(per_layer) < 0)


@pytest.mark.parametrize("layers", [0, -1, MAX_LAYERS + 1, 65, 2.5, "3", None])
def test_bad_layers_raise(shell, layers):
    outer, inner = shell
    with pytest.raises(GeometryError):
        build_hexmesh(outer, inner, layers)


def test_max_layers_accepted(shell):
    outer, inner = shell
    mesh = build_hexmesh(outer, inner, np.int64(MAX_LAYERS))
    assert mesh.n_layers == MAX_LAYERS


def test_mismatched_grids_raise(sphere_surface, shell):
    outer, inner = shell
    other, _ = exact_shell(sphere_surface, 2.0)
    with pytest.raises(GeometryError):
        build_hexmesh(outer, other, 2)
    flipped = QuadSurface(inner.points, inner.quads[:, ::-1], inner.normals, inner.uv)
    with pytest.raises(GeometryError):
        build_hexmesh(outer, flipped, 2)
