"""Organs of one segmentation walled together (issue 23): kept apart by the separation rule,
each walled by the single-organ pipeline, measured against each other; the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import meshio
import numpy as np
import pytest

import meshes
from thickwall.errors import InputError
from thickwall.mesh import TriangleSurface
from thickwall.mesh.geometry import signed_distances
from thickwall.phantoms.pelvis import ORGANS, OBSTACLES, pelvis_masks, write_pelvis_folder
from thickwall.scene import parse_organs, separate_surfaces, surface_gap


def _sphere(radius, centre):
    v, f = meshes.icosphere(4, radius, centre=centre)
    return TriangleSurface(v, f)


def test_two_spheres_that_cross_end_a_gap_apart_and_move_only_where_they_met():
    a, b = _sphere(10.0, (0.0, 0.0, 0.0)), _sphere(10.0, (19.5, 0.0, 0.0))    # 0.5 mm into each other
    assert surface_gap(a, b) < -0.4
    moved, report = separate_surfaces({"a": a, "b": b}, gap=1.0)
    assert 0.85 <= report["pairs"]["a/b"] <= 1.1
    assert surface_gap(moved["a"], moved["b"]) == pytest.approx(report["pairs"]["a/b"])
    # Far from the contact nothing moved; the moves are at most half the gap plus half the overlap, and a ramp.
    shift = np.linalg.norm(moved["a"].points - a.points, axis=1)
    assert np.all(shift[a.points[:, 0] < 5.0] == 0.0)
    assert shift.max() <= 0.5 * (1.0 + 0.5) + 0.1 and report["organs"]["a"]["moved_vertices"] > 0


def test_an_organ_keeps_the_gap_from_an_obstacle_alone():
    organ, bone = _sphere(10.0, (0.0, 0.0, 0.0)), _sphere(10.0, (20.2, 0.0, 0.0))  # 0.2 mm apart
    moved, report = separate_surfaces({"organ": organ}, {"bone": bone}, gap=1.0)
    assert report["pairs"]["organ/bone"] >= 0.9
    assert signed_distances(moved["organ"].points, bone.points, bone.triangles).min() >= 0.9
    with pytest.raises(InputError, match="both as an organ and as an obstacle"):
        separate_surfaces({"bone": bone}, {"bone": bone})
    with pytest.raises(InputError, match="positive length"):
        separate_surfaces({"organ": organ}, gap=0.0)


@pytest.mark.parametrize("items, message", [(["rectum"], "NAME=THICKNESS"), (["rectum=-1"], "NAME=THICKNESS"),
                                            (["rectum=3", "rectum=4"], "given twice"), ([], "at least one organ"),
                                            (["../x=3"], "output folder"), (["obstacles=3"], "output folder"),
                                            (["report.html=3"], "output folder")])
def test_organ_arguments_are_checked(items, message):
    with pytest.raises(InputError, match=message):
        parse_organs(items)
    assert parse_organs(["urinary_bladder=3.5", " rectum = 5"]) == {"urinary_bladder": 3.5, "rectum": 5.0}


def test_the_pelvis_phantom_touches_where_it_presses():
    masks, affine = pelvis_masks(3.0)
    total = sum(m.astype(int) for m in masks.values())
    assert total.max() == 1                                     # disjoint, as a segmentation
    for a, b in (("urinary_bladder", "rectum"), ("urinary_bladder", "uterus"), ("rectum", "uterus")):
        grown = masks[a] | np.roll(masks[a], 1, 1) | np.roll(masks[a], -1, 1) | np.roll(masks[a], 1, 2) \
            | np.roll(masks[a], -1, 2)
        assert (grown & masks[b]).sum() > 20, (a, b)            # face to face over many voxels
    assert masks["rectum"][:, :, -1].any()                      # cut by the image's top


def test_a_seeded_pelvis_is_another_of_its_kind_whose_organs_still_press_on_each_other():
    canonical, _ = pelvis_masks(3.0)
    for seed in (1, 2):
        masks, _ = pelvis_masks(3.0, seed)
        assert sum(m.astype(int) for m in masks.values()).max() == 1          # disjoint
        assert not np.array_equal(masks["urinary_bladder"], canonical["urinary_bladder"])
        for a, b in (("urinary_bladder", "rectum"), ("urinary_bladder", "uterus"), ("rectum", "uterus")):
            grown = masks[a] | np.roll(masks[a], 1, 1) | np.roll(masks[a], -1, 1) | np.roll(masks[a], 1, 2) \
                | np.roll(masks[a], -1, 2)
            assert (grown & masks[b]).sum() > 15, (seed, a, b)
        assert masks["rectum"][:, :, -1].any()
    again, _ = pelvis_masks(3.0, 1)
    assert all(np.array_equal(again[k], pelvis_masks(3.0, 1)[0][k]) for k in again)     # reproducible


@pytest.fixture(scope="module")
def scene_out(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scene")
    write_pelvis_folder(folder / "pelvis", 3.0)
    args = ["scene", "pelvis", "-o", "out", "--export", "vtu,inp", "--gap", "1"]
    for organ, t in zip(ORGANS, (3.5, 4.0, 3.0)):
        args += ["--organ", f"{organ}={t}"]
    for obstacle in OBSTACLES:
        args += ["--obstacle", obstacle]
    done = subprocess.run([sys.executable, "-m", "thickwall", *args], capture_output=True, text=True, cwd=folder)
    return folder, done


def test_a_pelvis_scene_is_walled_apart_with_its_contact_pairs(scene_out):
    folder, done = scene_out
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads((folder / "out" / "scene.json").read_text())
    assert [o["name"] for o in report["organs"]] == list(ORGANS)
    for organ in report["organs"]:
        assert organ["valid"] and organ["scaled_jacobian_min"] >= 0.2, organ
    pairs = report["pairs"]
    for pair in ("urinary_bladder/rectum", "urinary_bladder/uterus", "rectum/uterus"):
        assert pairs[pair]["contact"] and pairs[pair]["nodes_inside"] == 0
        assert pairs[pair]["gap_mm"] >= 0.5                      # at least half the gap between walls
        assert min(pairs[pair]["area_mm2"].values()) > 100
    for pair in ("urinary_bladder/hip_left", "urinary_bladder/hip_right"):
        assert pairs[pair]["obstacle"] and pairs[pair]["nodes_inside"] == 0
        assert pairs[pair]["gap_mm"] >= 0.9
    assert "rectum/sacrum" not in report["contact_pairs"]         # 5 mm apart: beyond the contact distance
    assert set(report["contact_pairs"]) >= {"urinary_bladder/rectum", "urinary_bladder/uterus", "rectum/uterus"}
    assert not report["problems"]
    # The rectum, cut by the image, keeps its cut end in its deck.
    assert "*NSET, NSET=END_1" in (folder / "out" / "rectum" / "wall.inp").read_text()
    scene = meshio.read(folder / "out" / "scene.vtu")
    organ = scene.cell_data["organ"][0]
    assert sorted(np.unique(organ)) == [0, 1, 2]
    assert len(organ) == sum(o["cells"] for o in report["organs"])
    assert len(meshio.read(folder / "out" / "obstacles" / "hip_left.vtu").cells[0].data) > 100
    assert "least gap between walls" in done.stderr.strip().splitlines()[-1]


def test_a_scene_refuses_an_unknown_organ_in_one_line(scene_out):
    folder, _ = scene_out
    done = subprocess.run([sys.executable, "-m", "thickwall", "scene", "pelvis", "--organ", "liver=3", "-o", "bad"],
                          capture_output=True, text=True, cwd=folder)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "organ 'liver' is not in this file" in done.stderr.strip().splitlines()[-1]
    assert not (folder / "bad").exists()


def _two_organs(folder, voxel=3.0, bone=False):
    """A 'bladder' (sphere of 18 mm) pressed on a 'neighbour' (12 mm) beside it, as two masks (and a 'bone'
    box 2 mm past the neighbour)."""
    import nibabel
    x, y, z = np.meshgrid(np.arange(-30, 51, voxel), np.arange(-27, 28, voxel), np.arange(-27, 28, voxel),
                          indexing="ij")
    bladder = x ** 2 + y ** 2 + z ** 2 <= 18 ** 2
    neighbour = ((x - 29) ** 2 + y ** 2 + z ** 2 <= 12 ** 2) & ~bladder
    affine = np.diag([voxel, voxel, voxel, 1.0])
    affine[:3, 3] = (-30, -27, -27)
    folder.mkdir()
    masks = [("bladder", bladder), ("neighbour", neighbour)]
    if bone:
        masks.append(("bone", (np.abs(x - 45) <= 2) & (np.abs(y) <= 10) & (np.abs(z) <= 10)))
    for name, mask in masks:
        nibabel.save(nibabel.Nifti1Image(mask.astype(np.uint8), affine), folder / f"{name}.nii.gz")


@pytest.mark.skipif(__import__("shutil").which("ccx") is None, reason="CalculiX ccx is not installed")
def test_calculix_solves_the_scene_deck_and_the_bladder_presses_on_its_neighbour(tmp_path):
    import os
    import re
    _two_organs(tmp_path / "seg")
    done = subprocess.run([sys.executable, "-m", "thickwall", "scene", "seg", "--organ", "bladder=3",
                           "--organ", "neighbour=2.5", "-l", "1", "--spacing", "4", "-o", "out", "--export", "inp"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    text = (tmp_path / "out" / "scene.inp").read_text()
    assert "*CONTACT PAIR, INTERACTION=CONTACT, TYPE=SURFACE TO SURFACE\nBLADDER_S_OUTER, NEIGHBOUR_S_OUTER" in text
    # The deck as written, its example step on (closed organs held by three nodes, 2 kPa in the bladder),
    # asked to print the neighbour's displacements and the contact pressures.
    head, example = text.split("** Example step", 1)
    lines = [line[3:] for line in example.splitlines()[1:]]
    step = "\n".join(lines).replace("*END STEP", "*NODE PRINT, NSET=NEIGHBOUR_OUTER\nU\n*CONTACT PRINT\nCSTR\n*END STEP")
    (tmp_path / "run.inp").write_text(head + step + "\n")
    env = dict(os.environ, OMP_NUM_THREADS="1", CCX_NPROC_STIFFNESS="1")
    run = subprocess.run(["ccx", "-i", "run"], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0 and "*ERROR" not in run.stdout + run.stderr, (run.stdout + run.stderr)[-2000:]
    dat = (tmp_path / "run.dat").read_text()
    last = dat[dat.rindex(" displacements"):]          # the last increment's block
    last_contact = dat[dat.rindex(" contact stress"):]
    u = np.array([[float(v) for v in line.split()] for line in last[:last.index(" contact stress")].splitlines()
                  if re.match(r"^\s+\d+\s+[-+\d.E]+\s+[-+\d.E]+\s+[-+\d.E]+\s*$", line)])
    pressure = np.array([float(line.split()[2]) for line in last_contact.splitlines()[1:]
                         if re.match(r"^\s+\d+\s+\d+\s+[-+\d.E]+", line)])
    assert len(pressure) and pressure.max() > 0          # the two organs touch and press
    assert len(u) and u[:, 1].mean() > 0.1                # the neighbour is pushed away (+x) from the bladder


def test_the_scene_feb_has_rigid_obstacles_surface_pairs_and_contacts_an_febio_reader_parses(tmp_path):
    import xml.etree.ElementTree as ET
    pyfebio = pytest.importorskip("pyfebio", reason="pyfebio (the test extra) reads FEBio files back")
    from pyfebio import contact, material, mesh, meshdomains
    _two_organs(tmp_path / "seg", bone=True)
    done = subprocess.run([sys.executable, "-m", "thickwall", "scene", "seg", "--organ", "bladder=3",
                           "--organ", "neighbour=2.5", "--obstacle", "bone", "-l", "1", "--spacing", "4", "-o", "out",
                           "--export", "feb", "--tie", "bladder,neighbour"], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    root = ET.parse(tmp_path / "out" / "scene.feb").getroot()
    assert root.get("version") == "4.0"
    # pyfebio models FEBio 4's sections; it reads these (it cannot read its Literal[0, 1] fields back from text,
    # nor mat_axis ElementData, so <Rigid> and <MeshData> are checked by their tags below).
    xml_mesh = mesh.Mesh.from_xml(ET.tostring(root.find("Mesh")))
    pairs = {p.name: (p.primary, p.secondary) for p in xml_mesh.surface_pairs}
    assert pairs == {"bladder_neighbour": ("bladder_outer", "neighbour_outer"),
                     "neighbour_bone": ("neighbour_outer", "bone_surface")}
    surfaces = {s.name for s in xml_mesh.surfaces}
    assert {"bladder_outer", "bladder_inner", "neighbour_outer", "bone_surface"} <= surfaces
    domains = meshdomains.MeshDomains.from_xml(ET.tostring(root.find("MeshDomains")))
    assert [d.name for d in domains.solid_domains] == ["bladder_layer_1", "neighbour_layer_1"]
    assert [(d.name, d.type) for d in domains.shell_domains] == [("bone", "rigid-shell")]
    materials = material.Material.from_xml(ET.tostring(root.find("Material")))
    kinds = {m.name: m.type for m in materials.all_materials}
    assert kinds["bone"] == "rigid body" and kinds["bladder_layer_1"] == "neo-Hookean"
    contacts = contact.Contact.from_xml(ET.tostring(root.find("Contact")))
    assert {(c.surface_pair, c.type) for c in contacts.all_contact_interfaces} == {
        ("bladder_neighbour", "tied-elastic"), ("neighbour_bone", "sliding-elastic")}
    fixed = root.find("Rigid/rigid_bc[@type='rigid_fixed']")
    assert fixed.find("rb").text == "bone" and all(fixed.find(f"{d}_dof").text == "1"
                                                   for d in ("Rx", "Ry", "Rz", "Ru", "Rv", "Rw"))
    assert len(root.findall("MeshData/ElementData[@type='mat_axis']")) == 2
    # A tie that is not an organ of the scene is refused before any work.
    bad = subprocess.run([sys.executable, "-m", "thickwall", "scene", "seg", "--organ", "bladder=3", "-o", "bad",
                          "--export", "feb", "--tie", "bladder,liver"], capture_output=True, text=True, cwd=tmp_path)
    assert bad.returncode == 2 and "--tie takes two organs of the scene" in bad.stderr


def test_the_scene_msh_opens_in_gmsh_with_a_group_per_organ_layer_side_and_obstacle(tmp_path):
    gmsh = pytest.importorskip("gmsh", reason="the gmsh Python package is not installed (pip install gmsh)")
    _two_organs(tmp_path / "seg", bone=True)
    done = subprocess.run([sys.executable, "-m", "thickwall", "scene", "seg", "--organ", "bladder=3",
                           "--organ", "neighbour=2.5", "--obstacle", "bone", "-l", "2", "--spacing", "4", "-o", "out",
                           "--export", "vtu,msh", "--no-report"], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    cells = {o["name"]: o["cells"] for o in json.loads((tmp_path / "out" / "scene.json").read_text())["organs"]}
    gmsh.initialize(["-nopopup"])
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(tmp_path / "out" / "scene.msh"))
        groups = {gmsh.model.getPhysicalName(d, t): (d, t) for d, t in gmsh.model.getPhysicalGroups()}
        assert set(groups) == {"bladder_layer_1", "bladder_layer_2", "bladder_outer", "bladder_inner",
                               "neighbour_layer_1", "neighbour_layer_2", "neighbour_outer", "neighbour_inner", "bone"}
        for organ in ("bladder", "neighbour"):
            count = 0
            for layer in (1, 2):
                dim, tag = groups[f"{organ}_layer_{layer}"]
                for entity in gmsh.model.getEntitiesForPhysicalGroup(dim, tag):
                    types, tags, _ = gmsh.model.mesh.getElements(dim, entity)
                    assert list(types) == [5]
                    count += len(tags[0])
            assert count == cells[organ]
        types, tags, nodes = gmsh.model.mesh.getElements(3)
        quality = gmsh.model.mesh.getElementQualities(np.concatenate(tags), "minDetJac")
        assert quality.min() > 0                      # Gmsh's node order: no cell turned inside out
    finally:
        gmsh.finalize()


def _two_piece_colon(tmp_path):
    import nibabel
    x, y, z = np.meshgrid(np.arange(-40, 41, 3.0), np.arange(-20, 21, 3.0), np.arange(-20, 21, 3.0), indexing="ij")
    organ = ((x + 20) ** 2 + y ** 2 + z ** 2 <= 13 ** 2) | ((x - 22) ** 2 + y ** 2 + z ** 2 <= 11 ** 2)
    organ |= (np.abs(x) <= 1) & (np.abs(y - 15) <= 1) & (np.abs(z) <= 1)      # a speck of 1 voxel between them
    affine = np.diag([3.0, 3.0, 3.0, 1.0])
    affine[:3, 3] = (-40, -20, -20)
    (tmp_path / "seg").mkdir()
    nibabel.save(nibabel.Nifti1Image(organ.astype(np.uint8), affine), tmp_path / "seg" / "colon.nii.gz")


def test_every_piece_of_an_organ_is_walled_and_specks_are_dropped(tmp_path, caplog):
    from thickwall.scene import build_scene
    _two_piece_colon(tmp_path)
    with caplog.at_level("WARNING"):
        scene = build_scene(tmp_path / "seg", {"colon": 2.0}, layers=1, spacing=4)
    assert scene.report["pieces"] == {"colon": ["colon", "colon_2"]}
    assert "1 speck of 1 voxels dropped" in caplog.text
    big, small = (scene.organs[n].fit.stage.outer.points.mean(axis=0)[0] for n in ("colon", "colon_2"))
    assert big == pytest.approx(-20, abs=1.5) and small == pytest.approx(22, abs=1.5)   # the larger first
    assert all(b.report["valid"] for b in scene.organs.values())


def test_one_wall_vtu_holds_all_of_an_organs_pieces_each_piece_in_its_own_folder(tmp_path):
    _two_piece_colon(tmp_path)
    done = subprocess.run([sys.executable, "-m", "thickwall", "scene", "seg", "--organ", "colon=2", "-l", "1",
                           "--spacing", "4", "-o", "out", "-q"], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    out = tmp_path / "out"
    report = json.loads((out / "scene.json").read_text())
    assert [(o["name"], o["piece_of"], o["folder"]) for o in report["organs"]] == [
        ("colon", "colon", "colon/piece_1"), ("colon_2", "colon", "colon/piece_2")]
    pieces = [meshio.read(out / "colon" / f"piece_{k}" / "wall.vtu") for k in (1, 2)]
    whole = meshio.read(out / "colon" / "wall.vtu")
    assert len(whole.points) == sum(len(p.points) for p in pieces)
    assert np.array_equal(np.bincount(whole.cell_data["piece"][0]), [0, len(pieces[0].cells[0].data),
                                                                     len(pieces[1].cells[0].data)])
    # the second piece's cells index its own nodes, its nodes where its own file has them
    second = whole.cell_data["piece"][0] == 2
    assert np.allclose(whole.points[whole.cells[0].data[second]], pieces[1].points[pieces[1].cells[0].data])
    assert np.array_equal(whole.cell_data["layer"][0][second], pieces[1].cell_data["layer"][0])
    assert np.array_equal(whole.point_data["surface"], np.concatenate([p.point_data["surface"] for p in pieces]))
    assert "colon/wall.vtu" in report["files"] and "colon/piece_2/report.json" in report["files"]
    page = (out / "report.html").read_text(encoding="utf-8")                  # the report says where each is
    assert "<td>colon/piece_1</td>" in page and "<td>colon/piece_2</td>" in page
