"""The outer surface: the B-spline fitted and sampled, or the input surface remeshed into quads."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..surface.bspline import BSplineSurface
from ..errors import GeometryError
from ..surface.fit import FitResult, distance_stats, fit_surface
from ..mesh.geometry import closest_points
from ..mesh import QuadSurface, TriangleSurface
from ..surface.sample import DEFAULT_SPACING, MAX_SAMPLES, check_sample_count, dense_samples, sample_quads
from ..surface.project import project as project_on_spline
from ..surface.quadsample import project_onto_quads, quad_samples
from ..surface.remesh import Remeshed, remesh_quads
from ..mesh.cloud import oriented_normals
from ..mesh.reconstruct import decimated, poisson_surface, smoothed_rims, trim_unsupported, unsupported_regions
from ..mesh.topology import boundary_components
from ..mesh.validate import surface_defects

from .prepare import Prepared, prepare

log = logging.getLogger(__name__)

__all__ = ["REFERENCE_MIN_SPACING", "reference_spacing", "FitStage", "fit_stage", "check_remesh_count",
           "on_remesh_path", "spline_cap"]

#: The reference triangulation (thickness measures, lumen casts) is 4 times finer than the
#: quads, but no finer than this (mm): its chord error, h^2 / (8 R), is then below 3 um
#: wherever the radius of curvature R exceeds 2.5 mm, and finer only costs time (a
#: query's candidate triangles grow as 1 / h).
REFERENCE_MIN_SPACING = 0.25


def reference_spacing(spacing: float) -> float:
    """Edge of the reference triangulation under quads of ``spacing`` mm."""
    return max(spacing / 4, min(spacing, REFERENCE_MIN_SPACING))


@dataclass(frozen=True)
class FitStage:
    """The outer quad surface, and what it came from: a fitted B-spline or a remeshed surface.

    ``fit`` is None on the remesh path (``path == "remesh"``), which has no spline; use
    :meth:`project` and :meth:`dense_samples`, which work on both paths.
    """

    prepared: Prepared
    fit: FitResult | None
    outer: QuadSurface
    spacing: float
    outer_reference: TriangleSurface
    seconds: dict = field(default_factory=dict)
    path: str = "bspline"
    report: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.report and self.fit is not None:
            object.__setattr__(self, "report", self.fit.report)

    @property
    def surface(self) -> BSplineSurface:
        """The fitted B-spline (GeometryError on the remesh path, which has none)."""
        if self.fit is None:
            raise GeometryError("this outer surface was remeshed from the input triangles, not fitted: it has no "
                                "B-spline (use --path bspline for one)")
        return self.fit.surface

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest points of ``points`` (n, 3) on the outer surface, and its outward unit normals there.

        On the B-spline path, foot points on the spline; on the remesh path, closest
        points on the outer quads (split into triangles), normals interpolated from the
        nodes'.

        Returns
        -------
        points, normals : (n, 3) float arrays
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self.fit is None:
            return project_onto_quads(self.outer, self.outer_reference, points)
        uv, closest = project_on_spline(self.surface, points)
        return closest, self.surface.normals(uv[:, 0], uv[:, 1])

    def dense_samples(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        """Samples of the outer surface about ``spacing`` mm apart and their outward unit normals.

        Returns
        -------
        points, normals : (r, 3) float arrays

        Raises
        ------
        GeometryError
            If there would be more than ``MAX_SAMPLES``.
        """
        if self.fit is None:
            lengths = np.linalg.norm(self.outer.points[self.outer.quads]
                                     - np.roll(self.outer.points[self.outer.quads], -1, axis=1), axis=2)
            count = float(np.sum(np.ceil(lengths.max(axis=1) / spacing) ** 2))
            if count > MAX_SAMPLES:
                raise GeometryError(f"sampling the outer surface every {spacing:.2g} mm needs {count:.3g} samples "
                                    f"(at most {MAX_SAMPLES}); choose a thicker wall")
            return quad_samples(self.outer, spacing)
        check_sample_count(self.surface, spacing, f"samples every {spacing:.2g} mm", "choose a thicker wall")
        points, normals, _ = dense_samples(self.surface, spacing)
        return points, normals


def fit_stage(prepared: Prepared, spacing: float = DEFAULT_SPACING, progress=None) -> FitStage:
    """The outer quad surface at ``spacing`` mm: a fitted B-spline sampled, or the input remeshed."""
    if prepared.path == "remesh":
        return _remesh_stage(prepared, spacing)
    t0 = time.perf_counter()
    fitted = fit_surface(prepared.points, prepared.topology, prepared.rims, progress=progress)
    t1 = time.perf_counter()
    fine_spacing = reference_spacing(spacing)
    check_sample_count(fitted.surface, fine_spacing,
                       f"quads of {spacing:g} mm (on a reference of {fine_spacing:.2g} mm)")
    outer = sample_quads(fitted.surface, spacing)
    folds = surface_defects(outer.triangles(), len(outer.points)).misoriented_edges
    if len(folds):
        # Neighbouring quads facing opposite ways: the spline folds over (its normal turns
        # round), and no wall under it can be valid.
        where = outer.points[folds[:, 0]].mean(axis=0)
        log.warning("the fitted surface folds over at %d quad edges, around (%s) mm; a wall built on it will "
                    "have inverted cells there", len(folds), ", ".join(f"{c:.1f}" for c in where))
    fine = sample_quads(fitted.surface, fine_spacing)
    reference = TriangleSurface(fine.points, fine.triangles())
    report = fitted.report
    if prepared.surface is None and prepared.topology == "sphere":
        report = {**report, "unsupported": spline_cap(reference, prepared.points[fitted.weights > 0])}
    t2 = time.perf_counter()
    return FitStage(prepared, fitted, outer, float(spacing), reference, {"fit": t1 - t0, "sample": t2 - t1},
                    report=report)


def spline_cap(reference: TriangleSurface, points: np.ndarray) -> dict:
    """Where a closed spline fitted to a cloud caps a cut: the regions of its fine
    ``reference`` that no point of ``points`` (its inliers) supports, by the rule a
    reconstruction is trimmed by (:func:`thickwall.mesh.reconstruct.unsupported_regions`).

    A closed spline lies over a cloud's cut end as a cap, and a wall under it is walled
    where the organ is not (on held-out clouds of a cut S-shaped rectum, a valid wall 1 mm RMS
    from the true surface, 76-81 % on target). ``regions`` > 0 makes the wall worth building
    on the remesh path, whose reconstruction is trimmed open there
    (:func:`thickwall.pipeline.acceptance.refine_reason`, :func:`~thickwall.pipeline.acceptance.rank`).

    Returns
    -------
    dict
        ``regions``, ``share`` (of the reference's area), ``radius_mm`` (the support radius).
    """
    from scipy.spatial import cKDTree

    found = unsupported_regions(reference, cKDTree(np.asarray(points, float)))[1]
    if found["regions"]:
        log.info("the closed spline caps %d region%s that no point supports (%.1f %% of it, farther than %.2g mm "
                 "from the points): a cut end", found["regions"], "" if found["regions"] == 1 else "s",
                 100 * found["share"], found["radius_mm"])
    return {"regions": found["regions"], "share": found["share"], "radius_mm": found["radius_mm"]}


def check_remesh_count(surface: TriangleSurface, spacing: float) -> None:
    """Raise GeometryError if remeshing ``surface`` at ``spacing`` mm takes over ``MAX_SAMPLES`` points.

    The finest sampling the remesh path makes is its reference triangulation
    (:func:`reference_spacing`): about ``area / h**2`` nodes for an edge ``h``. Checked
    before any remeshing, so a spacing far too fine for the organ is refused at once
    rather than after minutes and gigabytes.
    """
    corners = surface.points[surface.triangles]
    area = 0.5 * float(np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                                      axis=1).sum())
    fine = reference_spacing(spacing)
    count = area / fine ** 2
    if not count <= MAX_SAMPLES:
        raise GeometryError(f"quads of {spacing:g} mm (on a reference of {fine:.2g} mm) would take about {count:.2g} "
                            f"points on an organ of {area:.3g} mm2, more than {MAX_SAMPLES:.2g}; choose a coarser "
                            "spacing")


def _remesh_stage(prepared: Prepared, spacing: float) -> FitStage:
    """The remesh path's stage, with the distances between the input and the outer quads."""
    t0 = time.perf_counter()
    check_remesh_count(prepared.surface, spacing)
    remeshed: Remeshed = remesh_quads(prepared.surface, spacing)
    t1 = time.perf_counter()
    outer, source = remeshed.outer, remeshed.source
    used = source.points[np.unique(source.triangles)]
    to_outer = closest_points(used, remeshed.reference.points, remeshed.reference.triangles)[0]
    to_input = closest_points(outer.points, source.points, source.triangles)[0]
    report = {"path": "remesh", "topology": prepared.topology,
              "open_boundaries": len(boundary_components(source.triangles, len(source.points))),
              "distance": "input vertex -> outer quads; and outer node -> input surface (exact closest points)",
              "data_to_surface_inliers": {**distance_stats(to_outer), "p99": float(np.percentile(to_outer, 99))},
              "surface_to_data": distance_stats(to_input), "seconds_total": t1 - t0}
    log.info("remeshed %d triangles into %d quads of about %.2g mm", len(prepared.surface.triangles),
             len(outer.quads), spacing)
    return FitStage(prepared, None, outer, float(spacing), remeshed.reference,
                    {"fit": t1 - t0, "sample": time.perf_counter() - t1}, "remesh", report)


def on_remesh_path(stage: FitStage) -> Prepared:
    """The input of a B-spline-path ``stage`` made ready for the remesh path.

    A triangle surface (a cut surface capped by ``topology="sphere"``) is its own; a closed
    organ's point cloud is reconstructed into one through its inlier points, oriented by
    the fitted spline's normals (:func:`thickwall.mesh.reconstruct.poisson_surface`). Where
    the points stop (a cloud of an organ cut at one end or both), the reconstruction's caps
    over the cuts are trimmed off (:func:`thickwall.mesh.reconstruct.trim_unsupported`), the
    points reconstructed again with normals oriented from themselves (at once, without the
    reconstruction along the spline's normals, where the spline caps a region that no point
    supports: ``stage.report["unsupported"]``, :func:`spline_cap`)
    (:func:`thickwall.mesh.cloud.oriented_normals`), decimated to the edges a segmentation's
    surface has (:func:`thickwall.mesh.reconstruct.decimated`), its rims smoothed
    (:func:`thickwall.mesh.reconstruct.smoothed_rims`), and prepared as a cut surface
    given as a file is (:func:`prepare`): its rims stay open, the wall open at each.

    Raises
    ------
    GeometryError
        For a cloud fitted as a cut tube (no closed surface to reconstruct).
    """
    prepared = stage.prepared
    if prepared.surface is not None:
        return replace(prepared, path="remesh")
    if prepared.topology != "sphere" or stage.fit is None:
        raise GeometryError("only the points of a closed organ are reconstructed into a surface for the remesh path")
    inliers = prepared.points[stage.fit.weights > 0]
    guide = stage.project(inliers)[1]
    log.info("reconstructing a surface through the %d inlier points (screened Poisson) for the remesh path",
             len(inliers))
    capped = stage.report.get("unsupported", {}).get("regions", 0)
    if not capped:
        surface, trimmed = trim_unsupported(poisson_surface(inliers, guide), inliers)
        if not trimmed["regions"]:
            return replace(prepared, path="remesh", surface=surface)
    # Cut ends: the closed spline's normals turn along the organ near the poles it puts on
    # them (and over a cup it may lie on the points twice), so the points are oriented again
    # (their own normal lines where the spline's turn away, signs chosen along the sheet
    # against the spline's by a minimum cut) and reconstructed again. Where the spline itself
    # caps a region no point supports (:func:`spline_cap`), the points stop there, and the
    # reconstruction along the spline's normals is skipped: in 28 held-out builds of cut clouds
    # whose spline capped, it was trimmed at a cut every time, only to say that they stop.
    normals = oriented_normals(inliers, guide, float(stage.fit.report["data_to_surface_inliers"]["rms"]))
    if capped:
        log.info("the closed spline caps %d region%s where no point lies: reconstructing with normals oriented "
                 "from the points", capped, "" if capped == 1 else "s")
    else:
        log.info("the points stop at %d cut end%s: reconstructing again with normals oriented from the points",
                 trimmed["regions"], "" if trimmed["regions"] == 1 else "s")
    surface, trimmed = trim_unsupported(poisson_surface(inliers, normals), inliers)
    if not trimmed["regions"]:
        return replace(prepared, path="remesh", surface=surface)
    # Its rims at the octree's cells would stay so through the remesh: collapsed and smoothed first.
    opened = prepare(smoothed_rims(decimated(surface)), route="remesh")
    return replace(opened, points=prepared.points, source=prepared.source)
