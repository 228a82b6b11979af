"""Material axes per hexahedron (issue 11, item 1): unit, orthogonal, right-handed, e3 along
the wall's normal, e1 around and e2 along the organ, smooth except at the poles."""

import numpy as np
import pytest

from fe_tubes import bladder_stage, tube_stage
from thickwall.errors import InputError
from thickwall.mesh import QuadSurface
from thickwall.pipeline import build_wall
from thickwall.wall.frames import cell_frames, fibre_directions, frame_smoothness, harmonic_direction


def _angle(a, b):
    cos = np.einsum("mk,mk->m", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


@pytest.fixture(scope="module")
def tube_wall():
    return build_wall(tube_stage(), 3.0, 3, "normal", fibre_angles=[0.0, 90.0, 45.0])


def _check_orthonormal(e1, e2, e3):
    for e in (e1, e2, e3):
        assert np.allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-12)
    for a, b in ((e1, e2), (e2, e3), (e3, e1)):
        assert np.abs(np.einsum("mk,mk->m", a, b)).max() < 1e-12
    assert np.allclose(np.cross(e1, e2), e3, atol=1e-12)      # right-handed


def test_tube_frames_are_orthonormal_and_follow_the_tube(tube_wall):
    mesh = tube_wall.mesh
    e1, e2, e3 = (mesh.cell_data[k] for k in ("e1", "e2", "e3"))
    assert e1.shape == (len(mesh.hexahedra), 3)
    _check_orthonormal(e1, e2, e3)
    centre = mesh.points[mesh.hexahedra].mean(axis=1)
    radial = centre * [1, 1, 0]
    around = np.cross([0.0, 0.0, 1.0], radial)
    assert _angle(e3, radial).max() < 10.0                     # outward through the wall
    axis = np.tile([0, 0, 1.0], (len(e2), 1))
    off_axis = np.minimum(_angle(e2, axis), _angle(e2, -axis))
    assert np.minimum(_angle(e1, around), _angle(e1, -around)).max() < 5.0
    assert off_axis.max() < 5.0                                 # the cut rims of the fit are a little wavy
    middle = np.abs(centre[:, 2] - 30.0) < 15.0
    assert off_axis[middle].max() < 1.0
    frames = tube_wall.report["frames"]
    assert frames["e3_to_normal_deg"]["max"] < 10.0
    assert frames["over_limit"] == {"at_poles": 0, "elsewhere": 0}
    assert frames["pole_cells"] == 0 and frames["left_handed_cells"] == 0
    # Neighbours' e1 turn by about one quad edge over the radius (3 / 20 rad), the field by far less.
    assert frames["e1"]["max_deg"] < 15.0
    assert frames["field_turn"]["max_deg"] < 5.0


def test_fibres_turn_from_e1_towards_e2_per_layer(tube_wall):
    mesh = tube_wall.mesh
    fibre, e1, e2 = mesh.cell_data["fibre"], mesh.cell_data["e1"], mesh.cell_data["e2"]
    assert np.allclose(np.linalg.norm(fibre, axis=1), 1.0)
    assert np.allclose(fibre[mesh.layer == 0], e1[mesh.layer == 0])
    assert np.allclose(fibre[mesh.layer == 1], e2[mesh.layer == 1])
    half = mesh.layer == 2
    assert np.allclose(_angle(fibre[half], e1[half]), 45.0) and np.allclose(_angle(fibre[half], e2[half]), 45.0)
    assert tube_wall.report["frames"]["fibre_angles_deg"] == [0.0, 90.0, 45.0]


def test_fibre_angles_need_one_per_layer(tube_wall):
    mesh = tube_wall.mesh
    frames = cell_frames(mesh, tube_stage().outer, np.tile([0, 0, 1.0], (len(tube_stage().outer.points), 1)))
    with pytest.raises(InputError, match="one per layer"):
        fibre_directions(frames, mesh.layer, [0.0, 90.0])


def test_harmonic_field_on_an_outer_mesh_without_parameters(tube_wall):
    """uv-less outer meshes (the remesh path): the harmonic field between the cut ends agrees
    with the spline's direction."""
    outer = tube_stage().outer
    bare = QuadSurface(outer.points, outer.quads, outer.normals)
    direction, poles = harmonic_direction(bare)
    assert len(poles) == 0
    frames = cell_frames(tube_wall.mesh, bare, direction, poles)
    _check_orthonormal(frames.e1, frames.e2, frames.e3)
    axis = np.tile([0, 0, 1.0], (len(frames.e2), 1))
    assert np.minimum(_angle(frames.e2, axis), _angle(frames.e2, -axis)).max() < 10.0
    report = frame_smoothness(tube_wall.mesh, frames)
    assert report["over_limit"]["elsewhere"] == 0


@pytest.fixture(scope="module")
def bladder_wall():
    return build_wall(bladder_stage(), 3.0, 2, "normal")


def test_closed_organ_frames_stay_defined_at_the_poles(bladder_wall):
    mesh = bladder_wall.mesh
    e1, e2, e3 = (mesh.cell_data[k] for k in ("e1", "e2", "e3"))
    assert np.all(np.isfinite(e1)) and np.all(np.isfinite(e2))
    _check_orthonormal(e1, e2, e3)
    frames = bladder_wall.report["frames"]
    assert frames["e3_to_normal_deg"]["max"] < 10.0
    assert frames["pole_cells"] > 0                     # both polar caps use the reference direction
    assert frames["over_limit"]["at_poles"] > 0         # where the cap meets the meridians: counted apart
    assert frames["over_limit"]["elsewhere"] == 0


def test_closed_organ_without_parameters_gets_two_poles(bladder_wall):
    outer = bladder_stage().outer
    bare = QuadSurface(outer.points, outer.quads, outer.normals)
    direction, poles = harmonic_direction(bare)
    assert poles.shape == (2, 3)
    assert np.linalg.norm(poles[0] - poles[1]) > 0.8 * np.ptp(outer.points, axis=0).max()
    frames = cell_frames(bladder_wall.mesh, bare, direction, poles)
    _check_orthonormal(frames.e1, frames.e2, frames.e3)
    assert frame_smoothness(bladder_wall.mesh, frames)["over_limit"]["elsewhere"] == 0


def test_cup_field_runs_from_rim_to_the_farthest_point():
    """An open cup (one boundary loop): f = 0 on the rim, 1 at the farthest node (a pole)."""
    outer = bladder_stage().outer
    keep = np.flatnonzero(outer.points[outer.quads].mean(axis=1)[:, 2] < np.percentile(outer.points[:, 2], 70))
    used, quads = np.unique(outer.quads[keep], return_inverse=True)
    cup = QuadSurface(outer.points[used], quads.reshape(-1, 4), outer.normals[used])
    direction, poles = harmonic_direction(cup)
    assert poles.shape == (1, 3) and np.all(np.isfinite(direction))
    assert poles[0, 2] < np.percentile(cup.points[:, 2], 5)          # the bottom of the cup


def test_a_collapsed_cell_still_gets_orthonormal_axes(tube_wall):
    """An invalid wall kept anyway (allow_invalid) may have a cell whose inner face lies on its
    outer face (the column collapsed) and one whose column runs along the organ: each still
    gets a right-handed orthonormal frame, so the FE files can be written."""
    from fe_tubes import tube_stage

    mesh = tube_wall.mesh
    stage = tube_stage()
    points = mesh.points.copy()
    cell = mesh.hexahedra[0]
    points[cell[4:8]] = points[cell[0:4]]                       # collapsed: zero through the wall
    other = mesh.hexahedra[len(mesh.hexahedra) // 2]
    points[other[4:8]] = points[other[0:4]] + [0.0, 0.0, 2.0]  # runs along the tube axis
    broken = mesh.replace(points=points)
    direction = np.tile([0.0, 0.0, 1.0], (len(stage.outer.points), 1))
    frames = cell_frames(broken, stage.outer, direction)
    _check_orthonormal(frames.e1, frames.e2, frames.e3)
