"""Walls on the hard-shape corpus: validity, thickness shares, capped share (not a timed test).

Usage: PYTHONPATH=src python benchmarks/corpus_walls.py [shape ...] [--d 5.5] [--layers 3] [--plan]
Each closed corpus shape or phantom (default: s_rectum) is sampled as a 40K-point cloud
(noise 0.3 mm, 1 % outliers, seed 1, as tests/test_offset.py), fitted at 2 mm spacing and
walled by the MSS. Prints one JSON line per shape. With ``--plan``, only the thickness plan:
its capped share by area, and the share of the truth (20K vertices) whose lumen is
narrower than 2 d + gap by rays along the true inward normals.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from thickwall import phantoms
from thickwall.phantoms import corpus
from thickwall.pipeline import Prepared, build_wall, fit_stage

CLOUD = dict(n_points=40_000, noise=0.3, outliers=0.01, outlier_distance=4.0, seed=1)


def run(name: str, d: float, layers: int) -> dict:
    ph = (corpus.CORPUS.get(name) or phantoms.PHANTOMS[name])()
    t0 = time.perf_counter()
    stage = fit_stage(Prepared(phantoms.sample_cloud(ph, **CLOUD).points, "sphere"), 2.0)
    wall = build_wall(stage, d, layers, "mss", truth=ph.truth)
    r = wall.report
    capped = np.asarray(wall.node_thickness) < d * (1 - 0.05)
    rel = wall.measured_thickness / d - 1
    return {"shape": name, "d": d, "layers": layers, "seconds": round(time.perf_counter() - t0, 1),
            "valid": r["valid"], "inverted": r["inverted_cells"], "degenerate": r["degenerate_cells"],
            "overlapping": r["overlapping_cells"], "min_sj": round(r["scaled_jacobian"]["min"], 3),
            "within10_all": round(r["thickness"]["share_within_10pct"], 4),
            "within10_uncapped": round(float(np.mean(np.abs(rel[~capped]) <= 0.10)), 4),
            "within10_vs_target": round(r["thickness_vs_target"]["share_within_10pct"], 4),
            "capped_share": round(r["capped"]["capped_share"], 4),
            "converged": r["offset"].get("converged")}


def plan(name: str, d: float) -> dict:
    from thickwall.mesh.geometry import triangle_areas, vertex_normals
    from thickwall.wall.thickness import inward_widths, plan_thickness

    def areas(points, triangles):
        a = triangle_areas(points, triangles) / 3.0
        return np.bincount(triangles.ravel(), np.repeat(a, 3), len(points))

    ph = (corpus.CORPUS.get(name) or phantoms.PHANTOMS[name])()
    stage = fit_stage(Prepared(phantoms.sample_cloud(ph, **CLOUD).points, "sphere"), 2.0)
    t0 = time.perf_counter()
    p = plan_thickness(stage.outer, stage.outer_reference, d)
    seconds = time.perf_counter() - t0
    truth = ph.truth
    some = np.random.default_rng(0).choice(len(truth.points), min(20_000, len(truth.points)), replace=False)
    width = inward_widths(truth.points[some], vertex_normals(truth.points, truth.triangles)[some], truth, 2.2 * d)
    area = areas(truth.points, truth.triangles)[some]
    node_area = areas(stage.outer.points, stage.outer.triangles())
    return {"shape": name, "d": d, "plan_seconds": round(seconds, 1),
            "capped_share_by_area": round(float(node_area[p.capped].sum() / node_area.sum()), 4),
            "truth_narrow_share_by_rays": round(float(area[width < 2 * d + p.gap].sum() / area.sum()), 4),
            "min_target_mm": round(float(p.target.min()), 2)}


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("shapes", nargs="*", default=["s_rectum"])
    parser.add_argument("--d", type=float, default=5.5)
    parser.add_argument("--layers", type=int, default=3)
    parser.add_argument("--plan", action="store_true")
    args = parser.parse_args()
    for shape in args.shapes:
        print(json.dumps(plan(shape, args.d) if args.plan else run(shape, args.d, args.layers)), flush=True)
