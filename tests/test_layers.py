"""Named layers of their own thickness (issue 11, item 3): checked specs, fractions that split
the local thickness, names on the HexMesh."""

import numpy as np
import pytest

from fe_tubes import tube_stage
from thickwall.errors import GeometryError, InputError
from thickwall.mesh import QuadSurface
from thickwall.pipeline import build_wall
from thickwall.wall.hexmesh import build_hexmesh
from thickwall.wall.layers import LayerSpec, layer_spec, parse_list

NAMES = ("mucosa", "submucosa", "muscularis")


def test_default_split_is_equal():
    spec = layer_spec(4)
    assert np.allclose(spec.fractions, 0.25) and spec.names == ()
    assert np.allclose(spec.levels, [0, 0.25, 0.5, 0.75, 1.0])


@pytest.mark.parametrize("layers, fractions, names, message", [
    (3, [0.2, 0.3], (), "2 layer fractions given for 3 layers"),
    (3, [0.2, 0.3, 0.6], (), "sum to 1"),
    (3, [0.5, -0.1, 0.6], (), "positive"),
    (3, [0.2, 0.3, 0.5], ("a", "b"), "2 layer names given for 3 layers"),
    (2, [0.5, 0.5], ("mucosa", "Mucosa"), "must differ"),
    (2, [0.5, 0.5], ("mucosa", "sub mucosa"), "not allowed"),
    (2, [0.5, 0.5], ("mucosa", "1st"), "not allowed"),
    (2, [0.5, 0.5], ("mucosa", "é"), "not allowed"),
])
def test_bad_layer_specs_are_refused(layers, fractions, names, message):
    with pytest.raises(InputError, match=message):
        layer_spec(layers, fractions, names)


@pytest.mark.parametrize("layers", [0, 65, 2.5, True])
def test_bad_layer_counts_are_geometry_errors_as_before(layers):
    with pytest.raises(GeometryError, match="from 1 to 64"):
        layer_spec(layers)
    with pytest.raises(GeometryError, match="from 1 to 64"):
        layer_spec(layers, [0.5, 0.5])


def test_fractions_within_the_tolerance_are_normalised():
    spec = layer_spec(3, [0.2, 0.3, 0.5 + 5e-7], NAMES)
    assert spec.fractions.sum() == pytest.approx(1.0, abs=1e-15) and spec.names == NAMES
    assert parse_list("0.2, 0.3,0.5", "--layer-fractions") == (0.2, 0.3, 0.5)
    with pytest.raises(InputError, match="cannot read"):
        parse_list("0.2,x", "--layer-fractions")
    with pytest.raises(InputError, match="empty entry"):
        parse_list("0.2,,0.8", "--layer-fractions")


def _flat_pair(depth):
    """A 3 x 3 node grid at z = 0 (outward +z) and its copy at z = -depth (per node)."""
    x, y = np.meshgrid(np.arange(3.0), np.arange(3.0), indexing="ij")
    points = np.c_[x.ravel(), y.ravel(), np.zeros(9)]
    quads = np.array([[0, 3, 4, 1], [1, 4, 5, 2], [3, 6, 7, 4], [4, 7, 8, 5]])
    normals = np.tile([0.0, 0.0, 1.0], (9, 1))
    outer = QuadSurface(points, quads, normals)
    return outer, outer.with_points(points - depth[:, None] * normals, normals)


def test_levels_sit_at_the_cumulative_fractions_of_each_column():
    depth = np.linspace(1.0, 3.0, 9)
    outer, inner = _flat_pair(depth)
    mesh = build_hexmesh(outer, inner, LayerSpec(3, [0.2, 0.3, 0.5], NAMES))
    z = mesh.points[:, 2].reshape(4, 9)
    assert np.allclose(z, -np.outer([0.0, 0.2, 0.5, 1.0], depth))
    assert mesh.layer_names == NAMES and mesh.n_layers == 3


def test_named_layers_take_their_fraction_of_the_local_thickness():
    """Acceptance: the mean measured thickness of each named layer is within 5 % of its
    fraction of the local thickness."""
    spec = layer_spec(3, [0.2, 0.3, 0.5], NAMES)
    wall = build_wall(tube_stage(), 3.0, spec, "mss")
    assert wall.report["valid"] and wall.mesh.layer_names == NAMES
    rows = wall.report["layer_thickness"]
    assert [r["name"] for r in rows] == list(NAMES)
    for row, fraction in zip(rows, spec.fractions):
        assert row["fraction"] == pytest.approx(fraction)
        assert row["ratio"] == pytest.approx(1.0, abs=0.05)
        assert row["wanted_mean_mm"] == pytest.approx(3.0 * fraction, rel=0.02)
