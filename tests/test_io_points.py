"""Point-cloud readers: text, .npy and vertex-only PLY, and their error messages."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from thickwall.errors import InputError
from thickwall.io import read
from thickwall.io.points import read_ply_points, read_text_points
from thickwall.mesh import Cloud

PTS = np.array([[0.0, 0.0, 0.0], [1.5, -2.0, 3.25], [10.0, 20.0, 30.0], [-1e-3, 4e2, 7.0]])
NRM = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.0, 3.0, 4.0], [0.0, -1.0, 0.0]])


def test_xyz_whitespace(tmp_path):
    path = tmp_path / "cloud.xyz"
    path.write_text("\n".join(" ".join(f"{v:.17g}" for v in p) + "\t" for p in PTS))
    cloud = read(path)
    assert isinstance(cloud, Cloud) and cloud.normals is None
    np.testing.assert_allclose(cloud.points, PTS)


def test_csv_header_comments_blank_lines(tmp_path):
    path = tmp_path / "CLOUD.CSV"  # extensions are case-insensitive
    rows = "\n".join(",".join(repr(v) for v in p.tolist()) for p in PTS)
    path.write_text("# exported by a segmentation tool\n\nx,y,z\n" + rows + "\n\n# end\n")
    np.testing.assert_allclose(read(path).points, PTS)


@pytest.mark.parametrize("separator, header", [(" ", ""), ("\t", ""), (",", ""), (";", ""), (", ", ""),
                                               (",", "x,y,z\n"), (" ", "x y z\n"), (";", "# a\n\n")])
def test_the_compiled_reader_and_the_line_reader_agree(tmp_path, separator, header):
    """numpy's reader takes what it can (one separator, no header), the line-by-line reader the
    rest: the same values, bit for bit, whichever reads the file."""
    from thickwall.io.points import _parsed_rows

    rng = np.random.default_rng(7)
    data = np.round(rng.normal(scale=50.0, size=(500, 3)), rng.integers(0, 17))
    text = header + "\n".join(separator.join(repr(v) for v in row) for row in data.tolist()) + "\n"
    path = tmp_path / "cloud.txt"
    path.write_text(text)
    np.testing.assert_array_equal(read_text_points(path).points, data)
    assert (_parsed_rows(text, (3, 6)) is None) == bool(header.strip("#\n a"))
    assert _parsed_rows("1 2 3\n1,2,3\n", (3,)) is None and _parsed_rows("1 2\n", (3,)) is None


def test_txt_six_columns_gives_unit_normals(tmp_path):
    path = tmp_path / "cloud.txt"
    path.write_text("\n".join(" ".join(map(repr, np.r_[p, n].tolist())) for p, n in zip(PTS, NRM, strict=True)))
    cloud = read(path)
    np.testing.assert_allclose(cloud.points, PTS)
    np.testing.assert_allclose(cloud.normals, NRM / np.linalg.norm(NRM, axis=1)[:, None])


@pytest.mark.parametrize("shape_cols", [3, 6])
def test_npy(tmp_path, shape_cols):
    data = np.column_stack([PTS, NRM])[:, :shape_cols]
    np.save(tmp_path / "cloud.npy", data.astype(np.float32))
    cloud = read(tmp_path / "cloud.npy")
    np.testing.assert_allclose(cloud.points, PTS, rtol=1e-6)
    assert (cloud.normals is not None) == (shape_cols == 6)


def test_ply_ascii_vertices_only(tmp_path):
    path = tmp_path / "cloud.ply"
    header = f"ply\nformat ascii 1.0\ncomment test\nelement vertex {len(PTS)}\n" \
             "property float x\nproperty float y\nproperty float z\nelement face 0\n" \
             "property list uchar int vertex_indices\nend_header\n"
    path.write_text(header + "\n".join(" ".join(map(repr, p.tolist())) for p in PTS) + "\n")
    cloud = read(path)
    assert isinstance(cloud, Cloud)
    np.testing.assert_allclose(cloud.points, PTS, rtol=1e-6)


@pytest.mark.parametrize("endian", ["<", ">"])
def test_ply_binary_vertices_with_normals(tmp_path, endian):
    name = "binary_little_endian" if endian == "<" else "binary_big_endian"
    path = tmp_path / "cloud.ply"
    header = (f"ply\nformat {name} 1.0\nelement vertex {len(PTS)}\nproperty double x\n"
              "property double y\nproperty double z\nproperty float nx\nproperty float ny\n"
              "property float nz\nproperty uchar red\nend_header\n").encode()
    body = b"".join(struct.pack(endian + "3d3fB", *p, *n, 200) for p, n in zip(PTS, NRM, strict=True))
    path.write_bytes(header + body)
    cloud = read_ply_points(path)
    np.testing.assert_allclose(cloud.points, PTS)
    np.testing.assert_allclose(cloud.normals, NRM / np.linalg.norm(NRM, axis=1)[:, None], rtol=1e-6)


@pytest.mark.parametrize("name, content, message", [
    ("empty.xyz", "", "is empty"),
    ("only_comments.xyz", "# nothing\n\n", "found none"),
    ("two_cols.xyz", "1 2\n3 4\n", "has 2 columns"),
    ("mixed.csv", "1,2,3\n1,2,3,0,0,1\n", "earlier lines have 3"),
    ("words.txt", "1 2 3\n4 five 6\n", "line 2 is not a row of numbers"),
    ("nan.xyz", "1 2 3\nnan 0 0\n", "NaN or infinite"),
    ("inf.csv", "x,y,z\n1,2,inf\n", "NaN or infinite"),
    ("zero_normal.txt", "0 0 0 0 0 0\n", "zero vectors"),
])
def test_bad_text_files(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(InputError, match=message) as info:
        read(path)
    assert name in str(info.value)


def test_binary_garbage_as_text(tmp_path):
    path = tmp_path / "garbage.xyz"
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match="garbage.xyz"):
        read_text_points(path)


@pytest.mark.parametrize("maker, message", [
    (lambda p: np.save(p, np.zeros((5, 4))), r"\(n, 3\) or \(n, 6\)"),
    (lambda p: np.save(p, np.zeros(6)), r"got shape \(6,\)"),
    (lambda p: np.save(p, np.zeros((0, 3))), "got shape"),
    (lambda p: np.save(p, np.array([[1.0, np.nan, 2.0]])), "NaN or infinite"),
    (lambda p: np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True), "not a readable .npy"),
    (lambda p: np.save(p, np.array([["a", "b", "c"]])), "numeric .npy"),
    (lambda p: p.write_bytes(b"\x93NUMPY garbage garbage"), "not a readable .npy"),
])
def test_bad_npy(tmp_path, maker, message):
    path = tmp_path / "bad.npy"
    maker(path)
    with pytest.raises(InputError, match=message):
        read(path)


def test_truncated_npy(tmp_path):
    path = tmp_path / "cut.npy"
    np.save(path, np.ones((100, 3)))
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(InputError, match=r"cut.npy: the .npy data is truncated \(2300 of 2400 bytes for an array "
                                         r"of shape \(100, 3\)\)"):
        read(path)


def test_bad_ply(tmp_path):
    path = tmp_path / "bad.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                    "property float z\nend_header\n0 0 0\n1 1 1\n")
    with pytest.raises(InputError, match="truncated"):
        read(path)
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\n"
                     b"property float y\nproperty float z\nend_header\n" + b"\0" * 50)
    with pytest.raises(InputError, match="truncated"):
        read(path)
    path.write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
    with pytest.raises(InputError, match="x, y, z"):
        read(path)
    path.write_text("solid not a ply\n")
    with pytest.raises(InputError, match="does not start with 'ply'"):
        read(path)
    path.write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty quaternion x\nend_header\n")
    with pytest.raises(InputError, match="bad PLY header line"):
        read(path)


def test_missing_unknown_and_directory(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read(tmp_path / "absent.xyz")
    with pytest.raises(InputError, match=r"unknown file type '\.dat'.*\.xyz.*\.nii\.gz"):
        read(tmp_path / "points.dat")
    with pytest.raises(InputError, match="no extension"):
        read(tmp_path / "points")
    (tmp_path / "dir.xyz").mkdir()
    with pytest.raises(InputError, match="not a regular file"):
        read(tmp_path / "dir.xyz")


def test_label_only_for_volumes(tmp_path):
    path = tmp_path / "cloud.xyz"
    path.write_text("0 0 0\n")
    with pytest.raises(InputError, match="label can only be chosen for label volumes"):
        read(path, label=2)
