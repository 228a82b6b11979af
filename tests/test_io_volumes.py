"""Label volumes (NIfTI, NRRD, MetaImage) and their smoothed, volume-preserving surfaces."""

from __future__ import annotations

import zlib
from pathlib import Path

import nibabel as nib
import nrrd
import numpy as np
import pytest

from thickwall.errors import InputError
from thickwall.io import read
from thickwall.io.volumes import enclosed_volume, label_surface, read_volume
from thickwall.mesh.topology import connected_components

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
N, CENTRE, RADIUS = 24, np.array([11.3, 12.1, 10.7]), 7.0


def ball(centre=CENTRE, radius=RADIUS, n=N, value=1) -> np.ndarray:
    grid = np.indices((n, n, n)).transpose(1, 2, 3, 0)
    return ((np.linalg.norm(grid - centre, axis=-1) <= radius) * value).astype(np.uint8)


def rotated_affine(spacing=(1.0, 1.5, 2.0), origin=(-20.0, 5.0, 30.0), flip=False) -> np.ndarray:
    a, b = 0.4, -0.3
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    affine = np.eye(4)
    affine[:3, :3] = rz @ rx @ np.diag(spacing) @ np.diag([-1 if flip else 1, 1, 1])
    affine[:3, 3] = origin
    return affine


def write_metaimage(path: Path, volume, affine, local=True, compressed=False, msb=False, dtype="u1"):
    """A minimal MetaImage writer (the format ITK writes), for the tests."""
    spacing = np.linalg.norm(affine[:3, :3], axis=0)
    direction = affine[:3, :3] / spacing  # columns = axes
    etype = {"u1": "MET_UCHAR", "i2": "MET_SHORT", "f4": "MET_FLOAT"}[dtype]
    blob = np.asarray(volume).astype((">" if msb else "<") + dtype).transpose(2, 1, 0).tobytes()
    blob = zlib.compress(blob) if compressed else blob
    raw_name = path.with_suffix(".zraw" if compressed else ".raw").name
    header = ["ObjectType = Image", "NDims = 3", "BinaryData = True",
              f"BinaryDataByteOrderMSB = {msb}", f"CompressedData = {compressed}",
              "TransformMatrix = " + " ".join(f"{v:.17g}" for v in direction.T.ravel()),
              "Offset = " + " ".join(f"{v:.17g}" for v in affine[:3, 3]), "AnatomicalOrientation = RAI",
              "ElementSpacing = " + " ".join(f"{v:.17g}" for v in spacing),
              "DimSize = " + " ".join(str(s) for s in np.shape(volume)), f"ElementType = {etype}",
              f"ElementDataFile = {'LOCAL' if local else raw_name}"]
    text = ("\n".join(header) + "\n").encode()
    if local:
        path.write_bytes(text + blob)
    else:
        path.write_bytes(text)
        (path.parent / raw_name).write_bytes(blob)
    return path


def test_nifti_ball_volume_shape_and_orientation(tmp_path):
    affine = np.diag([2.0, 2.0, 2.0, 1.0])
    affine[:3, 3] = [10.0, -5.0, 3.0]
    nib.save(nib.Nifti1Image(ball(), affine), tmp_path / "ball.nii.gz")
    surface = read(tmp_path / "ball.nii.gz")
    mask = ball()
    assert enclosed_volume(surface.points, surface.triangles) == pytest.approx(mask.sum() * 8.0, rel=1e-9)
    centre = affine[:3, :3] @ CENTRE + affine[:3, 3]
    distance = np.linalg.norm(surface.points - centre, axis=1)
    assert abs(distance.mean() / (2 * RADIUS) - 1) < 0.01  # no shrinkage
    assert distance.std() < 0.25  # staircase smoothed (< 1/8 voxel)
    edges = np.sort(surface.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert set(counts) == {2}  # closed
    assert len(surface.points) - len(counts) + len(surface.triangles) == 2  # a sphere


def test_negative_determinant_keeps_outward_winding(tmp_path):
    affine = rotated_affine(flip=True)
    assert np.linalg.det(affine[:3, :3]) < 0
    surface = label_surface(ball(), affine)
    p = surface.points[surface.triangles]
    normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    outward = np.einsum("ij,ij->i", normals, p.mean(axis=1) - surface.points.mean(axis=0))
    assert np.all(outward > 0)
    assert enclosed_volume(surface.points, surface.triangles) == pytest.approx(ball().sum() * 3.0, rel=1e-9)


@pytest.mark.parametrize("flip", [False, True])
def test_nrrd_and_metaimage_agree_with_the_affine(tmp_path, flip):
    affine = rotated_affine(flip=flip)
    volume = ball(value=3)
    header = {"space": "left-posterior-superior", "space directions": affine[:3, :3].T,
              "space origin": affine[:3, 3], "encoding": "gzip"}
    nrrd.write(str(tmp_path / "ball.nrrd"), volume, header)
    paths = [tmp_path / "ball.nrrd",
             write_metaimage(tmp_path / "local.mha", volume, affine),
             write_metaimage(tmp_path / "msb.mhd", volume, affine, local=False, msb=True, dtype="i2"),
             write_metaimage(tmp_path / "zlib.mha", volume, affine, compressed=True, dtype="f4"),
             write_metaimage(tmp_path / "zraw.mhd", volume, affine, local=False, compressed=True)]
    reference = label_surface(volume, affine)
    for path in paths:
        data, read_affine = read_volume(path)
        np.testing.assert_array_equal(data, volume)
        np.testing.assert_allclose(read_affine, affine, atol=1e-12)
        np.testing.assert_allclose(read(path, label=3).points, reference.points, atol=1e-9)


def test_labels(tmp_path):
    volume = ball() + 2 * ball(centre=(5, 5, 5), radius=3)
    nib.save(nib.Nifti1Image(volume.astype(np.int16), np.eye(4)), tmp_path / "two.nii")
    with pytest.raises(InputError, match=r"two.nii: has several labels 1, 2; choose one with --label"):
        read(tmp_path / "two.nii")
    assert enclosed_volume(*_pt(read(tmp_path / "two.nii", label=2))) == pytest.approx((volume == 2).sum())
    with pytest.raises(InputError, match="label 7 is absent; labels present are 1, 2"):
        read(tmp_path / "two.nii", label=7)
    nib.save(nib.Nifti1Image(np.zeros((4, 4, 4), np.uint8), np.eye(4)), tmp_path / "empty.nii")
    with pytest.raises(InputError, match="empty.nii: the label volume is empty"):
        read(tmp_path / "empty.nii")


def _pt(surface):
    return surface.points, surface.triangles


def test_components_largest_or_error():
    volume = np.maximum(ball(), ball(centre=(3, 3, 3), radius=2))
    big = ball().sum()
    small = int(volume.sum() - big)
    with pytest.raises(InputError, match=rf"has 2 separate components of {big}, {small} voxels"):
        label_surface(volume, np.eye(4), largest=False, name="scan.nii")
    kept = label_surface(volume, np.eye(4), largest=True)
    assert enclosed_volume(*_pt(kept)) == pytest.approx(big)


def test_cavity_is_filled():
    volume = ball() - ball(radius=3)
    surface = label_surface(volume, np.eye(4))
    assert enclosed_volume(*_pt(surface)) == pytest.approx(ball().sum())


@pytest.mark.parametrize("name, maker, message", [
    ("empty.nii.gz", lambda p: p.write_bytes(b""), "is empty"),
    ("garbage.nii.gz", lambda p: p.write_bytes(b"\x1f\x8b" + bytes(range(200))), "not a readable NIfTI"),
    ("garbage.nii", lambda p: p.write_bytes(bytes(range(256)) * 2), "not a readable NIfTI"),
    ("cut.nii.gz", lambda p: (nib.save(nib.Nifti1Image(ball(), np.eye(4)), p),
                              p.write_bytes(p.read_bytes()[:200])), "not a readable NIfTI"),
    ("flat.nii", lambda p: nib.save(nib.Nifti1Image(np.ones((4, 4, 1, 3), np.uint8), np.eye(4)), p),
     "expected a 3D label volume"),
    ("prob.nii", lambda p: nib.save(nib.Nifti1Image(np.full((4, 4, 4), 0.5, np.float32), np.eye(4)), p),
     "probability map"),
    ("bad.nrrd", lambda p: p.write_bytes(b"NRRD0004\ngarbage\n"), "not a readable NRRD"),
    ("bad.mha", lambda p: p.write_bytes(bytes(range(256))), "not a MetaImage header"),
    ("nodata.mha", lambda p: p.write_bytes(b"ObjectType = Image\nNDims = 3\n"), "no ElementDataFile"),
    ("noline.mha", lambda p: p.write_bytes(b"hello world\n"), "is not 'Key = Value'"),
    ("twod.mha", lambda p: p.write_bytes(b"NDims = 2\nElementDataFile = LOCAL\n"), "NDims = 2"),
    ("type.mha", lambda p: p.write_bytes(b"NDims = 3\nDimSize = 2 2 2\nElementType = MET_FOO\n"
                                         b"ElementDataFile = LOCAL\n"), "unsupported MetaImage ElementType"),
    ("short.mha", lambda p: p.write_bytes(write_metaimage(p, ball(), np.eye(4)).read_bytes()[:-10]), "truncated"),
    ("zcut.mha", lambda p: p.write_bytes(write_metaimage(p, ball(), np.eye(4), compressed=True).read_bytes()[:-10]),
     "corrupt or truncated"),
    ("noraw.mhd", lambda p: (write_metaimage(p, ball(), np.eye(4), local=False), p.with_suffix(".raw").unlink()),
     "does not exist"),
    ("volume.dcm", lambda p: p.write_bytes(b"DICM"), r"volume\.dcm: not a readable DICOM SEG"),
], ids=lambda v: v if isinstance(v, str) and v.count(".") == 1 and " " not in v else "")
def test_bad_volume_files(tmp_path, name, maker, message):
    path = tmp_path / name
    maker(path)
    with pytest.raises(InputError, match=message) as info:
        read(path)
    assert name in str(info.value) and "\n" not in str(info.value)


def test_real_bladder_mask():
    path = DATA / "bladder_ct_mask.nii.gz"
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    volume, affine = read_volume(path)
    voxels = int((volume == 1).sum())
    surface = read(path)
    voxel_volume = voxels * abs(np.linalg.det(affine[:3, :3]))
    assert voxel_volume / 1000 == pytest.approx(480, rel=0.02)  # the README's 480 mL
    assert enclosed_volume(*_pt(surface)) == pytest.approx(voxel_volume, rel=1e-9)
    assert 4000 < len(surface.points) < 7000
    lo, hi = surface.points.min(0), surface.points.max(0)
    index_lo = affine[:3, :3] @ np.argwhere(volume).min(0) + affine[:3, 3]
    index_hi = affine[:3, :3] @ np.argwhere(volume).max(0) + affine[:3, 3]
    np.testing.assert_allclose(lo, index_lo, atol=3.0)  # within a voxel of the mask's extent
    np.testing.assert_allclose(hi, index_hi, atol=3.0)


@pytest.mark.parametrize("spacing", [(0.8, 0.8, 4.0), (4.0, 0.8, 0.8)])
def test_thick_slices_are_interpolated(spacing):
    """A ball of radius 15 mm in slices 5 times thicker than the pixels: shape-based
    interpolation between the slices halves the staircase (0.58 mm RMS radius error
    from the mask's own marching cubes and smoothing, 0.27-0.28 mm with it)."""
    spacing = np.array(spacing)
    dims = np.ceil(44 / spacing).astype(int)
    centre = dims * spacing / 2 + np.array([0.3, -0.2, 0.7])
    index = np.stack(np.meshgrid(*[np.arange(d) for d in dims], indexing="ij"), axis=-1)
    mask = (np.linalg.norm(index * spacing - centre, axis=-1) < 15.0).astype(np.uint8)
    surface = label_surface(mask, np.diag([*spacing, 1.0]))
    assert len(np.unique(connected_components(surface.triangles, len(surface.points)))) == 1
    error = np.linalg.norm(surface.points - centre, axis=1) - 15.0
    assert np.sqrt(np.mean(error**2)) < 0.35
    assert enclosed_volume(*_pt(surface)) == pytest.approx(mask.sum() * spacing.prod(), rel=1e-6)


# ----------------------------------------------------------------------------- organs cut by the image's edge

def bent_tube_volume(voxel=0.8, length=60.0, both=True):
    """An elliptic tube (semi-axes 12 x 9 mm, bent sideways) running out of the image at z = 0
    and, if ``both``, at z = ``length`` (else it ends in a round cap inside): (volume, affine)."""
    x = np.arange(-20, 20, voxel) + voxel / 2
    z = np.arange(0, length + (0 if both else 14), voxel) + voxel / 2
    X, Y, Z = np.meshgrid(x, x, z, indexing="ij")
    centre = 4 * np.sin(Z / 20)
    tip = np.clip(Z - length, 0, None) if not both else 0.0
    inside = ((X - centre) / 12) ** 2 + (Y / 9) ** 2 + (tip / 9) ** 2 < 1
    affine = np.diag([voxel, voxel, voxel, 1.0])
    affine[:3, 3] = [x[0], x[0], z[0]]
    return inside.astype(np.uint8), affine


@pytest.mark.parametrize("both", [True, False])
def test_an_organ_cut_by_the_image_edge_is_left_open_on_the_edge_plane(both, caplog):
    from thickwall.mesh.topology import boundary_components
    volume, affine = bent_tube_volume(both=both)
    with caplog.at_level("WARNING"):
        surface = label_surface(volume, affine)
    assert "reaches the edge of the image" in caplog.text and "cut there" in caplog.text
    loops = boundary_components(surface.triangles, len(surface.points))
    assert len(loops) == (2 if both else 1)
    # each rim lies on the edge plane, half a voxel beyond the last slice's centres
    edges = sorted(float(surface.points[loop][:, 2].mean()) for loop in loops)
    assert edges == pytest.approx([0.0, 60.0][:len(loops)], abs=1e-9)
    assert all(np.ptp(surface.points[loop][:, 2]) < 1e-9 for loop in loops)
    # outward: away from the tube's axis at mid-length
    corners = surface.points[surface.triangles]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    centre = corners.mean(axis=1)
    middle = np.abs(centre[:, 2] - 30) < 5
    axis = np.stack([4 * np.sin(centre[:, 2] / 20), 0 * centre[:, 2], centre[:, 2]], axis=1)
    assert np.all(np.einsum("ij,ij->i", normal[middle], (centre - axis)[middle]) > 0)
    # the open rim is not the voxel staircase: smoothed within the plane, about the ellipse
    rim = surface.points[loops[0]]
    ellipse = ((rim[:, 0] - 4 * np.sin(rim[:, 2] / 20)) / 12) ** 2 + (rim[:, 1] / 9) ** 2
    assert np.all(np.abs(np.sqrt(ellipse) - 1) < 0.08)


@pytest.mark.slow
def test_a_segment_cut_by_the_image_edges_gets_an_open_wall_with_its_end_sets(tmp_path):
    import thickwall
    volume, affine = bent_tube_volume()
    nib.save(nib.Nifti1Image(volume, affine), tmp_path / "segment.nii.gz")
    built = thickwall.build(tmp_path / "segment.nii.gz", 2.5, 2)
    assert built.report["valid"] and built.report["fit"]["topology"] == "cylinder"
    assert built.report["path"]["used"] == "remesh"
    assert set(np.unique(built.wall.mesh.point_data["end"])) == {0, 1, 2}
    assert built.report["thickness_vs_target"]["share_within_10pct"] >= 0.95


def test_an_organ_that_only_touches_the_image_edge_stays_closed(caplog):
    """A ball (radius 15 mm) whose mask reaches the last slice over a few voxels (under 25 mm2)
    is not cut there: its surface stays closed."""
    from thickwall.mesh.topology import boundary_components
    voxel = 1.0
    x = np.arange(-20, 20, voxel) + voxel / 2
    z = np.arange(-20.7, 14.5, voxel) + voxel / 2          # the last slice centres at z = 14.8
    X, Y, Z = np.meshgrid(x, x, z, indexing="ij")
    volume = (X ** 2 + Y ** 2 + Z ** 2 < 15.0 ** 2).astype(np.uint8)
    touching = int(volume[:, :, -1].sum())
    assert 0 < touching < 25
    affine = np.diag([voxel, voxel, voxel, 1.0])
    affine[:3, 3] = [x[0], x[0], z[0]]
    with caplog.at_level("WARNING"):
        surface = label_surface(volume, affine)
    assert boundary_components(surface.triangles, len(surface.points)) == []
    assert "edge of the image" not in caplog.text
