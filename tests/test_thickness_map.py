"""Thickness maps (issue 11, item 2): reading them, carrying them onto the outer nodes with a
gradient limit, refusing maps that do not cover the organ, and the wall reaching them."""

import meshio
import numpy as np
import pytest

from fe_tubes import LENGTH, RADIUS, tube_stage
from thickwall.errors import InputError
from thickwall.io import ThicknessMap, read_thickness_map
from thickwall.pipeline import build_wall
from thickwall.wall.thickness_map import interpolate, limit_gradient, map_thickness


def _tube_map(n=3000, seed=3, z_range=(0.0, LENGTH), radius=RADIUS):
    """Points on the tube with a thickness rising linearly from 2 mm (z = 0) to 5 mm (z = LENGTH)."""
    rng = np.random.default_rng(seed)
    a, z = rng.random(n) * 2 * np.pi, z_range[0] + rng.random(n) * (z_range[1] - z_range[0])
    return np.c_[radius * np.cos(a), radius * np.sin(a), z], 2.0 + 3.0 * z / LENGTH


def test_text_maps_are_read_with_headers_and_separators(tmp_path):
    path = tmp_path / "map.csv"
    path.write_text("x,y,z,thickness\n# a comment\n0,0,0,2.5\n1;0;0;3\n0 1 0 3.5\n")
    tmap = read_thickness_map(path)
    assert tmap.points.shape == (3, 3) and np.allclose(tmap.thickness, [2.5, 3.0, 3.5])
    (tmp_path / "map.xyz").write_text("0 0 0 2\n1 0 0 3\n")
    assert np.allclose(read_thickness_map(tmp_path / "map.xyz").thickness, [2, 3])


@pytest.mark.parametrize("suffix", [".vtu", ".vtk", ".ply"])
def test_surface_maps_are_read_from_point_data(tmp_path, suffix):
    points = np.random.default_rng(0).random((6, 3))
    mesh = meshio.Mesh(points, [("triangle", np.array([[0, 1, 2], [3, 4, 5]], dtype=np.int32))],
                       point_data={"thickness": np.arange(1.0, 7.0)})
    path = tmp_path / f"map{suffix}"
    meshio.write(path, mesh, binary=False) if suffix != ".vtu" else meshio.write(path, mesh)
    tmap = read_thickness_map(path)
    assert np.allclose(tmap.points, points) and np.allclose(tmap.thickness, np.arange(1.0, 7.0))


LEGACY = """# vtk DataFile Version 3.0
map
ASCII
DATASET POLYDATA
POINTS 3 float
0 0 0 1 0 0 0 1 0
POLYGONS 1 4
3 0 1 2
POINT_DATA 3
VECTORS normals float
0 0 1 0 0 1 0 0 1
{array}
"""


@pytest.mark.parametrize("array", ["SCALARS thickness double 1\nLOOKUP_TABLE default\n2 3 4",
                                   "FIELD FieldData 2\nother 1 3 float\n9 9 9\nthickness 1 3 double\n2 3 4"])
def test_legacy_polydata_maps_are_read(tmp_path, array):
    path = tmp_path / "map.vtk"
    path.write_text(LEGACY.format(array=array))
    tmap = read_thickness_map(path)
    assert np.allclose(tmap.points, [[0, 0, 0], [1, 0, 0], [0, 1, 0]]) and np.allclose(tmap.thickness, [2, 3, 4])
    path.write_text(LEGACY.format(array="SCALARS depth float 1\nLOOKUP_TABLE default\n2 3 4"))
    with pytest.raises(InputError, match="no point data array 'thickness'"):
        read_thickness_map(path)


VTP = """<?xml version="1.0"?>
<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">
<PolyData><Piece NumberOfPoints="3" NumberOfPolys="1">
<Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">0 0 0 1 0 0 0 1 0</DataArray></Points>
<PointData><DataArray type="Float64" Name="{name}" format="ascii">2 3 4</DataArray></PointData>
<Polys><DataArray type="Int64" Name="connectivity" format="ascii">0 1 2</DataArray>
<DataArray type="Int64" Name="offsets" format="ascii">3</DataArray></Polys>
</Piece></PolyData></VTKFile>
"""


def test_vtp_maps_are_read(tmp_path):
    path = tmp_path / "map.vtp"
    path.write_text(VTP.format(name="thickness"))
    tmap = read_thickness_map(path)
    assert np.allclose(tmap.points[1], [1, 0, 0]) and np.allclose(tmap.thickness, [2, 3, 4])
    path.write_text(VTP.format(name="depth"))
    with pytest.raises(InputError, match=r"no point data array 'thickness' \(found: depth\)"):
        read_thickness_map(path)


@pytest.mark.parametrize("text, message", [
    ("0 0 0\n1 1 1\n", "expected 4"),
    ("0 0 0 2\n1 1 1 -1\n", "must be positive"),
    ("0 0 0 2\n1 1 1 nan\n", "NaN"),
    ("x y z t\n", "found none"),
])
def test_bad_text_maps_are_refused(tmp_path, text, message):
    path = tmp_path / "map.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        read_thickness_map(path)


def test_maps_without_thickness_or_of_unknown_type_are_refused(tmp_path):
    path = tmp_path / "map.vtu"
    meshio.write(path, meshio.Mesh(np.eye(3), [("triangle", np.array([[0, 1, 2]]))], point_data={"t": np.ones(3)}))
    with pytest.raises(InputError, match="no point data array 'thickness'"):
        read_thickness_map(path)
    (tmp_path / "map.json").write_text("{}")
    with pytest.raises(InputError, match="unknown thickness-map type"):
        read_thickness_map(tmp_path / "map.json")
    with pytest.raises(InputError, match="no such file"):
        read_thickness_map(tmp_path / "missing.csv")


def test_interpolation_reproduces_a_linear_field_on_a_surface():
    points, _ = _tube_map(4000)
    values = 1.0 + 0.02 * points[:, 0] + 0.03 * points[:, 2]
    queries, _ = _tube_map(500, seed=9, z_range=(5.0, LENGTH - 5.0))
    value, distance = interpolate(points, values, queries)
    assert np.abs(value - (1.0 + 0.02 * queries[:, 0] + 0.03 * queries[:, 2])).max() < 1e-3
    assert distance.max() < 3.0


def test_gradient_limit_turns_a_step_into_a_ramp():
    outer = tube_stage().outer
    step = np.where(outer.points[:, 2] < LENGTH / 2, 2.0, 5.0)
    limited = limit_gradient(outer, step, 0.2)
    assert np.all(limited <= step + 1e-12)
    e = outer.edges()
    slope = np.abs(np.diff(limited[e], axis=1)[:, 0]) / np.linalg.norm(np.diff(outer.points[e], axis=1)[:, 0], axis=1)
    assert slope.max() <= 0.2 + 1e-9
    assert limited.min() == pytest.approx(2.0) and limited.max() == pytest.approx(5.0)   # far from the step: kept


def test_a_map_that_misses_part_of_the_organ_is_refused():
    points, values = _tube_map(z_range=(0.0, LENGTH / 2))
    with pytest.raises(InputError, match="does not cover the organ"):
        map_thickness(tube_stage().outer, points, values)


def test_linear_map_along_a_tube_is_reached_and_the_wall_is_valid():
    """Acceptance: 2 -> 5 mm along the tube, within 10 % at >= 95 % of the nodes, wall valid;
    the thickness tables are measured against the local target."""
    points, values = _tube_map()
    wall = build_wall(tube_stage(), None, 3, "mss", thickness_map=ThicknessMap(points, values, "tube map"))
    report = wall.report
    assert report["valid"]
    assert report["frames"]["e3_to_normal_deg"]["max"] < 10.0      # columns of a varying mss wall
    outer = tube_stage().outer
    wanted = 2.0 + 3.0 * outer.points[:, 2] / LENGTH
    assert np.mean(np.abs(wall.measured_thickness / wanted - 1) <= 0.10) >= 0.95
    assert report["thickness"]["share_within_10pct"] >= 0.95             # against the local target
    assert report["thickness_map"]["min_mm"] == pytest.approx(2.0, abs=0.1)
    assert report["thickness_map"]["max_mm"] == pytest.approx(5.0, abs=0.1)
    assert report["thickness_vs_target"]["achieved_mm"]["max"] > 4.5
    target = wall.mesh.cell_data["target_thickness"]
    assert target.shape == (len(wall.mesh.hexahedra),) and target.min() < 2.3 and target.max() > 4.7
    assert np.allclose(wall.mesh.point_data["target_thickness"][wall.mesh.outer_nodes], wall.node_thickness)
