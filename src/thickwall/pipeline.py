"""The whole job as a chain of pure steps, each result kept.

``read -> prepare -> fit -> sample -> offset -> hexmesh -> quality``; writing files is
the command line's business (:mod:`thickwall.cli`), so everything here can be run,
inspected and tested in memory.

Two paths lead to the outer surface (``PATHS``):

* ``bspline`` (the paper's): a closed or cut tensor-product B-spline fitted to the
  points, sampled into a structured quad grid. Point clouds take it: it smooths their
  noise, fills their gaps and is exact on them (0.04 mm RMS on the phantoms).
* ``remesh``: a triangle surface is already the organ; it is remeshed into unstructured
  quads on it (:mod:`thickwall.surface.remesh`), with any number of cut ends left open.
  Triangle surfaces take it by default: no single tensor grid follows cups, tubes whose
  radius changes eightfold, or segments that wind more than a full turn.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .surface.bspline import BSplineSurface
from .errors import GeometryError, InputError
from .surface.fit import MIN_POINTS, FitResult, distance_stats, fit_surface
from .mesh.geometry import closest_points
from .wall.hexmesh import MAX_LAYERS, build_hexmesh, end_labels
from .mesh import Cloud, HexMesh, LabelSurface, QuadSurface, TriangleSurface
from .wall.offset import METHODS, MSSOptions, offset_bspline, offset_mss, offset_normal
from .wall.offset.rims import flatten_rims
from .mesh.cloud import graph_nodes, pieces
from .mesh.nesting import cloud_nesting
from .mesh.sampling import sample_surface
from .wall.quality import wall_quality
from .mesh.repair import fill_small_holes, repair_surface
from .surface.sample import DEFAULT_SPACING, MAX_SAMPLES, check_sample_count, dense_samples, sample_quads
from .surface.project import project as project_on_spline
from .surface.remesh import Remeshed, project_onto_quads, quad_samples, remesh_quads
from .wall.thickness import plan_thickness
from .wall.fe import fe_fields
from .wall.frames import harmonic_direction
from .wall.layers import LayerSpec, layer_spec
from .wall.quadratic import quadratic_jacobians, straighten, to_quadratic
from .wall.thickness_map import map_thickness
from .mesh.topology import boundary_components
from .mesh.validate import surface_defects

log = logging.getLogger(__name__)

__all__ = ["Prepared", "FitStage", "Wall", "prepare", "fit_stage", "build_wall", "check_wall_options",
           "reference_spacing", "MIN_SURFACE_SAMPLES", "MAX_SIZE", "MAX_FLATNESS", "REFERENCE_MIN_SPACING", "PATHS"]

#: Ways to the outer surface: chosen from the input (``auto``), or asked for.
PATHS = ("auto", "bspline", "remesh")

#: Triangle surfaces with fewer vertices than this are topped up with area-uniform samples.
MIN_SURFACE_SAMPLES = 20_000
#: Clouds wider than this (in mm, or whatever the file's units are) are refused.
MAX_SIZE = 1e6
#: Hexahedra wider than thick by more than this are refused (no use, and numerically void).
MAX_FLATNESS = 1000
#: The reference triangulation (thickness measures, lumen casts) is 4 times finer than the
#: quads, but no finer than this (mm): its chord error, h^2 / (8 R), is then below 3 um
#: wherever the radius of curvature R exceeds 2.5 mm, and finer only costs time (a
#: query's candidate triangles grow as 1 / h).
REFERENCE_MIN_SPACING = 0.25


def reference_spacing(spacing: float) -> float:
    """Edge of the reference triangulation under quads of ``spacing`` mm."""
    return max(spacing / 4, min(spacing, REFERENCE_MIN_SPACING))


@dataclass(frozen=True)
class Prepared:
    """Points to fit, and the topology they call for.

    Attributes
    ----------
    points : (n, 3) float array
    topology : {"sphere", "cylinder", "open"}
        ``open``: a surface cut at one end (a cup) or at more than two (remesh path only).
    rims : pair of (k, 3) float arrays or None
        The two cut rims of an open tube.
    source : str
        What the points came from (``"points"`` or ``"surface"``).
    path : {"bspline", "remesh"}
        How the outer surface is made (see the module's docstring).
    surface : TriangleSurface or None
        The cleaned input surface (small holes closed, cuts capped if asked) that the
        remesh path remeshes.
    """

    points: np.ndarray
    topology: str
    rims: tuple | None = None
    source: str = "points"
    path: str = "bspline"
    surface: TriangleSurface | None = None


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


@dataclass(frozen=True)
class Wall:
    """One wall: its inner surface, hexahedra and quality report.

    ``node_thickness`` is the thickness asked for at each outer node, ``measured_thickness``
    the distance of each inner node to the outer surface.
    """

    method: str
    thickness: float
    inner: QuadSurface
    mesh: HexMesh
    report: dict
    node_thickness: np.ndarray
    measured_thickness: np.ndarray


def check_points(points: np.ndarray, largest: bool = False) -> np.ndarray:
    """Refuse clouds no organ surface can come from; warn about suspicious units.

    Returns the points (the largest piece of several when ``largest``).
    """
    if len(points) < MIN_POINTS:
        raise GeometryError(f"only {len(points)} points; at least {MIN_POINTS} are needed for a surface fit")
    size = _check_size(points)
    extent = np.linalg.svd(points - points.mean(axis=0), compute_uv=False) / np.sqrt(len(points))
    if extent[1] < 1e-6 * max(extent[0], 1e-300):
        raise GeometryError("the points are collinear; an organ surface needs points spread in 3D")
    if extent[2] < 1e-3 * extent[0]:
        raise GeometryError("the points are coplanar; an organ surface needs points spread in 3D")
    if size < 5.0:
        log.warning("the organ is only %.3g units across: are the coordinates in metres, not millimetres?", size)
    elif size > 1000.0:
        log.warning("the organ is %.3g units across: are the coordinates in micrometres or voxels, "
                    "not millimetres?", size)
    nodes, owner, _ = graph_nodes(points)
    piece = pieces(nodes)
    sizes = np.bincount(piece[owner])
    big = np.flatnonzero(sizes >= 0.02 * len(points))
    if len(big) > 1:
        order = big[np.argsort(-sizes[big])]
        nested = cloud_nesting(points, piece[owner], order)
        if nested is not None:
            outer, inner, share = nested
            what = (f"the points hold an outer surface ({sizes[outer]} points) and an inner (lumen) surface "
                    f"inside it ({sizes[inner]} points, {100 * share:.0f} % of them inside its hull): the two sides "
                    "of one organ")
            if not largest:
                raise GeometryError(f"{what}; pass --largest to keep the outer one, or give one side only")
            log.warning("%s; kept the outer one (--largest)", what)
            return points[piece[owner] == outer]
        if not largest:
            listing = ", ".join(f"{sizes[k]} points around ({', '.join(f'{c:.0f}' for c in points[piece[owner] == k].mean(0))})"
                                for k in order[:5])
            raise GeometryError(f"the input has {len(big)} separate pieces ({listing}); "
                                "pass --largest to keep the largest")
        log.warning("kept the largest of %d separate pieces (%d of %d points)", len(big), sizes[order[0]], len(points))
        points = points[piece[owner] == order[0]]
    return points


def _check_size(points: np.ndarray) -> float:
    """The largest extent of ``points`` along an axis; GeometryError beyond ``MAX_SIZE``."""
    with np.errstate(over="ignore", invalid="ignore"):
        size = float(np.ptp(points, axis=0).max()) if len(points) else 0.0
    if not size <= MAX_SIZE:
        raise GeometryError(f"the points are {size:.3g} units across: no organ is that large (corrupted "
                            "coordinates?)")
    return size


def prepare(data: Cloud | TriangleSurface, topology: str | None = None, seed: int = 0,
            largest: bool = False, route: str = "auto") -> Prepared:
    """Points, topology and path from what a reader returned.

    A cloud is a closed organ (sphere topology) and takes the B-spline path. A triangle
    surface from a file takes the remesh path unless ``route="bspline"`` (or
    ``topology="sphere"`` caps its cuts; a label volume's surface keeps the B-spline
    path too): closed, it is an organ;
    open along two boundary loops, a segment cut at both ends (cylinder); open along one
    (a cup) or more than two, ``"open"`` (remesh path only; the B-spline path refuses
    it). ``topology="sphere"`` on a cut surface closes the cuts with caps.

    Raises
    ------
    GeometryError
        For clouds and surfaces no organ can come from (:func:`check_points`), for
        triangle surfaces that are not a manifold, too tangled, or of several pieces
        (:func:`thickwall.mesh.repair.repair_surface`, which also repairs a few crossings,
        touching holes and small holes; not for a :class:`LabelSurface`, which thickwall
        made itself from a label volume), and for a route or topology the input cannot take.
    """
    if route not in PATHS:
        raise GeometryError(f"unknown path {route!r}; choose one of {', '.join(PATHS)}")
    if isinstance(data, Cloud):
        if route == "remesh":
            raise GeometryError("the remesh path needs a triangle surface; a point cloud takes the B-spline path "
                                "(--path bspline or auto)")
        return Prepared(check_points(np.asarray(data.points), largest), topology or "sphere", None, "points")
    if not isinstance(data, TriangleSurface):
        raise InputError(f"expected a point cloud or a triangle surface, got {type(data).__name__}")
    _check_size(np.asarray(data.points))
    if not isinstance(data, LabelSurface):
        data = repair_surface(data, largest)
    loops = boundary_components(data.triangles, len(data.points))
    # Label volumes keep the B-spline path (on the bladder: min scaled Jacobian 0.61 against
    # 0.45 remeshed, both within 10 % everywhere), and so do cut surfaces asked to be capped
    # (the B-spline smooths the crease where the flat cap meets the organ).
    remesh = route == "remesh" or (route == "auto" and not isinstance(data, LabelSurface)
                                  and not (topology == "sphere" and loops))
    where = "; ".join(f"{len(loop)} vertices around ({', '.join(f'{c:.0f}' for c in data.points[loop].mean(0))})"
                      for loop in loops[:5])
    if topology is None:
        if len(loops) == 0:
            topology = "sphere"
        elif len(loops) == 2:
            topology = "cylinder"
        elif remesh:
            topology = "open"
            log.info("the surface has %d open boundar%s (%s): the wall is left open at each", len(loops),
                     "y" if len(loops) == 1 else "ies", where)
        else:
            raise GeometryError(f"the surface has {len(loops)} open boundar{'y' if len(loops) == 1 else 'ies'} "
                                f"({where}); the B-spline path takes a closed organ (none) or a segment cut at both "
                                "ends (two); --topology sphere closes the cuts with caps, --path remesh keeps them open")
    if topology == "sphere" and loops:
        # Asked for a closed organ: each cut end gets a cap (the wall then covers it too).
        data = fill_small_holes(data, max_edges=None, max_share=None)[0]
        loops = []
    rims = None
    if topology == "cylinder":
        if len(loops) != 2:
            raise GeometryError("a cylinder-topology fit needs a surface with exactly two open boundaries")
        rims = tuple(np.asarray(data.points[loop]) for loop in loops)
    points = np.asarray(data.points)
    if len(points) < MIN_SURFACE_SAMPLES:
        extra = sample_surface(data, MIN_SURFACE_SAMPLES, seed=seed)
        points = np.concatenate([points, extra])
    return Prepared(check_points(points), topology, rims, "surface", "remesh" if remesh else "bspline",
                    data if remesh else None)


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
    t2 = time.perf_counter()
    return FitStage(prepared, fitted, outer, float(spacing), reference, {"fit": t1 - t0, "sample": t2 - t1})


def _remesh_stage(prepared: Prepared, spacing: float) -> FitStage:
    """The remesh path's stage, with the distances between the input and the outer quads."""
    t0 = time.perf_counter()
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
    log.info("remeshed the surface into %d quads: input -> outer rms %.3f mm, p99 %.3f mm, max %.3f mm",
             len(outer.quads), report["data_to_surface_inliers"]["rms"], report["data_to_surface_inliers"]["p99"],
             report["data_to_surface_inliers"]["max"])
    return FitStage(prepared, None, outer, float(spacing), remeshed.reference,
                    {"fit": t1 - t0, "sample": time.perf_counter() - t1}, "remesh", report)


def check_wall_options(thickness: float, layers: int, method: str, spacing: float | None = None) -> None:
    """Raise GeometryError for a thickness, layer count or method no wall can have.

    With ``spacing`` (the outer quads' edge, mm), also for cells more than
    ``MAX_FLATNESS`` times wider than thick.
    """
    if not np.isfinite(thickness) or thickness <= 0:
        raise GeometryError(f"the wall thickness must be a positive length in mm, got {thickness}")
    if isinstance(layers, bool) or not isinstance(layers, (int, np.integer)) or not 1 <= layers <= MAX_LAYERS:
        raise GeometryError(f"layers must be an integer from 1 to {MAX_LAYERS}, got {layers}")
    if method not in METHODS:
        raise GeometryError(f"unknown offset method {method!r}; choose one of {', '.join(METHODS)}")
    if spacing is not None and 0 < spacing < np.inf and spacing * layers > MAX_FLATNESS * thickness:
        raise GeometryError(f"a wall of {thickness:g} mm in {layers} layers under quads of {spacing:g} mm makes cells "
                            f"{spacing * layers / thickness:.3g} times wider than thick (at most {MAX_FLATNESS}); "
                            "choose a thicker wall, fewer layers or a finer spacing")


def direction_field(stage: FitStage) -> tuple[np.ndarray, np.ndarray]:
    """The field along the organ at the outer nodes, and the poles where it turns around.

    A harmonic field (:func:`~thickwall.wall.frames.harmonic_direction`) between the cut
    ends, or, on a closed organ whose outer nodes have spline parameters, between the
    nodes nearest the spline's poles (``v = 0`` and ``v = 1``).
    """
    outer = stage.outer
    ends = None
    surface = getattr(stage.fit, "surface", None) if stage.fit is not None else None
    if outer.uv is not None and surface is not None and surface.topology == "sphere":
        poles = surface.evaluate(np.zeros(2), np.array([0.0, 1.0]))
        nearest = np.argmin(np.linalg.norm(outer.points[None] - poles[:, None], axis=2), axis=1)
        if nearest[0] != nearest[1]:
            ends = [nearest[:1], nearest[1:]]
    return harmonic_direction(outer, ends)


def surface_projection(stage: FitStage):
    """``project(points) -> points`` onto the fitted outer surface (the stage's own, else the spline's)."""
    own = getattr(stage, "project", None)
    if callable(own):
        return own
    return lambda points: project_on_spline(stage.surface, points, iterations=10)[1]


def build_wall(stage: FitStage, thickness: float | None, layers: int | LayerSpec = 3, method: str = "mss",
               options: MSSOptions | None = None, truth: TriangleSurface | None = None,
               gap: float | None = None, progress=None, *, thickness_map=None, fibre_angles=None,
               order: int = 1) -> Wall:
    """Inner surface by ``method``, then ``layers`` layers of hexahedra and their quality.

    Parameters
    ----------
    stage : FitStage
    thickness : float or None
        Wall thickness ``d`` (mm); None with a ``thickness_map``.
    layers : int or LayerSpec
        Equal layers, or their fractions and names (:func:`~thickwall.wall.layers.layer_spec`).
    method : {"mss", "bspline", "normal"}
    options : MSSOptions, optional
    truth : TriangleSurface, optional
        The true outer surface (phantoms), to measure the thickness against as well.
    gap : float, optional
        Smallest lumen kept open where the organ is narrower than two walls (mm).
    thickness_map : ThicknessMap, optional
        Points and their thickness (``.points``, ``.thickness``, ``.source``), carried
        onto the outer nodes (:func:`~thickwall.wall.thickness_map.map_thickness`);
        the thickness tables are then measured against each node's target.
    fibre_angles : sequence of float, optional
        One per layer (degrees from ``e1`` about ``e3``): cell data ``fibre``.
    order : {1, 2}
        8-node or 20-node hexahedra (:func:`~thickwall.wall.quadratic.to_quadratic`).

    Returns
    -------
    Wall
        Its mesh carries the material axes ``e1``, ``e2``, ``e3`` per cell
        (:mod:`thickwall.wall.frames`), ``target_thickness`` per cell and node, and the
        layer names.
    """
    spec = layers if isinstance(layers, LayerSpec) else layer_spec(layers)
    if order not in (1, 2):
        raise InputError(f"order must be 1 (8-node) or 2 (20-node hexahedra), got {order!r}")
    outer = stage.outer
    mapped = None
    if thickness_map is not None and thickness is not None:
        raise InputError("give a wall thickness or a thickness map, not both")
    if thickness_map is not None:
        mapped = map_thickness(outer, thickness_map.points, thickness_map.thickness,
                               source=getattr(thickness_map, "source", "") or "the thickness map")
        thickness = float(mapped.target.max())
    if thickness is None:
        raise InputError("give a wall thickness or a thickness map")
    check_wall_options(thickness, spec.count, method, stage.spacing)
    thinnest = float(mapped.target.min()) if mapped is not None else thickness
    dense = min(stage.spacing / 2, thinnest / 5)
    if method == "bspline" and stage.fit is None:
        raise GeometryError("--method bspline offsets a B-spline, and this outer surface was remeshed from the input "
                            "triangles (it has none); use --method mss or normal, or --path bspline")
    if method == "mss" and stage.fit is not None:
        check_sample_count(stage.surface, dense, f"a wall of {thinnest:g} mm (sampled every {dense:.2g} mm)",
                           "choose a thicker wall")
    t0 = time.perf_counter()
    plan = plan_thickness(outer, stage.outer_reference, float(thickness), gap)
    node_thickness = plan.target
    capped = plan.capped
    if mapped is not None:
        # The plan caps against the map's thickest value; the map's own target is lower elsewhere.
        node_thickness = np.minimum(plan.target, mapped.target)
        capped = plan.target < mapped.target * (1 - 1e-9)
    offset_report = {}
    if method == "normal":
        inner = offset_normal(outer, node_thickness)
    elif method == "bspline":
        inner, _ = offset_bspline(outer, node_thickness, stage.surface, spec.count)
    else:
        samples, normals = stage.dense_samples(dense)
        inner, mss = offset_mss(outer, node_thickness, samples, normals, options or MSSOptions(), progress)
        offset_report = {k: v for k, v in mss.__dict__.items() if k != "options"}
        offset_report["options"] = mss.options
    inner = flatten_rims(outer, inner)
    t1 = time.perf_counter()
    mesh = build_hexmesh(outer, inner, spec)
    t2 = time.perf_counter()
    local = node_thickness if mapped is not None else thickness
    report, cell_data, measured = wall_quality(mesh, outer, inner, stage.outer_reference, local, stage.spacing, truth)
    t3 = time.perf_counter()
    cell_data["capped"] = np.tile(capped[outer.quads].any(axis=1), spec.count).astype(np.uint8)
    direction, poles = direction_field(stage)
    fe_cells, fe_points, fe_report = fe_fields(mesh, outer, spec, node_thickness, direction, poles, fibre_angles)
    cell_data.update(fe_cells)
    mesh = mesh.replace(cell_data=cell_data, point_data={**mesh.point_data, **fe_points})
    report["capped"] = plan.summary()
    relative = measured / node_thickness - 1
    report["thickness_vs_target"] = {"share_within_5pct": float(np.mean(np.abs(relative) <= 0.05)),
                                     "share_within_10pct": float(np.mean(np.abs(relative) <= 0.10)),
                                     "target_mm": _summary(node_thickness), "achieved_mm": _summary(measured)}
    if mapped is not None:
        report["thickness_map"] = mapped.summary()
    report.update(fe_report)
    if order == 2:
        mesh, straightened = straighten(to_quadratic(mesh, spec.levels, surface_projection(stage)))
        det = quadratic_jacobians(mesh.points, mesh.hexahedra)
        ratio = det.min(axis=1) / np.maximum(np.abs(det).max(axis=1), 1e-300)
        report["quadratic"] = {"nodes": int(len(mesh.points)), "min_jacobian_ratio": float(ratio.min()),
                               "inverted_cells": int(np.sum(ratio <= 0)), "straightened_cells": straightened}
        report["inverted_cells"] += report["quadratic"]["inverted_cells"]
        report["valid"] = report["valid"] and report["quadratic"]["inverted_cells"] == 0
    mesh = mesh.replace(point_data={**mesh.point_data, "end": end_labels(mesh)})
    t4 = time.perf_counter()
    report["order"] = order
    report["method"] = method
    report["offset"] = offset_report
    report["seconds"] = {"offset": t1 - t0, "hexmesh": t2 - t1, "quality": t3 - t2, "fe": t4 - t3}
    log.info("%s wall: %d cells, %d inverted, min scaled Jacobian %.3f", method, report["cells"],
             report["inverted_cells"], report["scaled_jacobian"]["min"])
    return Wall(method, float(thickness), inner, mesh, report, node_thickness, measured)


def _summary(values: np.ndarray) -> dict:
    return {"min": float(values.min()), "max": float(values.max()), "mean": float(values.mean())}
