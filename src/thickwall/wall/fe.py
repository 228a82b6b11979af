"""What an FE user needs on top of a valid wall: axes, fibres, local targets, layer shares.

:func:`fe_fields` gathers, for a wall built by :func:`~thickwall.wall.hexmesh.build_hexmesh`,
the per-cell material axes (:mod:`.frames`) and fibres, the target thickness per cell
and per node, and the report of how smooth the axes are, how far ``e3`` is from the
wall's normal, and how thick each (named) layer came out against its share of the
local target thickness.
"""

from __future__ import annotations

import numpy as np

from ..mesh import HexMesh, QuadSurface, geometry
from .frames import cell_frames, fibre_directions, frame_smoothness
from .layers import LayerSpec

__all__ = ["fe_fields", "layer_thickness", "LAYER_SAMPLES"]

#: Columns at which each layer's thickness is measured, at most.
LAYER_SAMPLES = 500


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.einsum("mk,mk->m", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def layer_thickness(mesh: HexMesh, spec: LayerSpec, target: np.ndarray) -> list[dict]:
    """Measured thickness of each layer against its share of the local target.

    A layer's thickness at a column is the distance from its inner level's node to the
    triangulated surface of its outer level, measured at up to ``LAYER_SAMPLES`` columns
    spread over the wall (means need no more, and each costs a closest-point query).

    Parameters
    ----------
    mesh : HexMesh
        8-node wall from ``build_hexmesh`` (node ``l * n + k``).
    spec : LayerSpec
    target : (n,) float array
        Target thickness per outer node (mm).

    Returns
    -------
    list of dict, one per layer (outermost first): name, fraction, mean measured and
    mean wanted thickness (mm) and their ratio.
    """
    n = len(mesh.outer_nodes)
    levels = mesh.points[: n * (spec.count + 1)].reshape(spec.count + 1, n, 3)
    triangles = np.concatenate([mesh.surface_quads[:, [0, 1, 2]], mesh.surface_quads[:, [0, 2, 3]]])
    columns = np.unique(np.linspace(0, n - 1, min(n, LAYER_SAMPLES)).round().astype(np.int64))
    rows = []
    for l in range(spec.count):
        measured = geometry.closest_points(levels[l + 1, columns], levels[l], triangles)[0]
        wanted = spec.fractions[l] * target[columns]
        rows.append({"name": spec.names[l] if spec.names else f"LAYER{l + 1}", "fraction": float(spec.fractions[l]),
                     "mean_mm": float(measured.mean()), "wanted_mean_mm": float(wanted.mean()),
                     "ratio": float(measured.mean() / wanted.mean())})
    return rows


def fe_fields(mesh: HexMesh, outer: QuadSurface, spec: LayerSpec, target: np.ndarray, direction: np.ndarray,
              poles: np.ndarray = (), fibre_angles=None) -> tuple[dict, dict, dict]:
    """Per-cell axes and targets, per-node targets, and their report.

    Parameters
    ----------
    mesh : HexMesh
        8-node wall on ``outer``.
    outer : QuadSurface
    spec : LayerSpec
    target : (n,) float array
        Target thickness per outer node (mm).
    direction : (n, 3) float array
        Field along the organ at the outer nodes (:func:`~.frames.harmonic_direction`).
    poles : (p, 3) float array
    fibre_angles : sequence of float, optional
        Degrees from ``e1`` about ``e3``, one per layer.

    Returns
    -------
    cell_data : dict
        ``e1``, ``e2``, ``e3`` (m, 3), ``fibre`` (m, 3) with angles, ``target_thickness`` (m,).
    point_data : dict
        ``target_thickness`` (N,): the column's target at every node.
    report : dict
        ``frames`` (smoothness, ``e3`` against the normal) and ``layer_thickness`` (per layer).
    """
    frames = cell_frames(mesh, outer, direction, poles)
    cell_data = frames.cell_data()
    if fibre_angles is not None and len(fibre_angles):
        cell_data["fibre"] = fibre_directions(frames, mesh.layer, fibre_angles)
    quad = np.arange(len(mesh.hexahedra)) % len(mesh.surface_quads)
    nodes = mesh.surface_quads[quad]
    cell_data["target_thickness"] = target[nodes].mean(axis=1)
    point_data = {"target_thickness": np.tile(target, len(mesh.points) // len(target))}
    normal = outer.normals[nodes].sum(axis=1)
    tilt = _angle_deg(frames.e3, normal)
    report = frame_smoothness(mesh, frames)
    report["e3_to_normal_deg"] = {"max": float(tilt.max()), "mean": float(tilt.mean()),
                                  "cells_over_10": int(np.sum(tilt > 10.0))}
    if fibre_angles is not None and len(fibre_angles):
        report["fibre_angles_deg"] = [float(a) for a in fibre_angles]
    return cell_data, point_data, {"frames": report, "layer_thickness": layer_thickness(mesh, spec, target)}
