#!/usr/bin/env python
"""What a user waits for: ``thickwall`` run as a process, timed against a fixed reference workload.

Run ``python benchmarks/e2e.py`` (about 2 minutes on the 2-core machine); ``run.py`` runs
it first and prints its table before the stage tables. Every figure is also given as a
ratio to the **reference workload** timed in the same run, so that runs on machines of
different speed, or on one machine under different load, can be compared::

    rng = np.random.default_rng(0)
    X = rng.normal(size=(200000, 3)); A = rng.normal(size=(600, 600))
    three times cKDTree(X).query(X[:100000], k=4) and np.linalg.svd(A), timed together, best of two

Rows (the targets are issue 12's, as ratios to the reference):

* ``thickwall --help`` and each subcommand's ``thickwall CMD --help`` (a fresh interpreter; best
  of 3 each): <= 0.14 (issue 24: a subcommand's parser loads no numpy, scipy nor the pipeline);
* ``thickwall build rectum.xyz -t 5.5 -l 3`` (the 40K-point rectum phantom that
  ``thickwall phantom rectum`` writes), with the report: <= 1.1; with ``--no-report``:
  <= 0.7 (best of 2 each, after one untimed build that makes numba compile and cache its
  kernels, so no timed run includes the compile);
* a real CT organ, the README's bladder command on ``../shared/data/bladder_ct_mask.nii.gz``
  (skipped if the file is absent): <= 4;
* the mass-spring offset's particle updates per second (from the rectum build's
  report.json) times the reference seconds: at least 4 times :data:`MSS_TODAY`.

A missed target is reported with the factor by which it is missed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
BLADDER = SHARED / "bladder_ct_mask.nii.gz"
#: MSS particle updates per second x reference seconds "today", as issue 12 measured it: 1.0 M updates/s
#: from ``benchmarks/run.py`` on the 2-core machine where the reference workload takes 3.7 s (before
#: this benchmark existed, so from the issue's numbers, not from a run of the old code); the target is
#: 4 times it.
MSS_TODAY = 1.0e6 * 3.7
#: The subcommands whose ``--help`` is timed (``thickwall.cli.COMMANDS``, listed here so that this
#: file imports nothing of thickwall).
SUBCOMMANDS = ("fit", "build", "compare", "demo", "phantom", "batch", "scene")
TARGETS = {"help": 0.14, **{f"help {c}": 0.14 for c in SUBCOMMANDS}, "report": 1.1, "no_report": 0.7, "real": 4.0}


def reference_workload(repeats: int = 2) -> float:
    """Seconds of the fixed reference workload (best of ``repeats``)."""
    from scipy.spatial import cKDTree
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200000, 3))
    A = rng.normal(size=(600, 600))
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(3):
            cKDTree(X).query(X[:100000], k=4)
            np.linalg.svd(A)
        best = min(best, time.perf_counter() - start)
    return best


def thickwall(*args, check: bool = True) -> float:
    """Seconds of ``python -m thickwall ARGS`` from this checkout, as a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    start = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "thickwall", *map(str, args)], env=env, capture_output=True,
                            text=True)
    seconds = time.perf_counter() - start
    if check and result.returncode != 0:
        raise SystemExit(f"thickwall {' '.join(map(str, args))} failed ({result.returncode}):\n{result.stderr}")
    return seconds


def best(times: int, *args) -> float:
    return min(thickwall(*args) for _ in range(times))


def measure(work: Path) -> dict:
    """Every row's seconds (and the MSS rate), the reference first."""
    rows = {"reference": reference_workload()}
    rows["help"] = best(3, "--help")
    for command in SUBCOMMANDS:
        rows[f"help {command}"] = best(3, command, "--help")
    rectum = work / "rectum.xyz"
    thickwall("phantom", "rectum", "-o", rectum, "-q")
    build = ("build", rectum, "-t", "5.5", "-l", "3", "-q", "--overwrite")
    thickwall(*build, "-o", work / "warm", "--no-report")  # numba compiles and caches here, untimed
    rows["no_report"] = best(2, *build, "-o", work / "plain", "--no-report")
    rows["report"] = best(2, *build, "-o", work / "full")
    offset = json.loads((work / "full" / "report.json").read_text())["wall"]["offset"]
    rows["mss_updates_per_s"] = offset.get("particle_updates_per_second")
    if rows["mss_updates_per_s"] is None:
        # the default method is not the MSS: its rate from a build that asks for it
        rows["mss"] = best(2, *build, "-o", work / "mss", "--no-report", "--method", "mss")
        offset = json.loads((work / "mss" / "report.json").read_text())["wall"]["offset"]
        rows["mss_updates_per_s"] = offset.get("particle_updates_per_second")
    if BLADDER.is_file():
        rows["real"] = thickwall("build", BLADDER, "--label", "1", "-t", "3.5", "-l", "2", "-o", work / "bladder",
                                 "-q")
    return rows


def verdict(ratio: float, target: float, higher_is_better: bool = False) -> str:
    if (ratio >= target) if higher_is_better else (ratio <= target):
        return "yes"
    factor = target / ratio if higher_is_better else ratio / target
    return f"no: missed by {factor:.2f}x"


def markdown(rows: dict) -> str:
    ref = rows["reference"]
    lines = [f"Reference workload (kd-tree queries and an SVD, best of two): **{ref:.2f} s**; each time below is "
             "also given as a multiple of it.", "",
             "| what the user runs | seconds | x reference | target | met |", "|---|---|---|---|---|"]
    names = {"help": "`thickwall --help`", **{f"help {c}": f"`thickwall {c} --help`" for c in SUBCOMMANDS},
             "report": "`thickwall build rectum.xyz -t 5.5 -l 3` (40K points, with report.html)",
             "no_report": "the same with `--no-report`",
             "real": "real CT organ: `thickwall build ../shared/data/bladder_ct_mask.nii.gz --label 1 -t 3.5 -l 2`"}
    if "mss" in rows:
        names["mss"] = "the same with `--no-report --method mss` (the paper's mass-spring offset)"
    for key, name in names.items():
        if key not in rows:
            lines.append(f"| {name} | skipped (no {BLADDER.name}) | | <= {TARGETS[key]}x | |")
            continue
        ratio = rows[key] / ref
        if key not in TARGETS:                       # timed for the rate below, no target of its own
            lines.append(f"| {name} | {rows[key]:.2f} | {ratio:.2f} | (its update rate below) | |")
            continue
        lines.append(f"| {name} | {rows[key]:.2f} | {ratio:.2f} | <= {TARGETS[key]}x | {verdict(ratio, TARGETS[key])} |")
    pups = rows.get("mss_updates_per_s")
    if pups:
        ratio = pups * ref / MSS_TODAY
        lines.append(f"| MSS particle updates per second (rectum build) | {pups / 1e6:.2f} M/s | {pups * ref / 1e6:.2f} M "
                     f"per reference | >= 4x today's ({4 * MSS_TODAY / 1e6:.1f} M per reference) | "
                     f"{verdict(ratio, 4.0, higher_is_better=True)} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    start = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="thickwall-e2e-"))
    try:
        rows = measure(work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("## 0. End to end, as the user runs it\n")
    print(markdown(rows))
    print(f"End-to-end rows took {time.perf_counter() - start:.0f} s; load average {os.getloadavg()[0]:.2f} at "
          "the end (1 min).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
