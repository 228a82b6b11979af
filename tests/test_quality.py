"""thickwall.wall.quality: scaled Jacobians, the thickness table and the intersection checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import shared_fits
from thickwall.surface import fit
from thickwall.wall.hexmesh import build_hexmesh
from thickwall.mesh import QuadSurface, TriangleSurface
from hypothesis import given, settings, strategies as st

from thickwall.wall.quality import (DEGENERATE, intersections, scaled_jacobians, scaled_jacobians_reference,
                                    thickness_table, trial_jacobians, wall_quality)
from thickwall.surface.sample import sample_quads

# Unit cube in VTK_HEXAHEDRON order (mesh.HEX_VTK_ORDER).
CUBE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                 [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
ONE = np.arange(8)[None]
REFERENCE = 2.0 * CUBE - 1.0


def corner_scaled_jacobians(points, hexahedra):
    """Independent reference: det J / (|J_1| |J_2| |J_3|) of the trilinear map at each of the 8 corners."""
    p = np.asarray(points)[np.asarray(hexahedra)]
    c = REFERENCE
    out = np.empty((len(p), 8))
    for k, (x, y, z) in enumerate(c):
        grad = np.stack([c[:, 0] * (1 + c[:, 1] * y) * (1 + c[:, 2] * z),
                         c[:, 1] * (1 + c[:, 0] * x) * (1 + c[:, 2] * z),
                         c[:, 2] * (1 + c[:, 0] * x) * (1 + c[:, 1] * y)], axis=1) / 8.0
        jac = np.einsum("mik,ij->mkj", p, grad)
        out[:, k] = np.linalg.det(jac) / np.prod(np.linalg.norm(jac, axis=1), axis=1)
    return out


# ----------------------------------------------------------------------------- scaled Jacobians

def test_unit_cube_is_one_at_every_corner():
    # each corner value is <= 1 (Hadamard), so a minimum of 1 means 1 at every corner
    assert scaled_jacobians(CUBE, ONE)[0] == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(corner_scaled_jacobians(CUBE, ONE), 1.0, atol=1e-15)


def test_cube_invariant_under_rotation_scaling_translation():
    rot = Rotation.from_euler("xyz", [30, -50, 110], degrees=True).as_matrix()
    moved = 7.5 * CUBE @ rot.T + [100.0, -40.0, 3.0]
    assert scaled_jacobians(moved, ONE)[0] == pytest.approx(1.0, abs=1e-12)


def test_thin_box_is_still_one():
    """The scaled Jacobian is scale-free per direction: a thin (wall-like) box is perfect."""
    thin = CUBE * [2.0, 2.0, 1e-4]
    assert scaled_jacobians(thin, ONE)[0] == pytest.approx(1.0, abs=1e-12)


def test_mirrored_cube_is_minus_one():
    mirrored = CUBE * [-1.0, 1.0, 1.0]
    assert scaled_jacobians(mirrored, ONE)[0] == pytest.approx(-1.0, abs=1e-15)
    # the same cube with the two faces swapped (0-3 <-> 4-7): inside out
    swapped = np.array([[4, 5, 6, 7, 0, 1, 2, 3]])
    assert scaled_jacobians(CUBE, swapped)[0] == pytest.approx(-1.0, abs=1e-15)
    # every corner inverted
    assert np.all(corner_scaled_jacobians(mirrored, ONE) == pytest.approx(-1.0))


@pytest.mark.parametrize("angle", [10.0, 30.0, 45.0, 60.0, 80.0])
def test_sheared_cube_is_cos_of_the_shear_angle(angle):
    """x += tan(a) z: a parallelepiped, every corner frame (1, 1, sqrt(1 + tan^2)) with det 1 -> cos a."""
    sheared = CUBE.copy()
    sheared[:, 0] += math.tan(math.radians(angle)) * sheared[:, 2]
    expected = math.cos(math.radians(angle))
    assert scaled_jacobians(sheared, ONE)[0] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(corner_scaled_jacobians(sheared, ONE), expected, rtol=1e-12)


@pytest.mark.parametrize("eps", [1e-2, 1e-4, 1e-6])
def test_flattened_cell_is_near_zero(eps):
    """Top face twice the bottom one, lifted only ``eps``: every corner gives eps / sqrt(1/2 + eps^2)."""
    flat = CUBE.copy()
    flat[4:, :2] = 2.0 * flat[4:, :2] - 0.5
    flat[4:, 2] = eps
    expected = eps / math.sqrt(0.5 + eps**2)
    sj = scaled_jacobians(flat, ONE)[0]
    assert sj == pytest.approx(expected, rel=1e-9)
    assert 0 < sj < 2 * eps
    if sj < DEGENERATE:
        assert sj > 0  # degenerate, not inverted


def test_collapsed_cell_is_zero_not_nan():
    collapsed = CUBE.copy()
    collapsed[4:] = collapsed[:4]  # top face on the bottom face
    sj = scaled_jacobians(collapsed, ONE)
    assert np.isfinite(sj).all() and sj[0] == pytest.approx(0.0, abs=1e-12)


def test_matches_corner_reference_on_random_cells():
    rng = np.random.default_rng(7)
    cells = REFERENCE[None] + 0.25 * rng.standard_normal((200, 8, 3))
    points = cells.reshape(-1, 3)
    hexes = np.arange(len(points)).reshape(-1, 8)
    np.testing.assert_allclose(scaled_jacobians(points, hexes),
                               corner_scaled_jacobians(points, hexes).min(axis=1), rtol=1e-10, atol=1e-12)
    sj = scaled_jacobians(points, hexes)
    assert np.all((-1 - 1e-12 <= sj) & (sj <= 1 + 1e-12))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 31), noise=st.floats(0.0, 1.5), collapse=st.integers(0, 8))
def test_compiled_kernel_matches_numpy_reference(seed, noise, collapse):
    # random cells, some with corners on one another (zero-length edges) and some inverted
    rng = np.random.default_rng(seed)
    cells = REFERENCE[None] + noise * rng.standard_normal((30, 8, 3))
    for c in range(min(collapse, 7)):
        cells[c % 30, c + 1] = cells[c % 30, c]
    points = cells.reshape(-1, 3)
    hexes = rng.permutation(len(points)).reshape(-1, 8)
    np.testing.assert_allclose(scaled_jacobians(points, hexes), scaled_jacobians_reference(points, hexes),
                               rtol=1e-10, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 31), noise=st.floats(0.0, 1.0), movers=st.integers(0, 3), trials=st.integers(1, 4))
def test_trial_jacobians_are_those_of_the_moved_points_bit_for_bit(seed, noise, movers, trials):
    # cells sharing no point, each with 0-3 corners moved by its own owner's shift, some weights 1
    rng = np.random.default_rng(seed)
    cells = REFERENCE[None] + noise * rng.standard_normal((20, 8, 3))
    points = cells.reshape(-1, 3)
    hexes = rng.permutation(len(points)).reshape(-1, 8)
    weights = np.zeros((20, 8))
    for i in range(20):
        corners = rng.choice(8, movers, replace=False)
        weights[i, corners] = np.where(rng.random(movers) < 0.5, 1.0, rng.random(movers))
    owner = rng.integers(0, 7, 20)
    shifts = rng.standard_normal((trials, 7, 3))
    got = trial_jacobians(points, hexes, weights, owner, shifts)
    for t in range(trials):
        moved = points.copy()
        for i in range(20):
            for j in np.flatnonzero(weights[i]):
                moved[hexes[i, j]] = points[hexes[i, j]] + weights[i, j] * shifts[t, owner[i]]
        assert np.array_equal(got[t], scaled_jacobians(moved, hexes))


def test_no_cells_gives_no_values():
    assert scaled_jacobians(CUBE, np.zeros((0, 8), int)).shape == (0,)


def test_one_node_pushed_through_inverts_the_cell():
    bad = CUBE.copy()
    bad[6] = [0.2, 0.2, -0.5]  # top corner pushed through the bottom face
    assert scaled_jacobians(bad, ONE)[0] < 0


# ----------------------------------------------------------------------------- thickness table

def test_thickness_table_by_hand():
    # nominal 2: d / 2 is exact in binary, and no value sits on a boundary of +-5 % or +-10 %
    d = np.array([2.0, 1.82, 2.06, 2.3, 1.5, 1.95, 2.15, 1.7])
    # rel:        1.0  0.91  1.03  1.15 0.75 0.975 1.075 0.85
    table = thickness_table(d, 2.0)
    assert table["nominal_mm"] == 2.0
    assert table["nodes"] == 8
    assert table["min"] == 1.5 and table["max"] == 2.3
    assert table["mean"] == pytest.approx(15.48 / 8, rel=1e-14)
    assert table["std"] == pytest.approx(np.sqrt(np.mean((d - 15.48 / 8) ** 2)), rel=1e-12)
    assert table["share_ge_d"] == 4 / 8          # 2.0 (exactly d), 2.06, 2.3, 2.15
    assert table["share_ge_0.9d"] == 6 / 8       # and 1.82, 1.95
    assert table["share_within_5pct"] == 3 / 8   # 2.0, 2.06, 1.95
    assert table["share_within_10pct"] == 5 / 8  # and 1.82, 2.15
    assert set(table) == {"nominal_mm", "min", "max", "mean", "std", "share_ge_d", "share_ge_0.9d",
                          "share_within_5pct", "share_within_10pct", "nodes"}
    assert all(isinstance(v, (int, float)) for v in table.values())


def test_thickness_table_constant_wall():
    table = thickness_table(np.full(10, 3.0), 3.0)
    assert table["std"] == 0.0
    for key in ("share_ge_d", "share_ge_0.9d", "share_within_5pct", "share_within_10pct"):
        assert table[key] == 1.0


# ----------------------------------------------------------------------------- intersections

SPACING = 3.0


@pytest.fixture(scope="module")
def shell():
    """Exact spherical shell 20 / 17 mm on the quad grid of a fitted sphere (3 mm quads)."""
    # the fit of 10K noise-free points of the sphere of radius 20 (default_rng(0)), fitted once: shared_fits
    sampled = sample_quads(shared_fits.exact_sphere_stage().fit.surface, SPACING)
    u = sampled.points / np.linalg.norm(sampled.points, axis=1, keepdims=True)
    outer = QuadSurface(20.0 * u, sampled.quads, u, sampled.uv)
    return outer, outer.with_points(17.0 * u, u)


def counts(result):
    return {k: v for k, v in result.items() if k != "overlapping_quads"}


def test_clean_shell_has_no_intersections(shell):
    outer, inner = shell
    result = intersections(outer, inner, SPACING)
    assert counts(result) == {"local_self_intersections": 0, "global_self_intersections": 0,
                              "inner_outer_crossings": 0}
    assert len(result["overlapping_quads"]) == 0


def test_patch_pushed_through_the_opposite_wall_is_global(shell):
    outer, inner = shell
    u = outer.normals
    points = inner.points.copy()
    patch = u[:, 2] > math.cos(math.radians(20.0))  # a cap around the north pole of the lumen
    points[patch] -= [0.0, 0.0, 35.0]                # through the lumen, past the south inner wall
    result = intersections(outer, inner.with_points(points, u), SPACING)
    assert result["global_self_intersections"] > 0, counts(result)
    assert len(result["overlapping_quads"]) > 0


def test_folded_quad_is_local(shell):
    outer, inner = shell
    u = outer.normals
    points = inner.points.copy()
    k = int(np.argmin(np.abs(u[:, 2]) + np.abs(u[:, 1])))  # a node on the equator, near +x
    ring = np.unique(outer.quads[np.any(outer.quads == k, axis=1)])
    ring = ring[ring != k]
    far = ring[np.argmax(np.linalg.norm(points[ring] - points[k], axis=1))]  # a diagonal neighbour
    points[k] += 2.0 * (points[far] - points[k]) + 0.3 * u[k]  # folded over past it
    result = intersections(outer, inner.with_points(points, u), SPACING)
    assert result["local_self_intersections"] > 0, counts(result)
    assert result["global_self_intersections"] == 0, counts(result)
    bad = result["overlapping_quads"]
    assert 0 < len(bad) <= 12
    # the overlapping quads are around the folded node
    centres = outer.points[outer.quads[bad]].mean(axis=1)
    assert np.all(np.linalg.norm(centres - outer.points[k], axis=1) < 4 * SPACING)


def test_inner_node_outside_the_outer_surface_crosses(shell):
    outer, inner = shell
    u = outer.normals
    points = inner.points.copy()
    k = int(np.argmax(u[:, 0]))
    # out through the outer skin; off the radial line, which would put the crossings exactly on
    # the edges of the outer triangles (inner and outer nodes of one column are collinear with 0)
    points[k] = 22.0 * u[k] + [0.0, 0.4, 0.3]
    result = intersections(outer, inner.with_points(points, u), SPACING)
    assert result["inner_outer_crossings"] > 0, counts(result)


def test_wall_quality_of_the_exact_shell(shell):
    outer, inner = shell
    mesh = build_hexmesh(outer, inner, 3)
    fine = sample_quads(fit.fit_surface(20.0 * outer.normals).surface, 0.75)
    u = fine.points / np.linalg.norm(fine.points, axis=1, keepdims=True)
    reference = TriangleSurface(20.0 * u, fine.triangles())
    report, cell_data, distance = wall_quality(mesh, outer, inner, reference, 3.0, SPACING)
    assert report["valid"] is True
    assert report["cells"] == len(mesh.hexahedra) and report["layers"] == 3
    assert report["inverted_cells"] == report["degenerate_cells"] == report["overlapping_cells"] == 0
    assert 0.5 < report["scaled_jacobian"]["min"] <= 1.0
    np.testing.assert_allclose(cell_data["scaled_jacobian"], scaled_jacobians(mesh.points, mesh.hexahedra))
    assert cell_data["overlapping"].sum() == 0
    # distance of the inner sphere (17) to the inscribed polyhedron of the sphere of 20: 3 minus
    # at most the chord error of the 0.75 mm reference (0.75^2 / (4 * 20) < 0.01 mm)
    assert len(distance) == len(inner.points)
    assert np.all((distance > 2.99) & (distance <= 3.0 + 1e-9))
    assert report["thickness"]["share_within_5pct"] == 1.0
    assert "thickness_to_truth" not in report
