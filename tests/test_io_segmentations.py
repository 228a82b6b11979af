"""Organs by name (3D Slicer .seg.nrrd, TotalSegmentator folders and multilabel NIfTI, DICOM SEG),
--scale, meshio's point-cloud PLY and decompression bombs; each file is written here, small."""

from __future__ import annotations

import gzip
from pathlib import Path

import meshio
import nibabel as nib
import nrrd
import numpy as np
import pytest

from thickwall import io
from thickwall.cli import main, parser
from thickwall.cli.common import read_prepared
from thickwall.errors import InputError
from thickwall.io.labels import check_voxel_budget, parse_label, totalsegmentator_classes
from thickwall.io.volumes import enclosed_volume
from thickwall.mesh import Cloud, LabelSurface, TriangleSurface

N = 24
SPACING = 2.0        # mm per voxel
RADIUS = 7.0         # voxels


def ball(centre=(11.5, 11.5, 11.5), radius=RADIUS, n=N) -> np.ndarray:
    grid = np.indices((n, n, n)).transpose(1, 2, 3, 0)
    return np.linalg.norm(grid - np.asarray(centre), axis=-1) <= radius


def run(argv) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as exit_:
        return int(exit_.code or 0)


def centre_and_radius(surface) -> tuple[np.ndarray, float]:
    centre = surface.points.mean(axis=0)
    return centre, float(np.linalg.norm(surface.points - centre, axis=1).mean())


AFFINE = np.diag([SPACING, SPACING, SPACING, 1.0])
BLADDER_CENTRE = np.array([11.5, 11.5, 11.5]) * SPACING   # world mm of the ball labelled urinary_bladder


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("segs")
    bladder = ball()
    colon = ball(centre=(5, 5, 18), radius=3)
    # TotalSegmentator-style folder: one mask per class, some empty
    seg = d / "case" / "segmentations"
    seg.mkdir(parents=True)
    for name, mask in (("urinary_bladder", bladder), ("colon", colon), ("liver", np.zeros_like(bladder))):
        nib.save(nib.Nifti1Image(mask.astype(np.uint8), AFFINE), seg / f"{name}.nii.gz")
    # its multilabel file: class map of the v2 'total' task (colon 20, urinary_bladder 21)
    multi = np.where(bladder, 21, np.where(colon, 20, 0)).astype(np.uint8)
    nib.save(nib.Nifti1Image(multi, AFFINE), d / "total_ml.nii.gz")
    # 3D Slicer .seg.nrrd: two layers, as Slicer stores segments that overlap
    tumour = ball(centre=(11.5, 11.5, 14), radius=3)                  # inside the bladder ball
    layers = np.stack([bladder.astype(np.uint8), 3 * tumour.astype(np.uint8)])
    header = {"space": "left-posterior-superior", "kinds": ["list", "domain", "domain", "domain"],
              "space directions": [[np.nan] * 3, [SPACING, 0, 0], [0, SPACING, 0], [0, 0, SPACING]],
              "space origin": [0.0, 0.0, 0.0],
              "Segment0_ID": "Segment_1", "Segment0_Name": "Urinary bladder", "Segment0_LabelValue": "1",
              "Segment0_Layer": "0", "Segment1_ID": "Segment_2", "Segment1_Name": "tumour",
              "Segment1_LabelValue": "3", "Segment1_Layer": "1"}
    nrrd.write(str(d / "case.seg.nrrd"), layers, header)
    return d


def test_class_map_is_totalsegmentators_v2_total_task():
    classes = totalsegmentator_classes()
    assert len(classes) == 117
    assert (classes[1], classes[20], classes[21], classes[92], classes[117]) == (
        "spleen", "colon", "urinary_bladder", "rib_left_1", "costal_cartilages")


def test_parse_label():
    assert parse_label(None) is None and parse_label("21") == 21 and parse_label(3) == 3
    assert parse_label(" urinary_bladder ") == "urinary_bladder"
    with pytest.raises(InputError, match="label value"):
        parse_label("-1")


@pytest.mark.parametrize("source", ["case", "case/segmentations", "total_ml.nii.gz", "case.seg.nrrd"])
def test_urinary_bladder_by_name(files, source):
    surface = io.read(files / source, label="urinary_bladder")
    assert isinstance(surface, LabelSurface)
    centre, radius = centre_and_radius(surface)
    assert np.allclose(centre, BLADDER_CENTRE, atol=0.3), centre
    assert abs(radius - RADIUS * SPACING) < 1.0, radius


def test_seg_nrrd_layers_and_values(files):
    path = files / "case.seg.nrrd"
    tumour = io.read(path, label="Tumour")                      # the second layer, value 3
    centre, radius = centre_and_radius(tumour)
    assert np.allclose(centre, np.array([11.5, 11.5, 14]) * SPACING, atol=0.3) and radius < 8
    by_value = io.read(path, label=3)
    assert np.allclose(by_value.points, tumour.points)
    with pytest.raises(InputError, match=r"'liver' is not in this file; names present are Urinary bladder, tumour"):
        io.read(path, label="liver")
    with pytest.raises(InputError, match=r"has several segments Urinary bladder, tumour; choose one with --label"):
        io.read(path)
    with pytest.raises(InputError, match="no segment has label value 7"):
        io.read(path, label=7)


def test_old_seg_nrrd_one_layer_per_segment(tmp_path):
    """3D Slicer before 4.11: one 0/1 layer per segment, no _Layer or _LabelValue fields."""
    bladder, colon = ball(), ball(centre=(5, 5, 18), radius=3)
    header = {"kinds": ["list", "domain", "domain", "domain"], "space": "left-posterior-superior",
              "space directions": [[np.nan] * 3, [SPACING, 0, 0], [0, SPACING, 0], [0, 0, SPACING]],
              "space origin": [0.0, 0.0, 0.0], "Segment0_Name": "colon", "Segment1_Name": "urinary_bladder"}
    nrrd.write(str(tmp_path / "old.seg.nrrd"), np.stack([colon, bladder]).astype(np.uint8), header)
    surface = io.read(tmp_path / "old.seg.nrrd", label="urinary_bladder")
    assert np.allclose(centre_and_radius(surface)[0], BLADDER_CENTRE, atol=0.3)


def test_folder_names(files):
    with pytest.raises(InputError, match=r"organ 'kidney_left' is not in this file; names present are colon, "
                                         r"liver, urinary_bladder"):
        io.read(files / "case", label="kidney_left")
    with pytest.raises(InputError, match="the label volume is empty"):
        io.read(files / "case", label="liver")
    with pytest.raises(InputError, match="takes --label by name"):
        io.read(files / "case", label=21)


def test_multilabel_nifti_names(files):
    colon = io.read(files / "total_ml.nii.gz", label="colon")
    assert np.allclose(centre_and_radius(colon)[0], np.array([5, 5, 18]) * SPACING, atol=0.5)
    assert np.allclose(io.read(files / "total_ml.nii.gz", label=21).points,
                       io.read(files / "total_ml.nii.gz", label="urinary_bladder").points)
    with pytest.raises(InputError, match=r"label 'liver' is empty in this file; names present are colon, "
                                         r"urinary_bladder"):
        io.read(files / "total_ml.nii.gz", label="liver")


def test_a_binary_mask_is_named_by_its_file(files):
    """TotalSegmentator's one-organ files hold 0 and 1: the class map (1 = spleen) does not apply."""
    path = files / "case" / "segmentations" / "urinary_bladder.nii.gz"
    surface = io.read(path, label="urinary_bladder")
    assert np.allclose(centre_and_radius(surface)[0], BLADDER_CENTRE, atol=0.3)
    with pytest.raises(InputError, match=r"label 'spleen' is not in this file; names present are urinary_bladder"):
        io.read(path, label="spleen")


def test_multilabel_nifti_label_table_wins(files, tmp_path):
    """TotalSegmentator's --ml files carry a CaretExtension label table: its names, not the class map."""
    volume = np.asarray(nib.load(files / "total_ml.nii.gz").dataobj)
    image = nib.Nifti1Image(np.where(volume == 21, 5, np.where(volume == 20, 9, 0)).astype(np.uint8), AFFINE)
    table = ('<?xml version="1.0" encoding="UTF-8"?> <CaretExtension> <VolumeInformation Index="0"> <LabelTable>\n'
             '<Label Key="5" Red="1" Green="0" Blue="0" Alpha="1"><![CDATA[urinary_bladder]]></Label>\n'
             '<Label Key="9" Red="0" Green="1" Blue="0" Alpha="1"><![CDATA[colon]]></Label>\n'
             '</LabelTable> </VolumeInformation></CaretExtension>')
    image.header.extensions.append(nib.nifti1.Nifti1Extension(0, table.encode()))
    nib.save(image, tmp_path / "own_names.nii.gz")
    surface = io.read(tmp_path / "own_names.nii.gz", label="urinary_bladder")
    assert np.allclose(centre_and_radius(surface)[0], BLADDER_CENTRE, atol=0.3)
    with pytest.raises(InputError, match=r"label 'spleen' is not in this file; names present are urinary_bladder, "
                                         r"colon"):
        io.read(tmp_path / "own_names.nii.gz", label="spleen")


def test_dicom_seg(tmp_path):
    hd = pytest.importorskip("highdicom")
    from pydicom.sr.codedict import codes
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    study, series, frame = generate_uid(), generate_uid(), generate_uid()
    images = []
    for k in range(16):
        ds = Dataset()
        ds.file_meta = FileMetaDataset()
        ds.file_meta.MediaStorageSOPClassUID, ds.file_meta.TransferSyntaxUID = CTImageStorage, ExplicitVRLittleEndian
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, generate_uid()
        ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID
        ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study, series, frame
        ds.Modality, ds.PatientName, ds.PatientID = "CT", "Phantom^Ball", "1"
        ds.PatientBirthDate, ds.PatientSex = "", "O"
        ds.StudyDate, ds.StudyTime, ds.AccessionNumber, ds.ReferringPhysicianName = "20260101", "000000", "", ""
        ds.StudyID, ds.SeriesNumber, ds.InstanceNumber, ds.Manufacturer = "1", 1, k + 1, "thickwall"
        ds.ImagePositionPatient, ds.ImageOrientationPatient = [0.0, 0.0, k * SPACING], [1, 0, 0, 0, 1, 0]
        ds.PixelSpacing, ds.SliceThickness, ds.Rows, ds.Columns = [SPACING, SPACING], SPACING, N, N
        ds.SamplesPerPixel, ds.PhotometricInterpretation, ds.PixelRepresentation = 1, "MONOCHROME2", 1
        ds.BitsAllocated, ds.BitsStored, ds.HighBit = 16, 16, 15
        ds.PixelData = np.zeros((N, N), np.int16).tobytes()
        images.append(ds)
    mask = ball(centre=(7.5, 11.5, 11.5), radius=6, n=N)[:16]          # (slices, rows, columns)
    algorithm = hd.AlgorithmIdentificationSequence(name="test", version="1", family=codes.DCM.ArtificialIntelligence)
    description = hd.seg.SegmentDescription(
        segment_number=1, segment_label="urinary_bladder", segmented_property_category=codes.SCT.Organ,
        segmented_property_type=codes.SCT.Bladder, algorithm_type=hd.seg.SegmentAlgorithmTypeValues.AUTOMATIC,
        algorithm_identification=algorithm)
    seg = hd.seg.Segmentation(
        source_images=images, pixel_array=mask.astype(np.uint8),
        segmentation_type=hd.seg.SegmentationTypeValues.BINARY, segment_descriptions=[description],
        series_instance_uid=generate_uid(), series_number=2, sop_instance_uid=generate_uid(), instance_number=1,
        manufacturer="thickwall", manufacturer_model_name="test", software_versions="0", device_serial_number="0")
    seg.save_as(tmp_path / "ball.dcm")
    surface = io.read(tmp_path / "ball.dcm", label="urinary_bladder")
    centre, radius = centre_and_radius(surface)
    # LPS: x along the columns, y along the rows, z along the slices
    assert np.allclose(centre, [11.5 * SPACING, 11.5 * SPACING, 7.5 * SPACING], atol=0.3), centre
    assert abs(radius - 6 * SPACING) < 1.0
    with pytest.raises(InputError, match="segment 'colon' is not in this file; names present are urinary_bladder"):
        io.read(tmp_path / "ball.dcm", label="colon")


# ----------------------------------------------------------------------------- decompression bombs

def _nifti_bomb(path: Path) -> None:
    """A valid small NIfTI whose header then claims 30000^3 voxels (27 TB), gzipped to a few hundred bytes."""
    nib.save(nib.Nifti1Image(np.zeros((2, 2, 2), np.uint8), np.eye(4)), path.with_suffix(""))
    raw = bytearray(path.with_suffix("").read_bytes())
    raw[40:48] = np.array([3, 30000, 30000, 30000], dtype="<i2").tobytes()
    path.write_bytes(gzip.compress(bytes(raw)))


def _nrrd_bomb(path: Path) -> None:
    path.write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 100000 100000 100000\nencoding: gzip\n\n"
                     + gzip.compress(b"\0" * 1000))


def _mha_bomb(path: Path) -> None:
    import zlib
    path.write_bytes(b"ObjectType = Image\nNDims = 3\nDimSize = 50000 50000 50000\nElementType = MET_UCHAR\n"
                     b"CompressedData = True\nElementDataFile = LOCAL\n" + zlib.compress(b"\0" * 1000))


@pytest.mark.parametrize("name, make", [("bomb.nii.gz", _nifti_bomb), ("bomb.nrrd", _nrrd_bomb),
                                        ("bomb.mha", _mha_bomb)])
def test_decompression_bomb_refused_before_reading(tmp_path, capsys, name, make):
    make(tmp_path / name)
    assert (tmp_path / name).stat().st_size < 10_000
    out = tmp_path / "out"
    capsys.readouterr()
    assert run(["fit", tmp_path / name, "-o", out, "-q"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("thickwall: error:") and "refused before reading it" in err[0], err
    assert not out.exists()


def test_voxel_budget(monkeypatch):
    check_voxel_budget("x", (100, 100, 100), 1, available=100**3 * 13)
    with pytest.raises(InputError, match=r"declares 100 x 100 x 100 voxels"):
        check_voxel_budget("x", (100, 100, 100), 2, available=100**3 * 13)
    # a worker's address-space cap (a batch's memory per job) is the budget when it is smaller
    import resource
    monkeypatch.setattr(resource, "getrlimit", lambda which: (2**30, resource.RLIM_INFINITY))
    with pytest.raises(InputError, match=r"\(1 GiB available\)"):
        check_voxel_budget("x", (500, 500, 500), 1)


# ----------------------------------------------------------------------------- --scale and PLY clouds

def _sphere(radius=10.0):
    from thickwall import phantoms
    v, f = phantoms._icosphere(2)
    return v * radius, f


def test_scale_surfaces_clouds_and_volumes(tmp_path, files):
    v, f = _sphere()
    meshio.write_points_cells(tmp_path / "s.stl", v, [("triangle", f)])
    base = io.read(tmp_path / "s.stl")
    for scale, factors in (("2", [2, 2, 2]), ("0.8,0.8,1", [0.8, 0.8, 1]), ("-1,1,1", [-1, 1, 1]),
                           ((1, -2, -3), [1, -2, -3]), ("-1000", [-1000] * 3)):
        scaled = io.read(tmp_path / "s.stl", scale=scale)
        assert np.allclose(np.sort(scaled.points, axis=0), np.sort(base.points * factors, axis=0))
        # outward stays outward, mirrors included
        assert enclosed_volume(scaled.points, scaled.triangles) > 0, scale
    normals = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.savetxt(tmp_path / "c.xyz", np.c_[v, normals])
    cloud = io.read(tmp_path / "c.xyz", scale="-1,2,1")
    assert np.allclose(cloud.points, v * [-1, 2, 1])
    assert np.all(np.einsum("ij,ij->i", cloud.normals, cloud.points) > 0)           # still outward
    big = io.read(files / "total_ml.nii.gz", label="urinary_bladder", scale="1,1,2")
    small = io.read(files / "total_ml.nii.gz", label="urinary_bladder")
    assert np.allclose(np.ptp(big.points, axis=0) / np.ptp(small.points, axis=0), [1, 1, 2], rtol=0.02)
    assert np.allclose(centre_and_radius(big)[0], BLADDER_CENTRE * [1, 1, 2], atol=0.3)
    mirrored = io.read(files / "case.seg.nrrd", label="urinary_bladder", scale="-1,1,1")
    assert enclosed_volume(mirrored.points, mirrored.triangles) > 0
    assert np.allclose(centre_and_radius(mirrored)[0], BLADDER_CENTRE * [-1, 1, 1], atol=0.3)


@pytest.mark.parametrize("text, words", [("0", "finite and non-zero"), ("1,2", "1 or 3 factors"),
                                         ("nan", "finite and non-zero"), ("a", "must be S or SX,SY,SZ"),
                                         ("1,1,inf", "finite and non-zero")])
def test_bad_scale_refused(tmp_path, capsys, text, words):
    v, f = _sphere()
    meshio.write_points_cells(tmp_path / "s.stl", v, [("triangle", f)])
    out = tmp_path / "out"
    capsys.readouterr()
    assert run(["fit", tmp_path / "s.stl", "-o", out, "-q", f"--scale={text}"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and words in err[0], err
    assert not out.exists()


def test_meshio_point_cloud_ply_is_a_cloud(tmp_path):
    points = np.random.default_rng(0).normal(size=(600, 3)) * 20
    meshio.write_points_cells(tmp_path / "pc.ply", points, [("vertex", np.arange(600)[:, None])])
    cloud = io.read(tmp_path / "pc.ply")
    assert isinstance(cloud, Cloud) and np.allclose(cloud.points, points)
    v, f = _sphere()
    meshio.write_points_cells(tmp_path / "mesh.ply", v, [("triangle", f)])
    assert isinstance(io.read(tmp_path / "mesh.ply"), TriangleSurface)


# ----------------------------------------------------------------------------- command line

def test_cli_label_by_name(files, tmp_path):
    out = tmp_path / "fit"
    assert run(["fit", files / "case", "--label", "urinary_bladder", "-o", out, "--spacing", "5", "-q"]) == 0
    outer = meshio.read(out / "outer.vtu").points
    # every outer node on the bladder's ball (the colon's and the tumour's are elsewhere)
    distance = np.linalg.norm(outer - BLADDER_CENTRE, axis=1)
    assert np.all(np.abs(distance - RADIUS * SPACING) < 1.5), (distance.min(), distance.max())


@pytest.mark.parametrize("source", ["case", "total_ml.nii.gz", "case.seg.nrrd"])
def test_cli_input_options_reach_the_reader(files, source):
    """--label NAME and --scale as the command line parses them, up to the points to fit (no fit: see above)."""
    args = parser().parse_args(["fit", str(files / source), "--label", "urinary_bladder", "--scale", "1,1,2",
                                "-o", "unused"])
    prepared = read_prepared(args)
    assert prepared.topology == "sphere"
    assert np.allclose(prepared.points.mean(axis=0), BLADDER_CENTRE * [1, 1, 2], atol=0.5)


def test_cli_unknown_name_lists_names(files, tmp_path, capsys):
    out = tmp_path / "fit"
    capsys.readouterr()
    assert run(["fit", files / "case", "--label", "bladder", "-o", out, "-q"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "names present are colon, liver, urinary_bladder" in err[0], err
    assert not out.exists()
