"""``thickwall scene SEG -o DIR --organ NAME=MM ... [--obstacle NAME ...]``: organs walled together, apart.

Writes ``DIR/<organ>/`` (what ``thickwall build --no-report`` writes: outer.vtu, inner.vtu,
wall.<format> for each ``--export``, report.json; an organ of several pieces gets each piece's in
``DIR/<organ>/piece_<k>/``, largest first, and one ``DIR/<organ>/wall.vtu`` holding them all, cell
and point data ``piece``), ``DIR/scene.vtu`` (every organ, cell data
``organ`` and ``layer``), ``DIR/obstacles/<name>.vtu``, with ``--export inp`` ``DIR/scene.inp``
(one CalculiX deck: every organ, the obstacles as shells, the contact pairs), with ``--export
feb`` ``DIR/scene.feb`` (one FEBio model: rigid obstacles, a SurfacePair and a sliding-elastic
contact per pair, ``--tie A,B`` tied), with ``--export msh`` ``DIR/scene.msh`` (Gmsh: a physical
group per organ and layer, side, cut end and obstacle), ``DIR/report.html`` (one 3D view of the scene, the
organs' and pairs' tables; not with ``--no-report``) and ``DIR/scene.json`` (the organs in
order, their thicknesses and wall summaries, the separation, every pair's gap, wall nodes
inside another organ or an obstacle, the contact pairs and their areas).
"""

from __future__ import annotations

import logging

from ..errors import InputError
from . import final_names
from .common import Progress, add_output, check_output, output_directory, parse_exports, write_json

HELP = "wall several organs of one segmentation together, apart from each other and from obstacles"
log = logging.getLogger("thickwall")


def add_arguments(p) -> None:
    p.add_argument("input", help="a TotalSegmentator folder, a label volume (.nii.gz, .nrrd, .mha), a .seg.nrrd or "
                                 "a DICOM SEG .dcm")
    p.add_argument("--organ", action="append", metavar="NAME=MM", required=True,
                   help="an organ (label name or number) and its wall thickness in mm; repeat for each organ")
    p.add_argument("--obstacle", action="append", metavar="NAME", default=[],
                   help="a rigid neighbour (bone, muscle) no wall may enter; repeat for each")
    p.add_argument("--gap", type=float, default=1.0, help="distance kept between organs and from obstacles "
                                                            "(mm, default 1)")
    p.add_argument("--contact-distance", type=float, default=None, metavar="MM",
                   help="outer sides closer than this are a contact pair (default the gap plus 2 mm)")
    p.add_argument("--scale", default=None, metavar="S|SX,SY,SZ", help="multiply the coordinates first")
    p.add_argument("-l", "--layers", type=int, default=2, help="layers of hexahedra in every wall (default 2)")
    p.add_argument("--spacing", type=float, default=None, help="edge length of the outer quads (mm; default 2)")
    p.add_argument("--layer-fractions", metavar="F,F,...", help="as for build, for every organ")
    p.add_argument("--layer-names", metavar="NAME,...", help="as for build, for every organ")
    p.add_argument("--fibre-angles", metavar="DEG,...", help="as for build, for every organ")
    p.add_argument("--order", type=int, choices=(1, 2), default=1, help="1: 8-node hexahedra (default); 2: 20-node")
    p.add_argument("--export", default="vtu", help="each organ's formats: vtu,inp,msh,feb (default vtu)")
    p.add_argument("--tie", action="append", metavar="A,B", default=[],
                   help="with --export feb: the contact pair of organs A and B is tied, not sliding; repeat for each")
    p.add_argument("--no-report", action="store_true", help="skip report.html (the scene's 3D view and tables)")
    p.add_argument("--allow-invalid", action="store_true",
                   help="write the scene even if a wall has a problem or walls enter each other")
    add_output(p)


def run(args) -> int:
    from .. import __version__
    from ..api import layers_of
    from ..export.abaqus import write_scene_inp
    from ..export.febio import write_scene_feb
    from ..export.gmsh import write_scene_msh
    from ..report.scene import write_scene_report
    from ..wall.layers import parse_list
    from ..scene import build_scene, parse_organs, wall_folders
    from ..scene.export import write_obstacles, write_pieces_vtu, write_scene_vtu
    from .common import write_wall_files
    exports = parse_exports(args.export)
    organs = parse_organs(args.organ)
    tied = []
    for item in args.tie:
        pair = tuple(part.strip() for part in item.split(","))
        if len(pair) != 2 or not all(pair) or not set(pair) <= set(organs) or pair[0] == pair[1]:
            raise InputError(f"--tie takes two organs of the scene as A,B, got {item!r}")
        tied.append(pair)
    if tied and "feb" not in exports:
        raise InputError("--tie applies to the FEBio model: add feb to --export")
    check_output(args.output, args.overwrite)
    angles = parse_list(args.fibre_angles, "--fibre-angles")
    layers = layers_of(args.layers, parse_list(args.layer_fractions, "--layer-fractions"),
                       parse_list(args.layer_names, "--layer-names", str), angles)
    options = {"spacing": args.spacing, "order": args.order, "fibre_angles": angles or None}
    if args.scale is not None:
        options["scale"] = args.scale
    scene = build_scene(args.input, organs, args.obstacle, layers, args.gap, args.contact_distance,
                        progress=Progress(not args.quiet), allow_invalid=args.allow_invalid, **options)
    piece_of = {piece: organ for organ, pieces in scene.report["pieces"].items() for piece in pieces}
    folder_of = wall_folders(scene.report["pieces"])
    report = {"thickwall": __version__, "command": "scene", "input": str(args.input), "units": "mm",
              "organs": [{"name": name, "piece_of": piece_of[name], "thickness_mm": organs[piece_of[name]],
                          "cells": b.report["wall"]["cells"],
                          "valid": b.report["valid"], "problems": b.problems,
                          "scaled_jacobian_min": b.report["wall"]["scaled_jacobian"]["min"],
                          "share_within_10pct_of_target": b.report["thickness_vs_target"]["share_within_10pct"],
                          "folder": folder_of[name]} for name, b in scene.organs.items()],
              "obstacles": list(scene.obstacles), **scene.report}
    pairs = [tuple(pair.split("/")) for pair in scene.report["contact_pairs"]]
    walls = {name: b.mesh for name, b in scene.organs.items()}
    with output_directory(args.output, args.overwrite) as tmp, final_names(tmp, args.output):
        files = []
        for name, build in scene.organs.items():
            folder = tmp / folder_of[name]
            folder.mkdir(parents=True)
            names = write_wall_files(folder, build.fit.stage, build.wall, exports)
            write_json(folder / "report.json", {**build.report, "files": names})
            files += [f"{folder_of[name]}/{n}" for n in (*names, "report.json")]
        for organ, pieces in scene.report["pieces"].items():
            if len(pieces) > 1:
                write_pieces_vtu(tmp / organ / "wall.vtu", [scene.organs[piece].mesh for piece in pieces])
                files.append(f"{organ}/wall.vtu")
        write_scene_vtu(tmp / "scene.vtu", scene)
        files += ["scene.vtu", *write_obstacles(tmp / "obstacles", scene)]
        if "inp" in exports:
            write_scene_inp(tmp / "scene.inp", walls, scene.obstacles, pairs)
            files.append("scene.inp")
        if "feb" in exports:
            write_scene_feb(tmp / "scene.feb", walls, scene.obstacles, pairs, tied)
            files.append("scene.feb")
        if "msh" in exports:
            write_scene_msh(tmp / "scene.msh", walls, scene.obstacles)
            files.append("scene.msh")
        if not args.no_report:
            write_scene_report(tmp, scene)
            files.append("report.html")
        report["files"] = files + ["scene.json"]
        write_json(tmp / "scene.json", report)
    pairs = scene.report["pairs"]
    organ_pairs = [e["gap_mm"] for e in pairs.values() if not e["obstacle"]]
    say = log.warning if scene.report["problems"] else log.info
    say("scene: %d organs, %d hexahedra, %d contact pairs; least gap between walls %s -> %s", len(scene.organs),
        sum(b.report["wall"]["cells"] for b in scene.organs.values()), len(scene.report["contact_pairs"]),
        f"{min(organ_pairs):.2f} mm" if organ_pairs else "none (no two walls near)", args.output)
    return 0
