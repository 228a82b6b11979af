#!/usr/bin/env python
"""Issue 10's speed and memory targets on the real organs of ../shared/data, as users run them.

Run ``python benchmarks/real_organs.py``. Each organ is built by ``thickwall build`` as a
process of its own (read, scale, prepare, outer surface, wall, the default VTU files and
report.html; a fresh interpreter, numba's kernels loaded from its cache), one after
another, with the commands the README shows: colon surfaces ``--scale 0.8,0.8,1 -t 2.5
-l 2``; the bladder label volume ``--label 1 -t 3.5 -l 2``; and, as the largest organ a CT
gives, the corpus's whole colon (:func:`thickwall.phantoms.corpus.whole_colon`, 1.1 m) as a
label volume of 1.5 mm voxels (TotalSegmentator's), written to a NIfTI file before the
clock starts, ``-t 2.5 -l 2``. It prints, per organ, the wall-clock and CPU seconds of the
process, its high-water resident memory (``ru_maxrss`` of the child), the path taken and
the wall's validity (from its report.json), against the targets: at most 60 s and 2 GB
each. CPU seconds are printed too because a shared machine stretches the wall clock, and
every time is also given as a multiple of the reference workload (``benchmarks/e2e.py``:
kd-tree queries and an SVD) timed at the start of the run.
"""

from __future__ import annotations

import json
import os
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


def command(path: Path, scale, label, thickness: float, output: Path) -> list[str]:
    """The README's ``thickwall build`` command line for one organ."""
    cmd = [sys.executable, "-m", "thickwall", "build", str(path), "-t", f"{thickness:g}", "-l", "2",
           "-o", str(output), "-q"]
    if label is not None:
        cmd += ["--label", str(label)]
    if tuple(scale) != (1.0, 1.0, 1.0):
        cmd += ["--scale", ",".join(f"{x:g}" for x in scale)]
    return cmd


def worker(name: str, scale, label, thickness: float) -> dict:
    """One organ by ``thickwall build`` in a child process; its numbers as a dict."""
    with tempfile.TemporaryDirectory() as tmp:
        path = DATA / name
        if name.startswith("corpus:"):
            sys.path.insert(0, str(SOURCE))
            import nibabel as nib

            from thickwall.phantoms import corpus

            volume, affine = corpus.label_volume(corpus.CORPUS[name[7:]]().truth, 1.5)
            path = Path(tmp) / "organ.nii.gz"
            nib.save(nib.Nifti1Image(volume, affine), path)
        out = Path(tmp) / "wall"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(SOURCE), os.environ.get("PYTHONPATH", "")]))
        t0 = time.perf_counter()
        done = subprocess.run(command(path, scale, label, thickness, out), capture_output=True, text=True, env=env)
        seconds = time.perf_counter() - t0
        child = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            raise RuntimeError(f"{name}: thickwall build exited {done.returncode}: {done.stderr.strip()[-500:]}")
        report = json.loads((out / "report.json").read_text())
    r = report["wall"]
    return {"organ": name, "path": report["path"]["used"], "seconds": seconds,
            "cpu_seconds": child.ru_utime + child.ru_stime, "maxrss_mb": child.ru_maxrss / 1024,
            "valid": bool(report["valid"]), "min_scaled_jacobian": r["scaled_jacobian"]["min"],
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
