"""``thickwall fit INPUT -o DIR``: the closed B-spline and the outer quad surface."""

from __future__ import annotations

import logging

from ..surface.sample import quad_angles
from .common import add_input, add_output, base_report, fit_from_args, output_directory, write_fit_files, write_json

HELP = "fit a closed B-spline to an organ and sample its all-quad outer surface"
log = logging.getLogger("thickwall")


def add_arguments(p) -> None:
    add_input(p)
    add_output(p)
    p.add_argument("--spacing", type=float, default=2.0, help="edge length of the outer quads (mm, default 2)")


def fit_summary(stage) -> dict:
    angles = quad_angles(stage.outer.points, stage.outer.quads)
    report = dict(stage.report)
    report["outer_surface"] = {"nodes": len(stage.outer.points), "quads": len(stage.outer.quads),
                               "spacing_mm": stage.spacing, "min_angle_deg": float(angles.min()),
                               "max_angle_deg": float(angles.max())}
    report["seconds_sample"] = stage.seconds["sample"]
    return report


def run(args) -> int:
    stage, _ = fit_from_args(args, log)
    report = base_report(args, "fit")
    report["fit"] = fit_summary(stage)
    with output_directory(args.output, args.overwrite) as tmp:
        write_fit_files(tmp, stage)
        write_json(tmp / "report.json", report)
    err = report["fit"]["data_to_surface_inliers"]
    log.info("fit: rms %.3f mm, max %.3f mm; %d quads -> %s", err["rms"], err["max"],
             report["fit"]["outer_surface"]["quads"], args.output)
    return 0
