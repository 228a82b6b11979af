#!/usr/bin/env python
"""Issue 10's speed and memory targets on the real organs of ../shared/data.

Run ``python benchmarks/real_organs.py``. Each organ is built end to end (read, scale,
prepare, outer surface, wall, VTU written) in a fresh interpreter, one after another,
with the commands the README shows: colon surfaces scaled by (0.8, 0.8, 1), ``-t 2.5
-l 2``; the bladder label volume ``--label 1 -t 3.5 -l 2``; and, as the largest organ a CT
gives, the corpus's whole colon (:func:`thickwall.phantoms.corpus.whole_colon`, 1.1 m) as a
label volume of 1.5 mm voxels (TotalSegmentator's), written to a NIfTI file before the clock
starts, ``-t 2.5 -l 2``. It prints, per organ, the
wall-clock and CPU seconds, the process's high-water resident memory
(``ru_maxrss``), the path taken and the wall's validity, against the targets: at most
60 s and 2 GB each. CPU seconds are printed too because a shared machine stretches the
wall clock, and every time is also given as a multiple of the reference workload
(``benchmarks/e2e.py``: kd-tree queries and an SVD) timed at the start of the run.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[1] / "src"
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
ORGANS = [("colon_splenic_flexure_open.vtk", (0.8, 0.8, 1.0), None, 2.5),
          ("colon_descending_open.vtk", (0.8, 0.8, 1.0), None, 2.5),
          ("colon_segment_open.vtk", (0.8, 0.8, 1.0), None, 2.5),
          ("bladder_ct_mask.nii.gz", (1.0, 1.0, 1.0), 1, 3.5),
          ("corpus:whole_colon", (1.0, 1.0, 1.0), 1, 2.5)]
TARGET_SECONDS, TARGET_MB = 60.0, 2048.0


def worker(name: str, scale, label, thickness: float) -> dict:
    """One organ end to end in this process; its numbers as a dict."""
    sys.path.insert(0, str(SOURCE))
    import numpy as np

    from thickwall import io
    from thickwall.export import write
    from thickwall.mesh import LabelSurface, TriangleSurface
    from thickwall.pipeline import build_wall, fit_stage, prepare

    tmp = tempfile.TemporaryDirectory()
    path = DATA / name
    if name.startswith("corpus:"):
        import nibabel as nib
        from thickwall.phantoms import corpus

        volume, affine = corpus.label_volume(corpus.CORPUS[name[7:]]().truth, 1.5)
        path = Path(tmp.name) / "organ.nii.gz"
        nib.save(nib.Nifti1Image(volume, affine), path)
    t0, c0 = time.perf_counter(), time.process_time()
    data = io.read(path, label=label)
    if isinstance(data, TriangleSurface) and not isinstance(data, LabelSurface):
        data = TriangleSurface(data.points * np.asarray(scale), data.triangles)
    stage = fit_stage(prepare(data), 2.0)
    wall = build_wall(stage, thickness, 2)
    write(Path(tmp.name) / "wall.vtu", wall.mesh)
    tmp.cleanup()
    r = wall.report
    return {"organ": name, "path": stage.path, "seconds": time.perf_counter() - t0,
            "cpu_seconds": time.process_time() - c0,
            "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "valid": bool(r["valid"]), "min_scaled_jacobian": r["scaled_jacobian"]["min"],
            "within_10pct": r["thickness_vs_target"]["share_within_10pct"], "cells": r["cells"]}


def main() -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from e2e import reference_workload

    reference = reference_workload()
    print(f"reference workload (best of two): {reference:.2f} s")
    rows = []
    for name, scale, label, thickness in ORGANS:
        if not name.startswith("corpus:") and not (DATA / name).exists():
            print(f"{name}: not found in {DATA}, skipped")
            continue
        out = subprocess.run([sys.executable, __file__, "--worker", name, json.dumps([scale, label, thickness])],
                             capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print("| organ | path | s (CPU s) | x reference | max RSS MB | target met | valid | min SJ | within 10 % |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        met = r["seconds"] <= TARGET_SECONDS and r["maxrss_mb"] <= TARGET_MB
        print(f"| {r['organ']} | {r['path']} | {r['seconds']:.1f} ({r['cpu_seconds']:.1f}) | "
              f"{r['seconds'] / reference:.1f} | {r['maxrss_mb']:.0f} | "
              f"{'yes' if met else 'NO'} | {r['valid']} | {r['min_scaled_jacobian']:.3f} | {100 * r['within_10pct']:.1f} % |")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        scale, label, thickness = json.loads(sys.argv[3])
        print(json.dumps(worker(sys.argv[2], scale, label, thickness)))
        sys.exit(0)
    sys.exit(main())
