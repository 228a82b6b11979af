"""``thickwall build INPUT -t MM -l N -o DIR``: the layered hexahedral wall."""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from ..wall.offset import METHODS
from ..pipeline import build_wall, check_wall_options
from ..report.html import write_report
from .common import add_input, add_output, add_wall, base_report, fe_wall_arguments, fit_from_args, \
    output_directory, parse_exports, require_valid, write_json, write_wall_files
from .fit import fit_summary

HELP = "build the thick-walled hexahedral mesh of an organ"
log = logging.getLogger("thickwall")


def add_arguments(p) -> None:
    add_input(p)
    add_wall(p, fe=True)
    add_output(p)
    p.add_argument("--method", choices=METHODS, default="mss", help="offset method (default mss)")
    p.add_argument("--export", default="vtu", help="comma-separated formats: vtu,inp,msh,feb (default vtu)")
    p.add_argument("--allow-invalid", action="store_true", help="write the wall even if some cells are invalid")
    p.add_argument("--no-report", action="store_true", help="skip report.html and its pictures")


def outer_fit_error(stage) -> np.ndarray:
    """Signed distance of each outer node to its nearest data point, along the normal (mm)."""
    points = stage.prepared.points[stage.fit.weights > 0]
    _, near = cKDTree(points).query(stage.outer.points)
    return np.einsum("nk,nk->n", points[near] - stage.outer.points, stage.outer.normals)


def write_html(directory, stage, walls: dict, chosen, tables: dict) -> None:
    wall = walls[chosen]
    write_report(directory, outer=stage.outer, fit_error=outer_fit_error(stage), inner=wall.inner,
                 thickness=wall.measured_thickness, nominal=wall.thickness, wall=wall.mesh,
                 scaled_jacobian=wall.mesh.cell_data["scaled_jacobian"],
                 methods={m: w.measured_thickness for m, w in walls.items()}, tables=tables,
                 title=f"thickwall: {chosen} wall, d = {wall.thickness:g} mm, {wall.mesh.n_layers} layers")


def run(args) -> int:
    fe = fe_wall_arguments(args)
    thickness = args.thickness if fe["thickness_map"] is None else float(fe["thickness_map"].thickness.max())
    check_wall_options(thickness, args.layers, args.method, args.spacing)
    exports = parse_exports(args.export)
    stage, progress = fit_from_args(args, log)
    log.info("offsetting by %s: d = %s mm, %d layers", args.method,
             f"{args.thickness:g}" if fe["thickness_map"] is None else "mapped", args.layers)
    layers = fe.pop("layers")
    wall = build_wall(stage, args.thickness, layers, args.method, progress=progress, **fe)
    progress.done()
    require_valid(wall, args.allow_invalid, log)
    report = base_report(args, "build")
    report["fit"] = fit_summary(stage)
    report["wall"] = wall.report
    report["thickness"] = wall.report["thickness"]
    with output_directory(args.output, args.overwrite) as tmp:
        report["files"] = write_wall_files(tmp, stage, wall, exports)
        if not args.no_report:
            write_html(tmp, stage, {args.method: wall}, args.method, {"fit": report["fit"], "wall": report["wall"]})
            report["files"].append("report.html")
        write_json(tmp / "report.json", report)
    t = report["thickness"]
    log.info("wall: %d hexahedra, min scaled Jacobian %.2f; thickness %.2f +- %.2f mm, %.1f %% within 10 %% "
             "-> %s", report["wall"]["cells"], report["wall"]["scaled_jacobian"]["min"], t["mean"], t["std"],
             100 * t["share_within_10pct"], args.output)
    return 0
