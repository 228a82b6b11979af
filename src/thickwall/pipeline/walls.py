"""The wall on an outer surface: thickness plan, inner surface, hexahedra, FE fields and quality."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..errors import GeometryError, InputError
from ..wall.hexmesh import MAX_LAYERS, build_hexmesh, end_labels
from ..mesh import HexMesh, QuadSurface, TriangleSurface
from ..wall.offset import METHODS, GeometricOptions, MSSOptions, offset_bspline, offset_geometric, offset_mss, \
    offset_normal
from ..wall.offset.geometric import grid_spacing, offset_to_lumen, open_gap
from ..io.lumen import check_lumen_inside
from ..mesh.geometry import closest_points
from ..wall.offset.rims import flatten_rims
from ..wall.quality import wall_quality
from ..surface.sample import check_sample_count
from ..surface.project import project as project_on_spline
from ..wall.thickness import DEFAULT_GAP, plan_thickness
from ..wall.fe import fe_fields
from ..wall.frames import harmonic_direction
from ..wall.layers import LayerSpec, layer_spec
from ..wall.quadratic import quadratic_jacobians, straighten, to_quadratic
from ..wall.thickness_map import map_thickness

from .stages import FitStage

log = logging.getLogger(__name__)

__all__ = ["MAX_FLATNESS", "Wall", "check_wall_options", "direction_field", "surface_projection", "build_wall",
           "thickness_summary", "gap_asked"]

#: Hexahedra wider than thick by more than this are refused (no use, and numerically void).
MAX_FLATNESS = 1000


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
    """``project(points) -> points`` onto the outer surface: the spline's foot points, or the remeshed quads'."""
    if stage.fit is None:
        return lambda points: stage.project(points)[0]
    return lambda points: project_on_spline(stage.surface, points, iterations=10)[1]


def gap_asked(outer: QuadSurface, thickness: float, gap: float | None, options: GeometricOptions,
              target: np.ndarray | None = None) -> tuple[float, float]:
    """The lumen gap asked (``gap``, or :data:`DEFAULT_GAP` times ``thickness``) and the geometric
    offset's grid spacing on ``outer`` (mm); ``target``, a thickness map's values at the nodes,
    sets the grid where given. :func:`~thickwall.wall.offset.geometric.open_gap` of the two is the
    gap kept open with ``options.open_voxels``."""
    asked = DEFAULT_GAP * float(thickness) if gap is None else float(gap)
    return asked, grid_spacing(outer, target if target is not None else float(thickness), options)


def build_wall(stage: FitStage, thickness: float | None, layers: int | LayerSpec = 3, method: str = "mss",
               options: MSSOptions | GeometricOptions | None = None, truth: TriangleSurface | None = None,
               gap: float | None = None, progress=None, *, thickness_map=None, fibre_angles=None,
               order: int = 1, lumen: TriangleSurface | None = None, min_thickness: float = 0.5) -> Wall:
    """Inner surface by ``method``, then ``layers`` layers of hexahedra and their quality.

    Parameters
    ----------
    stage : FitStage
    thickness : float or None
        Wall thickness ``d`` (mm); None with a ``thickness_map``.
    layers : int or LayerSpec
        Equal layers, or their fractions and names (:func:`~thickwall.wall.layers.layer_spec`).
    method : {"mss", "geometric", "bspline", "normal"}
        The offset (:mod:`thickwall.wall.offset`); ``geometric`` gives curved columns
        (the layer nodes on its harmonic field's level sets).
    options : MSSOptions or GeometricOptions, optional
        The chosen method's options (others are ignored).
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
    lumen : TriangleSurface, optional
        The wall's segmented inner side: the wall is built between the outer surface and it
        (:func:`~thickwall.wall.offset.geometric.offset_to_lumen`; ``method`` geometric, no
        ``thickness`` or map), and its measured thickness is the target of every node.
    min_thickness : float
        With ``lumen``: the thinnest wall kept where the lumen comes too close (mm).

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
    if lumen is not None:
        return _lumen_wall(stage, lumen, spec, method, min_thickness, options, order, fibre_angles, truth,
                           thickness, thickness_map)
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
    # The geometric offset caps thin sections itself, from the distance field: the plan caps
    # only where the lumen along the inward normal is narrower than two walls.
    if method == "geometric" and isinstance(options, GeometricOptions) and options.open_voxels > 0:
        # The gap the geometric offset's grid can keep open, for the plan too.
        asked, h = gap_asked(outer, thickness, gap, options, mapped.target if mapped is not None else None)
        gap = open_gap(asked, h, options.open_voxels)
    plan = plan_thickness(outer, stage.outer_reference, float(thickness), gap, sections=method != "geometric")
    node_thickness = plan.target
    capped = plan.capped
    if mapped is not None:
        # The plan caps against the map's thickest value; the map's own target is lower elsewhere.
        node_thickness = np.minimum(plan.target, mapped.target)
        capped = plan.target < mapped.target * (1 - 1e-9)
    offset_report = {}
    columns = None
    thinned = np.zeros(len(outer.points), bool)
    if method == "geometric":
        geometric = offset_geometric(outer, stage.outer_reference, node_thickness, spec.levels,
                                     options if isinstance(options, GeometricOptions) else None, gap=plan.gap)
        inner, columns, offset_report = geometric.inner, geometric.columns, geometric.report
        if geometric.thinned is not None:
            thinned = geometric.thinned
        if geometric.report["thin_section_nodes"]:
            node_thickness = geometric.target
            plan = plan.recapped(node_thickness)
            capped = plan.capped if mapped is None else node_thickness < mapped.target * (1 - 1e-9)
    elif method == "normal":
        inner = offset_normal(outer, node_thickness)
    elif method == "bspline":
        inner, _ = offset_bspline(outer, node_thickness, stage.surface, spec.count)
    else:
        samples, normals = stage.dense_samples(dense)
        mss_options = options if isinstance(options, MSSOptions) else MSSOptions()
        inner, mss = offset_mss(outer, node_thickness, samples, normals, mss_options, progress)
        offset_report = {k: v for k, v in mss.__dict__.items() if k != "options"}
        offset_report["options"] = mss.options
    if columns is None:
        inner = flatten_rims(outer, inner)
    t1 = time.perf_counter()
    mesh = build_hexmesh(outer, inner, spec, columns)
    t2 = time.perf_counter()
    local = node_thickness if mapped is not None else thickness
    report, cell_data, measured = wall_quality(mesh, outer, inner, stage.outer_reference, local, stage.spacing, truth)
    t3 = time.perf_counter()
    cell_data["capped"] = np.tile(capped[outer.quads].any(axis=1), spec.count).astype(np.uint8)
    cell_data["thinned"] = np.tile(thinned[outer.quads].any(axis=1), spec.count).astype(np.uint8)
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
        report["thickness_map"] = {"source": getattr(thickness_map, "source", "") or None, **mapped.summary()}
    report.update(fe_report)
    if order == 2:
        mesh, report = _quadratic(mesh, spec, stage, report)
    mesh = mesh.replace(point_data={**mesh.point_data, "end": end_labels(mesh)})
    t4 = time.perf_counter()
    report["order"] = order
    report["method"] = method
    report["offset"] = offset_report
    report["seconds"] = {"offset": t1 - t0, "hexmesh": t2 - t1, "quality": t3 - t2, "fe": t4 - t3}
    log.info("%s wall: %d cells, %d inverted, min scaled Jacobian %.3f", method, report["cells"],
             report["inverted_cells"], report["scaled_jacobian"]["min"])
    return Wall(method, float(thickness), inner, mesh, report, node_thickness, measured)


def _lumen_wall(stage: FitStage, lumen: TriangleSurface, spec: LayerSpec, method: str, min_thickness: float,
                options, order: int, fibre_angles, truth, thickness, thickness_map) -> Wall:
    """:func:`build_wall` between the outer surface and a segmented lumen (its ``lumen`` case)."""
    if thickness is not None or thickness_map is not None:
        raise InputError("a wall between the outer surface and a segmented lumen takes its thickness from the two: "
                         "give no wall thickness (-t) or thickness map with a lumen")
    if method != "geometric":
        raise InputError(f"a wall to a segmented lumen is built by the geometric offset, not {method!r} "
                         "(use --method geometric, the default)")
    if not (isinstance(min_thickness, (int, float)) and np.isfinite(min_thickness) and min_thickness > 0):
        raise InputError(f"the minimum wall thickness must be a positive length in mm, got {min_thickness!r}")
    outer = stage.outer
    # A lumen that is not inside the organ (another organ, or the wrong file) is an input error.
    check_lumen_inside(stage.outer_reference, lumen)
    t0 = time.perf_counter()
    result = offset_to_lumen(outer, stage.outer_reference, lumen, spec.levels, float(min_thickness),
                             options if isinstance(options, GeometricOptions) else None)
    measured_columns = result.target
    check_wall_options(float(np.median(measured_columns)), spec.count, method, stage.spacing)
    t1 = time.perf_counter()
    mesh = build_hexmesh(outer, result.inner, spec, result.columns)
    t2 = time.perf_counter()
    report, cell_data, measured = wall_quality(mesh, outer, result.inner, stage.outer_reference, measured_columns,
                                               stage.spacing, truth)
    t3 = time.perf_counter()
    cell_data["capped"] = np.zeros(len(mesh.hexahedra), np.uint8)
    cell_data["thinned"] = np.zeros(len(mesh.hexahedra), np.uint8)
    direction, poles = direction_field(stage)
    fe_cells, fe_points, fe_report = fe_fields(mesh, outer, spec, measured_columns, direction, poles, fibre_angles)
    cell_data.update(fe_cells)
    count = spec.count
    cell_data["thickness"] = np.tile(measured_columns[outer.quads].mean(axis=1), count)
    mesh = mesh.replace(cell_data=cell_data, point_data={**mesh.point_data, **fe_points,
                                                         "thickness": np.tile(measured_columns, count + 1)})
    report["capped"] = {"gap_mm": None, "capped_share": 0.0, "capped_nodes": 0, "largest_shortfall_mm": 0.0,
                        "narrowest_lumen_mm": None, "inscribed_radius_mm": None}
    relative = measured / measured_columns - 1
    report["thickness_vs_target"] = {"share_within_5pct": float(np.mean(np.abs(relative) <= 0.05)),
                                     "share_within_10pct": float(np.mean(np.abs(relative) <= 0.10)),
                                     "target_mm": _summary(measured_columns), "achieved_mm": _summary(measured)}
    inner_to_lumen = closest_points(result.inner.points, lumen.points, lumen.triangles)[0]
    lumen_to_inner = closest_points(lumen.points, result.inner.points, result.inner.triangles())[0]
    report["measured_thickness"] = {
        "definition": "distance of each column's inner end (on the lumen) to the outer surface (mm): what -t "
                      "prescribes, so thickness.csv read back by --thickness-map rebuilds this inner side",
        **thickness_summary(measured_columns),
        "min_thickness_mm": float(min_thickness), "min_thickness_nodes": result.report["min_thickness_nodes"],
        "inner_to_lumen_mm": {"rms": _rms(inner_to_lumen), "p99": float(np.percentile(inner_to_lumen, 99))},
        "lumen_to_inner_mm": {"rms": _rms(lumen_to_inner), "p99": float(np.percentile(lumen_to_inner, 99))}}
    report.update(fe_report)
    if order == 2:
        mesh, report = _quadratic(mesh, spec, stage, report)
    mesh = mesh.replace(point_data={**mesh.point_data, "end": end_labels(mesh)})
    t4 = time.perf_counter()
    report["order"] = order
    report["method"] = method
    report["lumen"] = True
    report["offset"] = result.report
    report["seconds"] = {"offset": t1 - t0, "hexmesh": t2 - t1, "quality": t3 - t2, "fe": t4 - t3}
    log.info("wall to the lumen: %d cells, %d inverted, min scaled Jacobian %.3f; thickness %.2f-%.2f mm "
             "(median %.2f)", report["cells"], report["inverted_cells"], report["scaled_jacobian"]["min"],
             measured_columns.min(), measured_columns.max(), float(np.median(measured_columns)))
    return Wall(method, float(np.median(measured_columns)), result.inner, mesh, report, measured_columns, measured)


def thickness_summary(values: np.ndarray) -> dict:
    """min, 5th, 50th, 95th percentile, max, mean, std of a thickness (mm), and the share under 1 mm."""
    values = np.asarray(values, dtype=float)
    p5, p50, p95 = np.percentile(values, [5, 50, 95])
    return {"min": float(values.min()), "p5": float(p5), "p50": float(p50), "p95": float(p95),
            "max": float(values.max()), "mean": float(values.mean()), "std": float(values.std()),
            "share_under_1mm": float(np.mean(values < 1.0))}


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def _quadratic(mesh: HexMesh, spec: LayerSpec, stage: FitStage, report: dict):
    """20-node cells of ``mesh`` and the report's ``quadratic`` entry."""
    mesh, straightened = straighten(to_quadratic(mesh, spec.levels, surface_projection(stage)))
    det = quadratic_jacobians(mesh.points, mesh.hexahedra)
    ratio = det.min(axis=1) / np.maximum(np.abs(det).max(axis=1), 1e-300)
    report["quadratic"] = {"nodes": int(len(mesh.points)), "min_jacobian_ratio": float(ratio.min()),
                           "inverted_cells": int(np.sum(ratio <= 0)), "straightened_cells": straightened}
    report["inverted_cells"] += report["quadratic"]["inverted_cells"]
    report["valid"] = report["valid"] and report["quadratic"]["inverted_cells"] == 0
    return mesh, report


def _summary(values: np.ndarray) -> dict:
    return {"min": float(values.min()), "max": float(values.max()), "mean": float(values.mean())}
