"""How well a cloud's normals are oriented before its surface is reconstructed (issue 21).

A cloud of a cut organ is reconstructed through its inlier points with normals
(:func:`thickwall.mesh.cloud.oriented_normals`, guided by the closed B-spline's); a normal
that points inward where the truth points out makes the reconstruction wrong there. For each
cloud case of ``benchmarks/heldout.py`` (inputs and judge's surfaces written as that script
writes them), the cloud is fitted as ``thickwall build`` fits it, and three sets of normals at
its inlier points are compared with the truth's (the judge's surface normal at the nearest of
its vertices): the spline's (the guide), and what ``oriented_normals`` makes of them with the
``--src`` given (default: the installed thickwall). It also gives the share of the spline's
fine reference surface that no point supports by :func:`thickwall.mesh.reconstruct.trim_unsupported`'s
rule (farther from every inlier than 1.5 x 6 median distances): the cap a closed spline puts
over a cut. A normal is *inward* where its dot product with the
truth's is negative, *clearly inward* where it is under -0.5 (the truth's own normal at a fold
or a coarse vertex may lie across the sheet).

Rerun::

    python benchmarks/cloud_normals.py --set heldout5 --work /tmp/thickwall-heldout
    python benchmarks/cloud_normals.py --cases rectum_cloud,w61_segment_cloud --src /path/to/other/src

It prints one line per case and a markdown table; ``--json`` keeps the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

CHILD = r"""
import json, sys
import numpy as np
from scipy.spatial import cKDTree
from thickwall import io
from thickwall.mesh.cloud import oriented_normals
from thickwall.pipeline import fit_stage, prepare

path, truth_path = sys.argv[1], sys.argv[2]
truth = np.load(truth_path)
points, triangles = truth["points"], truth["triangles"]
face = np.cross(points[triangles[:, 1]] - points[triangles[:, 0]], points[triangles[:, 2]] - points[triangles[:, 0]])
normals = np.zeros_like(points)
for k in range(3):
    np.add.at(normals, triangles[:, k], face)
normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
prepared = prepare(io.read(path, largest=False))
stage = fit_stage(prepared, 2.0)
inliers = prepared.points[stage.fit.weights > 0]
guide = stage.project(inliers)[1]
noise = float(stage.fit.report["data_to_surface_inliers"]["rms"])
oriented = oriented_normals(inliers, guide, noise)
true = normals[cKDTree(points).query(inliers)[1]]
far = cKDTree(inliers).query(stage.outer_reference.points)[0]
radius = 6.0 * float(np.median(far))
out = {"points": int(len(inliers)), "fit_rms_mm": noise, "spline_unsupported": float(np.mean(far > 1.5 * radius))}
for name, values in (("guide", guide), ("oriented", oriented)):
    cos = np.einsum("ij,ij->i", values / np.linalg.norm(values, axis=1, keepdims=True), true)
    out[name] = {"inward": float(np.mean(cos < 0)), "clearly_inward": float(np.mean(cos < -0.5))}
print(json.dumps(out))
"""


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    import heldout  # noqa: E402  (the cases and their inputs)

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", default="heldout5", help="a set of benchmarks/heldout.py (its cloud cases)")
    parser.add_argument("--cases", help="comma-separated case names instead of a set")
    parser.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "thickwall-heldout"),
                        help="heldout.py's work folder (inputs are written under WORK/inputs once)")
    parser.add_argument("--src", help="a thickwall source folder to measure (default: the installed one)")
    parser.add_argument("--json", help="write the numbers here")
    args = parser.parse_args(argv)
    every = heldout.cases()
    if args.cases:
        unknown = [name for name in args.cases.split(",") if name not in every]
        if unknown:
            parser.error(f"unknown cases: {', '.join(unknown)}")
        selected = [every[name] for name in args.cases.split(",")]
    else:
        selected = [case for case in every.values() if case.set == args.set]
    selected = [case for case in selected if case.kind == "cloud"]
    if not selected:
        parser.error("no cloud cases selected")
    inputs = Path(args.work) / "inputs"
    heldout.make_inputs(selected, inputs, regenerate=False)
    env = dict(os.environ)
    if args.src:
        env["PYTHONPATH"] = str(Path(args.src).resolve()) + os.pathsep + env.get("PYTHONPATH", "")
    rows = []
    for case in selected:
        done = subprocess.run([sys.executable, "-c", CHILD, str(case.input_path(inputs)),
                               str(inputs / "truth" / f"{case.name}.npz")], env=env, capture_output=True, text=True)
        if done.returncode:
            print(f"{case.name}: failed: {done.stderr.strip().splitlines()[-1] if done.stderr else done.returncode}")
            continue
        row = {"case": case.name, **json.loads(done.stdout.strip().splitlines()[-1])}
        rows.append(row)
        print(f"{case.name:26s} guide inward {100 * row['guide']['inward']:5.2f} % (clearly {100 * row['guide']['clearly_inward']:5.2f} %)"
              f"  oriented {100 * row['oriented']['inward']:5.2f} % (clearly {100 * row['oriented']['clearly_inward']:5.2f} %)",
              flush=True)
    print("\n| case | points | fit RMS (mm) | spline's normals inward (clearly) | oriented inward (clearly) | "
          "spline unsupported |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['case']} | {row['points']} | {row['fit_rms_mm']:.2f} | {100 * row['guide']['inward']:.2f} % "
              f"({100 * row['guide']['clearly_inward']:.2f} %) | {100 * row['oriented']['inward']:.2f} % "
              f"({100 * row['oriented']['clearly_inward']:.2f} %) | {100 * row['spline_unsupported']:.2f} % |")
    if args.json:
        Path(args.json).write_text(json.dumps({"src": args.src, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
