"""20-node hexahedra (issue 11, item 4): mid-edge nodes shared, on the fitted surface outside,
on straight columns through the wall, positive Jacobians."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fe_tubes import tube_stage
from thickwall.errors import GeometryError
from thickwall.pipeline import build_wall
from thickwall.surface.project import project
from thickwall.wall.layers import layer_spec
from thickwall.wall.quadratic import HEX20_EDGES, HEX20_REFERENCE, _shape_functions, quadratic_jacobians, \
    straighten, to_quadratic

FRACTIONS = (0.2, 0.3, 0.5)


@pytest.fixture(scope="module")
def walls():
    spec = layer_spec(3, FRACTIONS)
    linear = build_wall(tube_stage(), 3.0, spec, "normal")
    quadratic = build_wall(tube_stage(), 3.0, spec, "normal", order=2)
    return linear, quadratic


def test_shape_functions_interpolate_their_nodes():
    n = _shape_functions(HEX20_REFERENCE)
    assert np.allclose(n, np.eye(20), atol=1e-12)
    assert np.allclose(_shape_functions(np.random.default_rng(0).uniform(-1, 1, (50, 3))).sum(axis=1), 1.0)


def test_corners_cells_and_data_are_kept(walls):
    linear, quadratic = walls
    lin, quad = linear.mesh, quadratic.mesh
    assert quad.order == 2 and quad.hexahedra.shape == (len(lin.hexahedra), 20)
    assert np.array_equal(quad.hexahedra[:, :8], lin.hexahedra)
    assert np.allclose(quad.points[: len(lin.points)], lin.points)
    assert np.array_equal(quad.layer, lin.layer)
    assert set(quad.cell_data) == set(lin.cell_data)
    assert len(quad.point_data["target_thickness"]) == len(quad.points)
    assert quadratic.report["quadratic"]["nodes"] == len(quad.points)


def test_mid_edge_nodes_are_shared_not_duplicated(walls):
    linear, quadratic = walls
    lin, quad = linear.mesh, quadratic.mesh
    n, layers = len(lin.outer_nodes), lin.n_layers
    edges = len(tube_stage().outer.edges())
    assert len(quad.points) == len(lin.points) + (layers + 1) * edges + layers * n
    assert len(cKDTree(quad.points).query_pairs(1e-6)) == 0
    mids = quad.hexahedra[:, 8:]
    assert np.unique(mids).size == len(quad.points) - len(lin.points)


def test_outer_mid_edge_nodes_lie_on_the_fitted_surface(walls):
    linear, quadratic = walls
    quad = quadratic.mesh
    outer_cells = quad.layer == 0
    top = quad.hexahedra[outer_cells][:, 12:16].ravel()          # edges 4-5, 5-6, 6-7, 7-4: the outer face
    points = quad.points[np.unique(top)]
    foot = project(tube_stage().surface, points, iterations=8)[1]
    assert np.linalg.norm(points - foot, axis=1).max() < 2e-3
    chords = quad.points[quad.hexahedra[outer_cells][:, HEX20_EDGES[4:8]]].mean(axis=2).reshape(-1, 3)
    # On a tube of radius 20 mm with 3 mm edges, the chords sag about 0.06 mm inside the surface.
    assert np.linalg.norm(chords - quad.points[top], axis=1).max() > 0.02


def test_through_wall_mid_nodes_are_column_midpoints(walls):
    _, quadratic = walls
    quad = quadratic.mesh
    ends = quad.points[quad.hexahedra[:, HEX20_EDGES[8:]]]        # (m, 4, 2, 3)
    assert np.allclose(quad.points[quad.hexahedra[:, 16:20]], ends.mean(axis=2), atol=1e-12)


def test_quadratic_cells_have_positive_jacobians(walls):
    _, quadratic = walls
    det = quadratic_jacobians(quadratic.mesh.points, quadratic.mesh.hexahedra)
    assert det.shape == (len(quadratic.mesh.hexahedra), 47) and det.min() > 0
    assert quadratic.report["valid"] and quadratic.report["quadratic"]["inverted_cells"] == 0
    assert 0 < quadratic.report["quadratic"]["min_jacobian_ratio"] <= 1


def test_point_data_is_carried_to_mid_nodes(walls):
    linear, _ = walls
    n, layers = len(linear.mesh.outer_nodes), linear.mesh.n_layers
    rim = np.flatnonzero(tube_stage().outer.uv[:, 1] == 0.0)      # the cut end v = 0, through all levels
    end = np.zeros(len(linear.mesh.points), dtype=np.int64)
    end[(rim[None] + n * np.arange(layers + 1)[:, None]).ravel()] = 1
    mesh = to_quadratic(linear.mesh.replace(point_data={"end": end}), layer_spec(3, FRACTIONS).levels)
    assert mesh.point_data["end"].dtype == np.int64
    on_rim = mesh.point_data["end"][len(end):] == 1
    # Along the rim loop on every level, and up every rim column.
    assert on_rim.sum() == (layers + 1) * len(rim) + layers * len(rim)
    with pytest.raises(GeometryError, match="already has 20-node cells"):
        to_quadratic(mesh, layer_spec(3, FRACTIONS).levels)


def test_feet_far_from_the_chord_are_not_used(walls):
    """A projection that lands elsewhere on the surface (as near a pole) leaves the chord's middle."""
    linear, _ = walls
    levels = layer_spec(3, FRACTIONS).levels
    astray = to_quadratic(linear.mesh, levels, lambda p: p + [0.0, 0.0, 5.0])
    plain = to_quadratic(linear.mesh, levels)
    assert np.allclose(astray.points, plain.points)


def test_inverted_20_node_cells_get_straight_edges(walls):
    _, quadratic = walls
    mesh = quadratic.mesh
    points = np.array(mesh.points)
    cell = 7
    mid = mesh.hexahedra[cell, 16]                       # the middle of column edge 0-4
    points[mid] += 3.0 * (points[mesh.hexahedra[cell, 2]] - points[mesh.hexahedra[cell, 0]])
    bent = mesh.replace(points=points)
    assert quadratic_jacobians(bent.points, bent.hexahedra).min(axis=1)[cell] <= 0
    fixed, count = straighten(bent)
    assert count >= 1 and quadratic_jacobians(fixed.points, fixed.hexahedra).min() > 0
    ends = mesh.hexahedra[cell, HEX20_EDGES[8]]
    assert np.allclose(fixed.points[mid], mesh.points[ends].mean(axis=0))
    assert straighten(mesh)[1] == 0 and np.array_equal(straighten(mesh)[0].points, mesh.points)
