"""Corpus clouds through the B-spline path: fit RMS vs truth, quad quality, wall validity.

    PYTHONPATH=src python benchmarks/cloudfit_corpus.py [shape ...]

40K points (noise 0.3 mm, 1 % outliers), spacing 2 mm, mss walls d = 2.5 and 5.5 mm
(2 layers). One markdown row per shape and thickness.
"""

import sys
import time

import numpy as np

from thickwall import pipeline
from thickwall.mesh import Cloud
from thickwall.mesh.geometry import closest_points
from thickwall.phantoms import sample_cloud
from thickwall.phantoms.corpus import CORPUS


def quad_quality(outer):
    p = outer.points[outer.quads]
    edges = np.linalg.norm(np.roll(p, -1, axis=1) - p, axis=2)
    aspect = edges.max(1) / np.maximum(edges.min(1), 1e-12)
    return float(np.percentile(aspect, 99)), float(aspect.max())


def main(names):
    print("| shape | fit rms vs truth | p99 | max | net | quad aspect p99/max | d | inverted | overlapping "
          "| min SJ | within 10 % | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        phantom = CORPUS[name]()
        cloud = sample_cloud(phantom, 40_000, noise=0.3, outliers=0.01)
        t0 = time.perf_counter()
        stage = pipeline.fit_stage(pipeline.prepare(Cloud(cloud.points)), 2.0)
        t_fit = time.perf_counter() - t0
        samples = stage.outer_reference.points
        dist = closest_points(samples, phantom.truth.points, phantom.truth.triangles)[0]
        rms, p99, mx = np.sqrt(np.mean(dist**2)), np.percentile(dist, 99), dist.max()
        qa = quad_quality(stage.outer)
        for d in (2.5, 5.5):
            try:
                wall = pipeline.build_wall(stage, d, 2, "mss", truth=phantom.truth)
                r = wall.report
                row = (r["inverted_cells"], r.get("overlapping_cells", "?"), f'{r["scaled_jacobian"]["min"]:.2f}',
                       f'{r["thickness_vs_target"]["share_within_10pct"]:.2f}')
            except Exception as err:  # noqa: BLE001  (a benchmark reports, never stops)
                row = (f"error: {err}"[:60], "", "", "")
            print(f"| {name} | {rms:.3f} | {p99:.2f} | {mx:.2f} | {stage.fit.report['control_net']} "
                  f"| {qa[0]:.1f}/{qa[1]:.1f} | {d} | {' | '.join(map(str, row))} | {t_fit:.0f}+ |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or list(CORPUS))
