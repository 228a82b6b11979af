#!/usr/bin/env python
"""Benchmarks of thickwall: per-stage time and memory, a comparison with Gmsh, and targets.

Run ``python benchmarks/run.py``; it prints every table to stdout and needs nothing else
(gmsh, the optional ``bench`` dependency, only for its row of the comparison). It starts
with :mod:`e2e` (``thickwall`` timed as a process, as ratios to a reference workload);
``--e2e-only`` (or ``--quick``) stops there.

Each measurement runs in a fresh worker process (this script, ``--worker ...``), one
after another, so that ``ru_maxrss`` is that run's own high-water mark and runs do not
compete for the CPUs. Inside a worker every stage is run twice:

* a **timing pass** through the pipeline itself: ``pipeline.fit_stage`` and
  ``pipeline.build_wall`` time their own steps with ``time.perf_counter`` (their
  ``seconds``), read, parameterise and write are timed here; tracemalloc is off.
  ``maxrss`` (``resource.getrusage(RUSAGE_SELF).ru_maxrss``, the whole process'
  high-water mark so far) is read after each call, so fit and sample share the value
  read after ``fit_stage``, and offset, hexahedra and quality the one after ``build_wall``;
* a **memory pass** with ``tracemalloc`` on, stage by stage: the peak of Python-tracked
  allocations (numpy arrays included) *during* the stage, above what was allocated
  when it started. tracemalloc slows Python-heavy code several fold, hence the
  separate pass. There the mass-spring offset runs at most ``MEMORY_PASS_MSS_STEPS``
  steps (its arrays are allocated in the first steps and reused, so more steps add
  time, not memory), with the per-node thickness that build_wall planned in the
  timing pass (the lumen-width ray casts of that plan are in the offset time only).

Nothing is tuned: every library option is left at its default (except the step cap of
the memory pass above).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import logging
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

# Benchmark the checkout this script is in, not whatever thickwall is installed.
SOURCE = Path(__file__).resolve().parents[1] / "src"
sys.path.insert(0, str(SOURCE))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import e2e  # noqa: E402  (beside this file)

POINT_SIZES = (10_000, 40_000, 160_000)
QUAD_TARGETS = (5_000, 20_000, 80_000)
NOISE, OUTLIERS, SEED = 0.3, 0.01, 0
RECTUM_D, ELLIPSOID_D, ELLIPSOID_THIN_D, LAYERS = 5.5, 5.0, 3.0, 3
MEMORY_PASS_MSS_STEPS = 30
EXPONENT_LIMIT = 1.15
TARGET_BUILD_S, TARGET_FIT_S, TARGET_PUPS, TARGET_RSS_MB = 3.0, 0.5, 5e6, 1024.0

POINT_STAGES = ("read", "parameterise", "fit", "sample", "offset", "hexahedra", "quality", "write")
SPACING_STAGES = ("sample", "offset", "hexahedra", "quality", "write")
BUILD_STAGES = ("fit", "sample", "offset", "hexahedra", "quality")
# Which sweep gives each stage's growth exponent: the input stages grow with the points,
# the rest with the quads (at the default spacing the quad count does not depend on the points).
EXPONENT_SWEEP = {"read": "points", "parameterise": "points", "fit": "points", "sample": "quads",
                  "offset": "quads", "hexahedra": "quads", "quality": "quads", "write": "quads"}


def maxrss_mb() -> float:
    """Process high-water resident set (ru_maxrss is in KiB on Linux), MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ------------------------------------------------------------------------------ workers

class Stages:
    """Per-stage results: seconds and maxrss (timing pass), traced MiB (memory pass)."""

    def __init__(self):
        self.result = {}

    def record(self, name, seconds, rss):
        self.result.setdefault(name, {}).update(seconds=float(seconds), maxrss_mb=rss)

    def run(self, name, fn, *args, **kwargs):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        self.record(name, time.perf_counter() - t0, maxrss_mb())
        return out

    def trace(self, name, fn, *args, **kwargs):
        start, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        out = fn(*args, **kwargs)
        _, peak = tracemalloc.get_traced_memory()
        self.result.setdefault(name, {})["traced_mb"] = (peak - start) / 2**20
        return out


def _sample(surface, spacing):
    """The outer quads and the fine reference triangulation, as pipeline.fit_stage makes them."""
    from thickwall.mesh import TriangleSurface
    from thickwall.pipeline import reference_spacing
    from thickwall.surface.sample import sample_quads
    outer = sample_quads(surface, spacing)
    fine = sample_quads(surface, reference_spacing(spacing))
    return outer, TriangleSurface(fine.points, fine.triangles())


def _offset(surface, outer, spacing, node_thickness, thickness, max_steps=MEMORY_PASS_MSS_STEPS):
    """The mass-spring part of build_wall (the thickness plan is given; memory pass: step cap)."""
    from thickwall.wall.offset import MSSOptions, offset_mss
    from thickwall.surface.sample import dense_samples
    samples, normals, _ = dense_samples(surface, min(spacing / 2, thickness / 5))
    return offset_mss(outer, node_thickness, samples, normals, MSSOptions(max_steps=max_steps))


def _wall_timed(st, stage, tmp, tag, warm_rerun=False):
    """Timing pass of offset -> hexahedra -> quality (pipeline.build_wall's own seconds) and write."""
    from thickwall.export import write
    from thickwall.wall.offset import MSSOptions
    from thickwall.pipeline import build_wall
    wall = build_wall(stage, RECTUM_D, LAYERS, "mss")
    rss = maxrss_mb()
    for name, key in (("offset", "offset"), ("hexahedra", "hexmesh"), ("quality", "quality")):
        st.record(name, wall.report["seconds"][key], rss)
    st.run("write", write, Path(tmp) / f"wall_{tag}.vtu", wall.mesh)
    r, off = wall.report, wall.report["offset"]
    facts = {"quads": int(len(stage.outer.quads)), "nodes": int(len(wall.mesh.points)), "cells": r["cells"],
             "inverted_cells": r["inverted_cells"], "min_sj": r["scaled_jacobian"]["min"],
             "within_10pct": r["thickness"]["share_within_10pct"], "mean_thickness": r["thickness"]["mean"],
             "capped_share": r.get("capped", {}).get("capped_share", 0.0),
             "mss_steps": off["steps"], "mss_converged": off["converged"], "mss_seconds": off["seconds"],
             "mss_pups": off["particle_updates_per_second"], "mss_inverted_quads": off["inverted_quads"]}
    if warm_rerun:
        # The first compiled call in a process also loads numba's cached kernels (~0.15 s):
        # the same MSS once more gives the steady rate a cohort run sees after its first organ.
        _, again = _offset(stage.surface, stage.outer, stage.spacing, wall.node_thickness, RECTUM_D,
                           MSSOptions().max_steps)
        facts["mss_pups_warm"] = again.particle_updates_per_second
    return wall, facts


def _wall_traced(st, stage, wall, tmp, tag):
    """Memory pass of offset -> hexahedra -> quality -> write, stage by stage."""
    from thickwall.export import write
    from thickwall.wall.hexmesh import build_hexmesh
    from thickwall.wall.quality import wall_quality
    outer = stage.outer
    inner, _ = st.trace("offset", _offset, stage.surface, outer, stage.spacing, wall.node_thickness, RECTUM_D)
    mesh = st.trace("hexahedra", build_hexmesh, outer, inner, LAYERS)
    st.trace("quality", wall_quality, mesh, outer, inner, stage.outer_reference, RECTUM_D, stage.spacing)
    st.trace("write", write, Path(tmp) / f"wall_{tag}_traced.vtu", wall.mesh)


def worker_points(n_points: int) -> dict:
    """All stages of the rectum for one cloud size at the default spacing."""
    from thickwall import io, phantoms
    from thickwall.surface.fit import fit_surface
    from thickwall.surface.parameterise import parameterise
    from thickwall.pipeline import fit_stage, prepare
    from thickwall.surface.sample import DEFAULT_SPACING

    cloud = phantoms.sample_cloud(phantoms.rectum(), n_points, noise=NOISE, outliers=OUTLIERS, seed=SEED)
    out = {"points": n_points, "spacing": DEFAULT_SPACING, "maxrss_mb_before": maxrss_mb()}
    st = Stages()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rectum.xyz"
        np.savetxt(path, cloud.points, fmt="%.6f")
        # Timing pass: the pipeline itself (fit_stage and build_wall time their own steps).
        prepared = st.run("read", lambda p: prepare(io.read(p)), path)
        st.run("parameterise", parameterise, prepared.points, prepared.topology, prepared.rims)
        stage = fit_stage(prepared)
        rss = maxrss_mb()
        st.record("fit", stage.seconds["fit"], rss)
        st.record("sample", stage.seconds["sample"], rss)
        wall, facts = _wall_timed(st, stage, tmp, "time", warm_rerun=True)
        out.update(facts)
        out["maxrss_mb_timing_pass"] = maxrss_mb()
        out["fit_report"] = {k: stage.fit.report.get(k) for k in ("control_net", "iterations", "seconds_parameterise")}
        out["fit_rms"] = stage.fit.report["data_to_surface_inliers"]["rms"]
        # Memory pass: the same stages one by one under tracemalloc.
        tracemalloc.start()
        st.trace("read", lambda p: prepare(io.read(p)), path)
        st.trace("parameterise", parameterise, prepared.points, prepared.topology, prepared.rims)
        st.trace("fit", fit_surface, prepared.points, prepared.topology, prepared.rims)
        st.trace("sample", _sample, stage.surface, stage.spacing)
        _wall_traced(st, stage, wall, tmp, "memory")
        tracemalloc.stop()
    out["stages"] = st.result
    out["maxrss_mb_end"] = maxrss_mb()
    return out


def worker_spacing() -> dict:
    """Fit the 40K rectum once; sample/offset/hexahedra/quality/write at three spacings."""
    from thickwall import phantoms
    from thickwall.pipeline import fit_stage, prepare
    from thickwall.surface.sample import DEFAULT_SPACING

    phantom = phantoms.rectum()
    cloud = phantoms.sample_cloud(phantom, 40_000, noise=NOISE, outliers=OUTLIERS, seed=SEED)
    base = fit_stage(prepare(cloud))
    area = phantoms.surface_area(phantom.truth)
    # The sampler keeps n_u (set by the widest ring) on every row, so narrow parts get
    # smaller quads than spacing^2: measure quads per (area / spacing^2) once, at the default.
    density = len(base.outer.quads) * DEFAULT_SPACING**2 / area
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for target in QUAD_TARGETS:
            spacing = math.sqrt(density * area / target)
            st = Stages()
            outer, reference = st.run("sample", _sample, base.surface, spacing)
            stage = dataclasses.replace(base, outer=outer, spacing=float(spacing), outer_reference=reference,
                                        seconds={})
            wall, facts = _wall_timed(st, stage, tmp, f"{target}")
            tracemalloc.start()
            st.trace("sample", _sample, base.surface, spacing)
            _wall_traced(st, stage, wall, tmp, f"{target}")
            tracemalloc.stop()
            del wall
            runs.append({"target_quads": target, "spacing": spacing, **facts, "stages": st.result,
                         "maxrss_mb": maxrss_mb()})
    return {"area_mm2": area, "quad_density": density, "runs": runs}


def _gmsh_wall(outer, thickness, layers):
    """Gmsh boundary layer grown inwards from the outer quads: (points, hexahedra, inner nodes, seconds)."""
    import gmsh
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("wall")
        tag = gmsh.model.addDiscreteEntity(2)
        n = len(outer.points)
        gmsh.model.mesh.addNodes(2, tag, np.arange(1, n + 1), outer.points.ravel())
        gmsh.model.mesh.addElementsByType(tag, 3, [], (outer.quads + 1).ravel())
        # The layer grows along the element normals; the outer quads face outwards, so a
        # negative height grows it inwards (checked below by the sign of the distances).
        t0 = time.perf_counter()
        extruded = gmsh.model.geo.extrudeBoundaryLayer([(2, tag)], [layers], [-thickness], recombine=True)
        gmsh.model.geo.synchronize()
        gmsh.model.mesh.generate(3)
        seconds = time.perf_counter() - t0
        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        node_tags = node_tags.astype(np.int64)
        index = np.full(int(node_tags.max()) + 1, -1, np.int64)
        index[node_tags] = np.arange(len(node_tags))
        points = coords.reshape(-1, 3)
        types, _, element_nodes = gmsh.model.mesh.getElements(3)
        hexa = [np.asarray(nodes, np.int64).reshape(-1, 8) for ty, nodes in zip(types, element_nodes) if ty == 5]
        other = int(sum(len(nodes) for ty, nodes in zip(types, element_nodes) if ty != 5))
        hexa = index[np.concatenate(hexa)] if hexa else np.zeros((0, 8), np.int64)
        tops = [t for d, t in extruded if d == 2]
        inner_tags = np.concatenate([gmsh.model.mesh.getNodes(2, t, includeBoundary=True)[0] for t in tops])
        inner = index[np.unique(inner_tags.astype(np.int64))]
        return points, hexa, inner, seconds, other
    finally:
        gmsh.finalize()


def _judge(method, seconds, points, hexa, inner_points, outer, thickness, note=""):
    from thickwall.mesh import geometry
    from thickwall.wall.quality import scaled_jacobians, thickness_table
    sj = scaled_jacobians(points, hexa)
    tri = outer.triangles()
    dist = geometry.closest_points(inner_points, outer.points, tri)[0]
    signed = geometry.signed_distances(inner_points, outer.points, tri)
    table = thickness_table(dist, thickness)
    return {"method": method, "seconds": seconds, "cells": int(len(hexa)), "inverted": int(np.sum(sj <= 0)),
            "min_sj": float(sj.min()), "within_5pct": table["share_within_5pct"],
            "within_10pct": table["share_within_10pct"], "inside_share": float(np.mean(signed < 0)),
            "note": note}


def worker_warmup() -> dict:
    """A small wall, so that numba's kernels are compiled and cached before anything is timed."""
    from thickwall import phantoms
    from thickwall.pipeline import build_wall, fit_stage, prepare
    t0 = time.perf_counter()
    stage = fit_stage(prepare(phantoms.sample_cloud(phantoms.sphere(), 3000, seed=SEED)), spacing=4.0)
    build_wall(stage, 2.0, 2, "mss")
    return {"seconds": time.perf_counter() - t0}


def worker_compare() -> dict:
    """Normal extrusion, Gmsh boundary layer and MSS on the same outer quads."""
    from thickwall import phantoms
    from thickwall.wall.hexmesh import build_hexmesh
    from thickwall.wall.offset import offset_normal
    from thickwall.pipeline import build_wall, fit_stage, prepare

    from thickwall.errors import ThickwallError

    # The thin ellipsoid is 7 mm thick: a 5 mm wall leaves no lumen (thickwall refuses it),
    # so it is also walled at 3 mm, which leaves one in its middle.
    cases = [("thin_ellipsoid", phantoms.thin_ellipsoid, ELLIPSOID_D, 0.0, 0.0),
             ("thin_ellipsoid", phantoms.thin_ellipsoid, ELLIPSOID_THIN_D, 0.0, 0.0),
             ("rectum", phantoms.rectum, RECTUM_D, NOISE, OUTLIERS)]
    stages = {}
    try:
        import gmsh
        gmsh_version = gmsh.__version__
    except Exception as err:  # noqa: BLE001 - any import failure means: no gmsh row
        gmsh, gmsh_version = None, f"not importable ({type(err).__name__}: {err})"
    out = {"gmsh": gmsh_version, "cases": []}
    for name, phantom, thickness, noise, outliers in cases:
        if name not in stages:
            cloud = phantoms.sample_cloud(phantom(), 40_000, noise=noise, outliers=outliers, seed=SEED)
            stages[name] = fit_stage(prepare(cloud))
        stage = stages[name]
        outer = stage.outer
        rows = []
        t0 = time.perf_counter()
        inner = offset_normal(outer, np.full(len(outer.points), thickness))
        mesh = build_hexmesh(outer, inner, LAYERS)
        seconds = time.perf_counter() - t0
        rows.append(_judge("normal extrusion (thickwall offset_normal)", seconds, mesh.points, mesh.hexahedra,
                           mesh.points[mesh.inner_nodes], outer, thickness))
        if gmsh is None:
            rows.append({"method": "gmsh boundary layer", "skipped": f"gmsh {gmsh_version}"})
        else:
            try:
                points, hexa, inner_nodes, seconds, other = _gmsh_wall(outer, thickness, LAYERS)
                note = f"{other} non-hex elements" if other else ""
                if len(hexa) == 0:
                    rows.append({"method": f"gmsh {gmsh_version} boundary layer", "skipped": "no hexahedra"})
                else:
                    rows.append(_judge(f"gmsh {gmsh_version} extrudeBoundaryLayer", seconds, points, hexa,
                                       points[inner_nodes], outer, thickness, note))
            except Exception as err:  # noqa: BLE001 - a failing gmsh is a result, not a crash
                rows.append({"method": f"gmsh {gmsh_version} boundary layer",
                             "skipped": f"failed: {type(err).__name__}: {err}"})
        try:
            wall = build_wall(stage, thickness, LAYERS, "mss")
        except ThickwallError as err:          # a refusal is thickwall's answer for this case
            rows.append({"method": "thickwall mss (build_wall)", "skipped": f"refused: {err}"})
        else:
            vs_target = wall.report.get("thickness_vs_target", {})
            s = wall.report["seconds"]
            off = wall.report["offset"]
            rows.append(_judge("thickwall mss (build_wall)", s["offset"] + s["hexmesh"], wall.mesh.points,
                               wall.mesh.hexahedra, wall.mesh.points[wall.mesh.inner_nodes], outer, thickness,
                               f"{off['steps']} steps, converged {off['converged']}; thickness capped at "
                               f"{wall.report.get('capped', {}).get('capped_share', 0.0):.1%} of nodes, "
                               f"{vs_target.get('share_within_10pct', float('nan')):.3f} within 10 % "
                               "of its capped target"))
        out["cases"].append({"name": name, "thickness": thickness, "points": 40_000, "noise": noise,
                             "outliers": outliers, "quads": int(len(outer.quads)), "spacing": stage.spacing,
                             "fit_rms": stage.fit.report["data_to_surface_inliers"]["rms"], "rows": rows})
    return out


# ------------------------------------------------------------------------------ driver

def call_worker(*args) -> tuple[dict, list[str]]:
    """Run one worker in a fresh interpreter; returns its JSON and its warning lines."""
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", *map(str, args)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"worker {args} failed (exit {proc.returncode}):\n{proc.stderr[-4000:]}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    return result, result.pop("warnings", [])


def machine() -> list[str]:
    model = "?"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name"))
    except Exception:  # noqa: BLE001
        pass
    try:
        import gmsh
        gmsh_version = gmsh.__version__
    except Exception:  # noqa: BLE001
        gmsh_version = "not importable"
    import scipy
    import thickwall
    return [f"date        {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
            f"cpu         {model}, nproc {os.cpu_count()} (len(sched_getaffinity) {len(os.sched_getaffinity(0))})",
            f"python      {platform.python_version()}  numpy {np.__version__}  scipy {scipy.__version__}  "
            f"gmsh {gmsh_version}  thickwall {thickwall.__version__} ({Path(thickwall.__file__).parent})",
            f"platform    {platform.platform()}",
            "load avg    {:.2f} {:.2f} {:.2f} (1, 5, 15 min, at start)".format(*os.getloadavg())]


def table(headers, rows, title=None):
    cells = [[str(c) for c in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    lines = []
    if title:
        lines += ["", title, ""]
    lines.append("| " + " | ".join(h.ljust(w) for h, w in zip(headers, widths)) + " |")
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in cells:
        lines.append("| " + " | ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths)))
                     + " |")
    print("\n".join(lines))


def exponent(t0, t1, n0, n1):
    if not (t0 > 0 and t1 > 0):
        return float("nan")
    return math.log(t1 / t0) / math.log(n1 / n0)


def fmt_s(x):
    return f"{x:.3f}" if x < 10 else f"{x:.1f}"


def main(e2e_only: bool = False):
    start = time.perf_counter()
    print("# thickwall benchmarks (python benchmarks/run.py)")
    print()
    print("\n".join("    " + line for line in machine()))
    print()
    print(f"Rectum phantom, sample_cloud(noise={NOISE} mm, outliers={OUTLIERS:.0%}, seed={SEED}); wall "
          f"d = {RECTUM_D} mm, {LAYERS} layers, mss offset with default MSSOptions.")
    print("Times: time.perf_counter (pipeline.fit_stage / build_wall's own seconds), tracemalloc off. "
          "traced MiB: tracemalloc peak during the stage above what was allocated at its start (Python "
          f"allocations, numpy arrays included; separate pass, mss capped at {MEMORY_PASS_MSS_STEPS} steps "
          "there). maxrss MiB: getrusage ru_maxrss of the worker process (one fresh process per column) "
          "after the pipeline call that ran the stage (fit_stage for fit+sample, build_wall for "
          "offset+hexahedra+quality): the whole-process high-water mark so far, C/Fortran allocations "
          "and the interpreter included.")
    e2e.main()  # first: what a user runs, as ratios to the reference workload (BENCHMARKS.md leads with it)
    if e2e_only:
        return
    warnings = []
    warm, _ = call_worker("warmup")
    print(f"Compiled kernels: a small wall built first, in its own process, took {warm['seconds']:.1f} s "
          "(on a fresh install numba compiles the MSS kernels there and caches them on disk; every run "
          "below loads them from that cache).")

    points = []
    for n in POINT_SIZES:
        res, warn = call_worker("points", n)
        points.append(res)
        warnings += [f"[points {n}] {w}" for w in warn]
    rows = []
    for stage in POINT_STAGES:
        row = [stage]
        for r in points:
            s = r["stages"][stage]
            row += [fmt_s(s["seconds"]), f"{s['traced_mb']:.1f}", f"{s['maxrss_mb']:.0f}"]
        rows.append(row)
    build = [sum(r["stages"][s]["seconds"] for s in BUILD_STAGES) for r in points]
    rows.append(["build (fit..quality)"] + sum([[fmt_s(b), "", ""] for b in build], []))
    headers = ["stage"] + sum([[f"{n // 1000}K s", "traced MiB", "maxrss MiB"] for n in POINT_SIZES], [])
    table(headers, rows, "## 1a. Stages vs input points (rectum, default spacing "
          f"{points[0]['spacing']} mm)")
    table(["points", "quads", "control net", "fit iterations", "fit rms mm", "parameterise in fit s",
           "mss steps", "converged", "mss Mupd/s", "inverted cells", "min SJ", "mean thickness mm", "within 10 %",
           "maxrss MiB (end of timing pass)"],
          [[r["points"], r["quads"], "x".join(map(str, r["fit_report"]["control_net"])),
            r["fit_report"]["iterations"], f"{r['fit_rms']:.3f}", f"{r['fit_report']['seconds_parameterise']:.3f}",
            r["mss_steps"], r["mss_converged"], f"{r['mss_pups'] / 1e6:.3f}", r["inverted_cells"],
            f"{r['min_sj']:.3f}", f"{r['mean_thickness']:.3f}", f"{r['within_10pct']:.3f}",
            f"{r['maxrss_mb_timing_pass']:.0f}"] for r in points])
    print("\n'fit' is fit_stage's fit_surface call, which runs its own parameterise (its share is listed "
          "above); the 'parameterise' row is a separate call. 'sample' is fit_stage's outer quads plus the "
          "reference triangulation (spacing/4, no finer than 0.25 mm); 'offset' is build_wall's thickness "
          "plan (lumen-width ray casts), dense samples and mass-spring run; 'quality' is build_wall's wall_quality.")

    spacing, warn = call_worker("spacing")
    warnings += [f"[spacing] {w}" for w in warn]
    runs = spacing["runs"]
    rows = []
    for stage in SPACING_STAGES:
        row = [stage]
        for r in runs:
            s = r["stages"][stage]
            row += [fmt_s(s["seconds"]), f"{s['traced_mb']:.1f}", f"{s['maxrss_mb']:.0f}"]
        rows.append(row)
    headers = ["stage"] + sum([[f"{r['quads']} q s", "traced MiB", "maxrss MiB"] for r in runs], [])
    table(headers, rows, "## 1b. Stages vs outer quads (rectum fitted once from 40K points; "
          f"area {spacing['area_mm2']:.0f} mm^2, quads/(area/h^2) = {spacing['quad_density']:.3f} at the default)")
    table(["target quads", "spacing mm", "quads", "cells", "mss steps", "converged", "mss s/step",
           "mss Mupd/s", "inverted cells", "min SJ", "mean thickness mm", "within 10 %", "maxrss MiB"],
          [[r["target_quads"], f"{r['spacing']:.3f}", r["quads"], r["cells"], r["mss_steps"], r["mss_converged"],
            f"{r['mss_seconds'] / r['mss_steps']:.4f}", f"{r['mss_pups'] / 1e6:.3f}", r["inverted_cells"],
            f"{r['min_sj']:.3f}", f"{r['mean_thickness']:.3f}", f"{r['within_10pct']:.3f}",
            f"{r['maxrss_mb']:.0f}"] for r in runs])
    print("\nmean thickness / within 10 %: build_wall's own measure (inner nodes to the reference triangulation), "
          f"vs d = {RECTUM_D} mm.")

    exps = {}
    rows = []

    def sweep_of(stage):
        if EXPONENT_SWEEP[stage] == "points":
            return [(r["points"], r["stages"][stage]["seconds"]) for r in points]
        return [(r["quads"], r["stages"][stage]["seconds"]) for r in runs]

    for stage in EXPONENT_SWEEP:
        series = sweep_of(stage)
        (n0, t0), (n1, t1), (n2, t2) = series
        exps[stage] = exponent(t0, t2, n0, n2)
        rows.append([stage, EXPONENT_SWEEP[stage], f"{n0} -> {n2}", f"{fmt_s(t0)} -> {fmt_s(t1)} -> {fmt_s(t2)}",
                     f"{exponent(t0, t1, n0, n1):.2f}", f"{exponent(t1, t2, n1, n2):.2f}", f"{exps[stage]:.2f}"])
    step = [(r["quads"], r["mss_seconds"] / r["mss_steps"]) for r in runs]
    (n0, t0), (n1, t1), (n2, t2) = step
    per_step = exponent(t0, t2, n0, n2)
    rows.append(["offset, per mss step", "quads", f"{n0} -> {n2}",
                 f"{t0:.4f} -> {t1:.4f} -> {t2:.4f}", f"{exponent(t0, t1, n0, n1):.2f}",
                 f"{exponent(t1, t2, n1, n2):.2f}", f"{per_step:.2f}"])
    table(["stage", "size", "sizes", "seconds (small -> mid -> large)", "small->mid", "mid->large",
           "exponent small->large"], rows,
          "## 1c. Growth exponents: log(t_large / t_small) / log(n_large / n_small) (1.0 linear; n log n over "
          "this range is ~1.09)")
    print("\nThe offset's wall time also depends on how many MSS steps it takes (see 1b); "
          "'per mss step' is the mass-spring run's seconds / steps.")

    compare, warn = call_worker("compare")
    warnings += [f"[compare] {w}" for w in warn]
    for case in compare["cases"]:
        rows = []
        for r in case["rows"]:
            if "skipped" in r:
                rows.append([r["method"], "skipped: " + r["skipped"], "", "", "", "", "", "", ""])
            else:
                rows.append([r["method"], f"{r['seconds']:.4f}", r["cells"], r["inverted"], f"{r['min_sj']:.3f}",
                             f"{r['within_5pct']:.3f}", f"{r['within_10pct']:.3f}", f"{r['inside_share']:.3f}",
                             r["note"]])
        table(["method", "seconds", "cells", "inverted", "min SJ", "within 5 %", "within 10 %", "inner inside",
               "note"], rows,
              f"## 2. {case['name']}: d = {case['thickness']} mm, {LAYERS} layers, {case['quads']} outer quads "
              f"(spacing {case['spacing']} mm; fit of {case['points'] // 1000}K points, noise {case['noise']}, "
              f"outliers {case['outliers']:.0%}, rms {case['fit_rms']:.3f} mm)")
    print("\nseconds: the meshing only (normal: offset_normal + build_hexmesh; gmsh: extrudeBoundaryLayer + "
          "synchronize + generate(3); mss: build_wall's offset + hexmesh seconds, its quality step excluded). "
          "Judged alike: thickwall.quality.scaled_jacobians (inverted: <= 0); thickness = "
          "geometry.closest_points of the innermost-layer nodes to the outer quads' triangles, share within "
          "+-5 % / +-10 % of d; 'inner inside' = share of those nodes inside the outer surface "
          "(signed distance < 0), a check of the growth direction.")

    p40 = points[POINT_SIZES.index(40_000)]
    p160 = points[POINT_SIZES.index(160_000)]
    build40 = sum(p40["stages"][s]["seconds"] for s in BUILD_STAGES)
    fit40 = p40["stages"]["fit"]["seconds"]
    pups, pups_warm = p40["mss_pups"], p40["mss_pups_warm"]
    rss160 = p160["maxrss_mb_timing_pass"]
    rows = [["build of the 40K rectum, 3 layers, default spacing (fit+sample+offset+hexahedra+quality)",
             f"{build40:.2f} s", f"<= {TARGET_BUILD_S} s", "yes" if build40 <= TARGET_BUILD_S else "no"],
            ["fit of the 40K rectum (fit_surface, incl. its parameterise)", f"{fit40:.2f} s",
             f"<= {TARGET_FIT_S} s", "yes" if fit40 <= TARGET_FIT_S else "no"],
            ["MSS particle updates per second (40K build, stepping loop; first run in the process, "
             "where numba loads its kernels / second run)", f"{pups / 1e6:.2f} / {pups_warm / 1e6:.2f} M/s",
             f">= {TARGET_PUPS / 1e6:.0f} M/s", "yes" if pups_warm >= TARGET_PUPS else "no"],
            ["peak memory at 160K points (maxrss of the worker, timing pass)", f"{rss160:.0f} MiB",
             f"<= {TARGET_RSS_MB:.0f} MiB", "yes" if rss160 <= TARGET_RSS_MB else "no"]]
    for stage, e in exps.items():
        rows.append([f"growth exponent of {stage} (vs {EXPONENT_SWEEP[stage]})", f"{e:.2f}",
                     f"<= {EXPONENT_LIMIT}", "yes" if e <= EXPONENT_LIMIT else "no"])
    rows.append(["growth exponent of the offset per MSS step (vs quads)", f"{per_step:.2f}",
                 f"<= {EXPONENT_LIMIT}", "yes" if per_step <= EXPONENT_LIMIT else "no"])
    table(["target", "measured", "target", "met"], rows, "## 3. Targets")
    met = sum(r[-1] == "yes" for r in rows)
    print(f"\n{met} of {len(rows)} targets met.")

    if warnings:
        print("\n## Warnings logged by thickwall during the runs\n")
        seen = {}
        for w in warnings:
            seen[w] = seen.get(w, 0) + 1
        for w, k in seen.items():
            print(f"    {w}" + (f"  (x{k})" if k > 1 else ""))
    print(f"\nTotal benchmark time {time.perf_counter() - start:.0f} s; load average at the end "
          "{:.2f} {:.2f} {:.2f} (1, 5, 15 min).".format(*os.getloadavg()))


class _Collect(logging.Handler):
    """Keeps thickwall's warnings of the timing pass (the memory pass caps the MSS on purpose)."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.lines = []

    def emit(self, record):
        if not tracemalloc.is_tracing():
            self.lines.append(f"{record.levelname} {record.name}: {record.getMessage()}")


def worker(args):
    collect = _Collect()
    logging.getLogger().addHandler(collect)
    logging.getLogger().setLevel(logging.WARNING)
    kind = args[0]
    if kind == "points":
        result = worker_points(int(args[1]))
    elif kind == "spacing":
        result = worker_spacing()
    elif kind == "compare":
        result = worker_compare()
    elif kind == "warmup":
        result = worker_warmup()
    else:
        raise SystemExit(f"unknown worker {kind}")
    result["warnings"] = collect.lines
    print(json.dumps(result, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", nargs="+", help=argparse.SUPPRESS)
    parser.add_argument("--e2e-only", "--quick", action="store_true",
                        help="only the end-to-end rows (benchmarks/e2e.py, about 2 minutes on 2 cores)")
    ns = parser.parse_args()
    if ns.worker:
        worker(ns.worker)
    else:
        main(ns.e2e_only)
