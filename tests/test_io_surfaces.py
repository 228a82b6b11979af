"""Surface readers: STL, PLY, OBJ, OFF, VTP/VTU (meshio) and legacy VTK POLYDATA."""

from __future__ import annotations

import struct
from pathlib import Path

import meshio
import numpy as np
import pytest

from thickwall.errors import InputError
from thickwall.io import read
from thickwall.io.surfaces import read_ply_surface, triangulate
from thickwall.io.volumes import enclosed_volume
from thickwall.mesh import TriangleSurface

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

# Unit cube, quads counter-clockwise seen from outside.
CUBE_P = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                   [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
CUBE_Q = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4],
                   [2, 3, 7, 6], [0, 4, 7, 3], [1, 2, 6, 5]])
CUBE_T = triangulate(CUBE_Q)


def check_cube(surface, n_points=8):
    assert isinstance(surface, TriangleSurface)
    assert surface.points.shape == (n_points, 3) and surface.triangles.shape == (12, 3)
    assert enclosed_volume(surface.points, surface.triangles) == pytest.approx(1.0)
    np.testing.assert_allclose(surface.points.min(0), 0)
    np.testing.assert_allclose(surface.points.max(0), 1)


def test_triangulate_fan_and_mixed():
    np.testing.assert_array_equal(triangulate(np.array([[0, 1, 2, 3, 4]])), [[0, 1, 2], [0, 2, 3], [0, 3, 4]])
    assert len(triangulate([[0, 1, 2], [3, 4, 5, 6], [7, 8]])) == 3


def _ascii_stl(tris):
    facets = "".join("facet normal 0 0 0\n outer loop\n" + "".join(f"  vertex {x} {y} {z}\n" for x, y, z in t)
                     + " endloop\nendfacet\n" for t in tris)
    return "solid cube\n" + facets + "endsolid cube\n"


def test_stl_ascii_and_binary_merge_vertices(tmp_path):
    tris = CUBE_P[CUBE_T]
    (tmp_path / "a.stl").write_text(_ascii_stl(tris))
    check_cube(read(tmp_path / "a.stl"))
    body = b"".join(struct.pack("<12fH", 0, 0, 0, *t.ravel(), 0) for t in tris)
    (tmp_path / "b.STL").write_bytes(b"solid but binary".ljust(80, b" ") + struct.pack("<I", len(tris)) + body)
    check_cube(read(tmp_path / "b.STL"))


def test_ply_ascii_quads_and_binary_mixed(tmp_path):
    head = "ply\nformat ascii 1.0\nelement vertex 9\nproperty float x\nproperty float y\nproperty float z\n" \
           "element face 6\nproperty list uchar int vertex_indices\nend_header\n"
    pts = np.vstack([CUBE_P, [5, 5, 5]])  # an unreferenced vertex, dropped
    text = head + "".join(f"{x} {y} {z}\n" for x, y, z in pts) + "".join("4 " + " ".join(map(str, q)) + "\n"
                                                                           for q in CUBE_Q)
    (tmp_path / "a.ply").write_text(text)
    check_cube(read(tmp_path / "a.ply"))
    faces = [list(q) for q in CUBE_Q[:5]] + [[1, 2, 6], [1, 6, 5]]  # quads and triangles mixed
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty double x\nproperty double y\n"
            f"property double z\nelement face {len(faces)}\nproperty uchar flags\n"
            "property list uchar uint vertex_indices\nend_header\n").encode()
    body = b"".join(struct.pack("<3d", *p) for p in CUBE_P)
    body += b"".join(struct.pack(f"<BB{len(f)}I", 7, len(f), *f) for f in faces)
    (tmp_path / "b.ply").write_bytes(head + body)
    check_cube(read(tmp_path / "b.ply"))
    (tmp_path / "c.ply").write_bytes(head + body[:-10])
    with pytest.raises(InputError, match="c.ply: the PLY data is truncated"):
        read(tmp_path / "c.ply")


def test_ply_without_faces_is_not_a_surface(tmp_path):
    path = tmp_path / "v.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                    "property float z\nend_header\n0 0 0\n")
    with pytest.raises(InputError, match="vertices only"):
        read_ply_surface(path)


def test_obj_quads_slashes_negative_indices(tmp_path):
    lines = ["# cube", "o cube", "mtllib none.mtl"] + [f"v {x} {y} {z}" for x, y, z in CUBE_P] + ["vn 0 0 1"]
    lines += ["f " + " ".join(f"{i + 1}/1/1" for i in q) for q in CUBE_Q[:5]]
    lines += ["f " + " ".join(str(i - 8) for i in CUBE_Q[5])]  # relative (negative) indices
    (tmp_path / "a.obj").write_text("\n".join(lines) + "\n")
    check_cube(read(tmp_path / "a.obj"))


def test_off_polygons_and_comments(tmp_path):
    text = "OFF\n# a cube\n8 6 12\n" + "".join(f"{x} {y} {z}\n" for x, y, z in CUBE_P)
    text += "".join("4 " + " ".join(map(str, q)) + "  # quad\n" for q in CUBE_Q)
    (tmp_path / "a.off").write_text(text)
    check_cube(read(tmp_path / "a.off"))
    (tmp_path / "b.off").write_text(text[:-30])
    with pytest.raises(InputError, match="b.off: the OFF data is truncated"):
        read(tmp_path / "b.off")


@pytest.mark.parametrize("binary", [False, True])
def test_vtu_with_meshio(tmp_path, binary):
    path = tmp_path / "a.vtu"
    meshio.write(path, meshio.Mesh(CUBE_P, [("quad", CUBE_Q[:3]), ("triangle", triangulate(CUBE_Q[3:]))]),
                 binary=binary)
    check_cube(read(path))


def _vtp(encoding: str) -> str:
    """A VTP cube: ascii, base64 'binary' (UInt64 headers, zlib) or appended raw data."""
    import base64
    import zlib

    arrays = [("Points", None, CUBE_P.astype("<f4"), 3),
              ("Polys", "connectivity", CUBE_Q[:4].ravel(), 1), ("Polys", "offsets", np.arange(4, 17, 4), 1),
              ("Strips", "connectivity", CUBE_Q[4:, [0, 1, 3, 2]].ravel(), 1),
              ("Strips", "offsets", np.array([4, 8]), 1)]
    attrs = ' compressor="vtkZLibDataCompressor" header_type="UInt64"' if encoding == "binary" else ""
    xml, appended, sections = [], b"", {}
    for section, name, data, comps in arrays:
        data = np.asarray(data, dtype="<f4" if section == "Points" else "<i8")
        kind = "Float32" if section == "Points" else "Int64"
        head = f'<DataArray type="{kind}" NumberOfComponents="{comps}"' + (f' Name="{name}"' if name else "")
        if encoding == "ascii":
            body = head + ' format="ascii">' + " ".join(map(str, data.ravel().tolist())) + "</DataArray>"
        elif encoding == "binary":
            packed = zlib.compress(data.tobytes())
            header = np.array([1, data.nbytes, data.nbytes, len(packed)], "<u8").tobytes()
            body = head + ' format="binary">' + base64.b64encode(header).decode() + base64.b64encode(packed).decode()
            body += "</DataArray>"
        else:
            body = head + f' format="appended" offset="{len(appended)}"/>'
            appended += np.array([data.nbytes], "<u4").tobytes() + data.tobytes()
        sections.setdefault(section, []).append(body)
    xml = "".join(f"<{k}>{''.join(v)}</{k}>" for k, v in sections.items())
    out = (f'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian"{attrs}>'
           f'<PolyData><Piece NumberOfPoints="8" NumberOfPolys="4" NumberOfStrips="2">{xml}</Piece></PolyData>')
    if encoding == "appended":
        return out, '<AppendedData encoding="raw">_', appended, "</AppendedData></VTKFile>"
    return out + "</VTKFile>"


@pytest.mark.parametrize("encoding", ["ascii", "binary", "appended"])
def test_vtp(tmp_path, encoding):
    path = tmp_path / "a.vtp"
    content = _vtp(encoding)
    if encoding == "appended":
        head, tag, blob, tail = content
        path.write_bytes(head.encode() + tag.encode() + blob + b"\n" + tail.encode())
    else:
        path.write_text(content)
    check_cube(read(path))


def _legacy(binary: bool, modern: bool, strips: bool = False) -> bytes:
    """A legacy VTK POLYDATA file of the cube: quads (or strips), classic or 5.1 layout."""
    out = [b"# vtk DataFile Version " + (b"5.1" if modern else b"3.0"), b"cube",
           b"BINARY" if binary else b"ASCII", b"DATASET POLYDATA", b"POINTS 8 float"]
    blob = b""

    def add(line, values, dtype):
        nonlocal blob
        values = np.asarray(values)
        data = values.astype(">" + dtype).tobytes() if binary else " ".join(map(str, values.ravel().tolist())).encode()
        blob += line + b"\n" + data + b"\n"

    add(b"\n".join(out), CUBE_P.ravel(), "f4")
    if modern:
        blob += b"METADATA\nINFORMATION 0\n\n"
    cells = [list(s) for s in ([[0, 3, 1, 2], [4, 5, 7, 6]] if strips else CUBE_Q)]  # strips: 2 faces
    key = b"TRIANGLE_STRIPS" if strips else b"POLYGONS"
    if modern:
        offsets = np.cumsum([0] + [len(c) for c in cells])
        blob += key + f" {len(offsets)} {offsets[-1]}\n".encode()
        add(b"OFFSETS vtktypeint64", offsets, "i8")
        add(b"CONNECTIVITY vtktypeint64", np.concatenate(cells), "i8")
    else:
        flat = np.concatenate([[len(c)] + c for c in cells])
        add(key + f" {len(cells)} {len(flat)}".encode(), flat, "i4")
    blob += b"POINT_DATA 8\nSCALARS s float 1\nLOOKUP_TABLE default\n" + (b"0 " * 8 if not binary else b"\0" * 32)
    return blob


@pytest.mark.parametrize("binary", [False, True])
@pytest.mark.parametrize("modern", [False, True])
def test_legacy_vtk_polydata(tmp_path, binary, modern):
    path = tmp_path / "cube.vtk"
    path.write_bytes(_legacy(binary, modern))
    check_cube(read(path))
    path.write_bytes(_legacy(binary, modern, strips=True))
    strip = read(path)
    assert strip.triangles.shape == (4, 3)
    p = strip.points[strip.triangles]
    normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    np.testing.assert_allclose(normals[:, 2], [-1, -1, 1, 1])  # bottom down, top up: one orientation per strip


@pytest.mark.parametrize("modern", [False, True])
def test_the_vtk_format_layer_walks_a_legacy_polydata_on_its_own(tmp_path, modern):
    from thickwall.io import point_data, surfaces, vtk_formats

    path = tmp_path / "cube.vtk"
    path.write_bytes(_legacy(True, modern))
    cur, dataset = vtk_formats.legacy_vtk_cursor(path)
    assert dataset == "POLYDATA" and cur.binary
    words = cur.line()
    assert words[0] == b"POINTS"
    np.testing.assert_allclose(cur.values(24, vtk_formats.VTK_TYPES[words[2].decode()]).reshape(-1, 3), CUBE_P)
    while (words := cur.line())[0] not in vtk_formats.CELL_KEYS:   # METADATA blocks of VTK 5.1
        pass
    np.testing.assert_array_equal(vtk_formats.vtk_cells(cur, words), CUBE_Q)
    # the surface and point-data readers share it; the names still import from io.surfaces
    assert surfaces.legacy_vtk_cursor is vtk_formats.legacy_vtk_cursor is point_data.legacy_vtk_cursor
    assert all(hasattr(surfaces, name) for name in surfaces.__all__)


def test_mixed_polygons_ascii_ply_and_legacy_vtk(tmp_path):
    faces = [list(q) for q in CUBE_Q[:5]] + [[1, 2, 6], [1, 6, 5]]
    points = "".join(f"{x} {y} {z}\n" for x, y, z in CUBE_P)
    polys = "".join(f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in faces)
    (tmp_path / "a.ply").write_text("ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\n"
                                    "property float z\nelement face 7\nproperty list uchar int vertex_indices\n"
                                    "end_header\n" + points + polys)
    check_cube(read(tmp_path / "a.ply"))
    head = "# vtk DataFile Version 3.0\ncube\nASCII\nDATASET POLYDATA\nPOINTS 8 double\n" + points
    size = sum(len(f) + 1 for f in faces)
    (tmp_path / "a.vtk").write_text(head + f"LINES 1 3\n2 0 1\nPOLYGONS {len(faces)} {size}\n" + polys)
    check_cube(read(tmp_path / "a.vtk"))
    offsets = np.cumsum([0] + [len(f) for f in faces])
    modern = head.replace("3.0", "5.1") + f"POLYGONS {len(offsets)} {offsets[-1]}\nOFFSETS vtktypeint64\n"
    modern += " ".join(map(str, offsets)) + "\nCONNECTIVITY vtktypeint64\n" + " ".join(str(i) for f in faces for i in f)
    (tmp_path / "b.vtk").write_text(modern + "\n")
    check_cube(read(tmp_path / "b.vtk"))


def test_legacy_vtk_unstructured_grid_goes_to_meshio(tmp_path):
    path = tmp_path / "grid.vtk"
    meshio.write(path, meshio.Mesh(CUBE_P, [("quad", CUBE_Q)]), file_format="vtk", binary=False)
    check_cube(read(path))


@pytest.mark.parametrize("name, content, message", [
    ("empty.stl", b"", "is empty"),
    ("garbage.stl", bytes(range(256)) * 3, "could not be read as a .stl surface"),
    ("empty_solid.stl", b"solid x\nendsolid x\n", "found none"),
    ("garbage.obj", b"v 1 2 three\n", "line 1 is not valid OBJ"),
    ("noverts.obj", b"# nothing\n", "found none"),
    ("outside.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "outside 0..2"),
    ("nan.off", b"OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n", "NaN or infinite"),
    ("bad.off", b"NOFF?\n", "does not start with 'OFF'"),
    ("bad.vtk", b"hello\n", "not a legacy VTK file"),
    ("image.vtk", b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET STRUCTURED_POINTS\n", "expected DATASET POLYDATA"),
    ("short.vtk", b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 8 float\n0 0 0 1\n", "truncated"),
    ("count.vtk", b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\n"
                  b"POLYGONS 1 5\n3 0 1 2 7\n", "do not add up"),
    ("word.vtk", b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 1 float\n0 0 x\n", "not numeric"),
    ("nopoly.vtk", b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 1 float\n0 0 0\n", "found none"),
    ("bad.vtp", b"<VTKFile>broken", "could not be read as a .vtp surface"),
    ("grid.vtp", b'<VTKFile type="ImageData"></VTKFile>', "expected a VTKFile of type PolyData"),
], ids=lambda v: v if isinstance(v, str) and "." in v else "")
def test_bad_surface_files(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(InputError, match=message) as info:
        read(path)
    assert name in str(info.value) and "\n" not in str(info.value)


def test_truncated_binary_stl_and_vtk(tmp_path):
    tris = CUBE_P[CUBE_T]
    body = b"".join(struct.pack("<12fH", 0, 0, 0, *t.ravel(), 0) for t in tris)
    (tmp_path / "cut.stl").write_bytes(b"\0" * 80 + struct.pack("<I", len(tris)) + body[:-25])
    with pytest.raises(InputError, match="cut.stl"):
        read(tmp_path / "cut.stl")
    (tmp_path / "cut.vtk").write_bytes(_legacy(True, False)[:200])
    with pytest.raises(InputError, match="cut.vtk: .*truncated"):
        read(tmp_path / "cut.vtk")


def test_real_colon_segment():
    path = DATA / "colon_segment_open.vtk"
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    surface = read(path)
    assert surface.points.shape == (2540, 3) and surface.triangles.shape == (4778, 3)
    edges = np.sort(surface.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    assert len(surface.points) - len(unique) + len(surface.triangles) == 0  # Euler characteristic: open tube
    boundary = unique[counts == 1]
    assert len(boundary) > 0 and set(counts) <= {1, 2}
    np.testing.assert_allclose(surface.points.min(0), [169.889, 185.966, 226.83], atol=1e-3)
    np.testing.assert_allclose(surface.points.max(0), [214.444, 246.706, 282.18], atol=1e-3)
