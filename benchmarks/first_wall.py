#!/usr/bin/env python
"""One stage timed: an input's first wall, as ``thickwall build`` builds it before any retry.

``python benchmarks/first_wall.py FILE -t D -l N [--scale X,Y,Z] [--method M] [--repeat K]``
runs :func:`thickwall.api.build` in this process with build's retries switched off (the
acceptance rules :func:`thickwall.pipeline.acceptance.method_reason` and ``refine_reason``
replaced by ones that never ask for another wall), so that it times the read, the outer
surface and the first wall alone, the stage the offset's own speed decides. Each run prints
its seconds, the wall's scaled Jacobians and a hash of its points (equal hashes: bit for bit
the same wall), beside the reference workload of ``benchmarks/e2e.py`` timed first, so that
runs on machines of different speed compare. Run it from the project root; ``PYTHONPATH``
picks the source to time (``PYTHONPATH=/path/to/worktree/src``), to set two versions side
by side. The shared real rectum as issue 21 builds it::

    python benchmarks/first_wall.py ../shared/data/rectum_sigmoid_open.vtk -t 5.5 -l 3 --scale 0.8,0.8,1
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from e2e import reference_workload  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("file")
    parser.add_argument("-t", "--thickness", type=float, required=True)
    parser.add_argument("-l", "--layers", type=int, default=3)
    parser.add_argument("--scale", help="X,Y,Z factors, as build's --scale")
    parser.add_argument("--method", default="geometric")
    parser.add_argument("--repeat", type=int, default=1, help="builds in a row (the first may compile kernels)")
    args = parser.parse_args(argv)

    import thickwall
    import thickwall.pipeline.acceptance as acceptance
    from thickwall import api

    acceptance.method_reason = lambda report: ""
    acceptance.refine_reason = lambda report, stage_report, finer=False: ""
    logging.basicConfig(level=logging.ERROR)
    options = {}
    if args.scale:
        options["scale"] = tuple(float(x) for x in args.scale.split(","))
    reference = reference_workload()
    print(f"# thickwall from {Path(thickwall.__file__).parent}; {args.file}; nproc {os.cpu_count()}; "
          f"load average {os.getloadavg()[0]:.2f}; reference workload {reference:.2f} s", flush=True)
    for _ in range(args.repeat):
        start = time.perf_counter()
        built = api.build(args.file, args.thickness, args.layers, method=args.method, allow_invalid=True, **options)
        seconds = time.perf_counter() - start
        sj = built.report["wall"].get("scaled_jacobian", {})
        digest = hashlib.sha1(built.mesh.points.tobytes()).hexdigest()[:12]
        print(json.dumps({"seconds": round(seconds, 2), "x_reference": round(seconds / reference, 2),
                          "cells": int(len(built.mesh.hexahedra)), "min_sj": sj.get("min"),
                          "share_sj_ge_0.5": sj.get("share_ge_0.5"), "points_sha1": digest}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
