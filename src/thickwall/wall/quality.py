"""Quality of a wall mesh: scaled Jacobians, self-intersections and wall thickness.

Thickness is judged as in the paper's Tables 1 and 2: the distance from each inner
(lumen) node to the outer surface, with its min / max / mean / std, the share of the
wall at least ``d`` and at least ``0.9 d``, and the shares within +-5 % and +-10 %.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..mesh import geometry, intersect
from ..mesh.threads import run_sliced
from ..mesh import HexMesh, QuadSurface, TriangleSurface

__all__ = ["scaled_jacobians", "scaled_jacobians_reference", "trial_jacobians", "hex_volumes", "thickness_table", "intersections", "wall_quality", "DEGENERATE",
           "ACCEPTABLE"]

#: A cell whose scaled Jacobian is below this (but not negative) is degenerate.
DEGENERATE = 1e-3
#: Scaled Jacobians from this up are in Verdict's acceptable range for hexahedra.
ACCEPTABLE = 0.5

# The 12 edges of a VTK hexahedron, and for each corner its three neighbours forming a
# right-handed frame, as (edge, sign) pairs.
_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                   [0, 4], [1, 5], [2, 6], [3, 7]])
_CORNER_FRAMES = np.array([[1, 3, 4], [2, 0, 5], [3, 1, 6], [0, 2, 7],
                           [7, 5, 0], [4, 6, 1], [5, 7, 2], [6, 4, 3]])


def _frame_tables():
    index = np.zeros((8, 3), int)
    sign = np.zeros((8, 3))
    for c, frame in enumerate(_CORNER_FRAMES):
        for k, n in enumerate(frame):
            for e, (a, b) in enumerate(_EDGES):
                if (a, b) == (c, n):
                    index[c, k], sign[c, k] = e, 1.0
                elif (a, b) == (n, c):
                    index[c, k], sign[c, k] = e, -1.0
    return index, sign


_FRAME_EDGE, _FRAME_SIGN = _frame_tables()
# The kernel's tables as module constants: numba compiles them in as such (about a third off
# the kernel's time against the same tables passed as arguments, for the same arithmetic).
_EDGE_FROM = np.ascontiguousarray(_EDGES[:, 0], dtype=np.int64)
_EDGE_TO = np.ascontiguousarray(_EDGES[:, 1], dtype=np.int64)
_FRAME_EDGE_I64 = np.ascontiguousarray(_FRAME_EDGE, dtype=np.int64)
_FRAME_SIGN_F64 = np.ascontiguousarray(_FRAME_SIGN, dtype=np.float64)
#: Fewest cells (cell-trials for :func:`trial_jacobians`) of a kernel call given to one thread
#: (:mod:`thickwall.mesh.threads`: each cell is worked out on its own, so a call cut into slices
#: gives the same bits): a cell costs about 0.1 us.
SJ_SLICE = 4096


def scaled_jacobians(points: np.ndarray, hexahedra: np.ndarray) -> np.ndarray:
    """Minimum over the 8 corners of the scaled Jacobian of each hexahedron.

    At each corner, the determinant of its three edges (to the neighbours that make a
    right-handed frame in VTK order) over the product of their lengths; an edge of zero
    length gives 0. Compiled (:func:`_scaled_jacobians_kernel`), held to
    :func:`scaled_jacobians_reference` by a hypothesis test.

    Parameters
    ----------
    points : (n, 3) float array
    hexahedra : (m, 8) int array, VTK order

    Returns
    -------
    (m,) float array in [-1, 1]: 1 for a cube, <= 0 for an inverted cell.
    """
    hexahedra = np.ascontiguousarray(hexahedra, dtype=np.int64)
    if hexahedra.size == 0:
        return np.zeros(len(hexahedra))
    points = np.ascontiguousarray(points, dtype=np.float64)
    return np.concatenate(run_sliced(lambda s: _scaled_jacobians_kernel(points, hexahedra[s]), len(hexahedra),
                                     SJ_SLICE))


@njit(cache=True, nogil=True)
def _scaled_jacobians_kernel(points, hexahedra):
    # The 12 edges of a cell as unit vectors, once: each corner's frame is three of them,
    # signed (a negated difference is the exact negative, so this is bit for bit the
    # per-corner normalisation of the reference, at half the square roots and divisions).
    out = np.empty(hexahedra.shape[0])
    u = np.empty((12, 3))
    for i in range(hexahedra.shape[0]):
        for k in range(12):
            a, b = hexahedra[i, _EDGE_FROM[k]], hexahedra[i, _EDGE_TO[k]]
            x, y, z = points[b, 0] - points[a, 0], points[b, 1] - points[a, 1], points[b, 2] - points[a, 2]
            length = np.sqrt(x * x + y * y + z * z)
            length = length if length > 1e-300 else 1e-300
            u[k, 0], u[k, 1], u[k, 2] = x / length, y / length, z / length
        worst = 1.0
        for c in range(8):
            e0, e1, e2 = _FRAME_EDGE_I64[c, 0], _FRAME_EDGE_I64[c, 1], _FRAME_EDGE_I64[c, 2]
            s0, s1, s2 = _FRAME_SIGN_F64[c, 0], _FRAME_SIGN_F64[c, 1], _FRAME_SIGN_F64[c, 2]
            x0, x1, x2 = s0 * u[e0, 0], s0 * u[e0, 1], s0 * u[e0, 2]
            y0, y1, y2 = s1 * u[e1, 0], s1 * u[e1, 1], s1 * u[e1, 2]
            z0, z1, z2 = s2 * u[e2, 0], s2 * u[e2, 1], s2 * u[e2, 2]
            det = x0 * (y1 * z2 - y2 * z1) + x1 * (y2 * z0 - y0 * z2) + x2 * (y0 * z1 - y1 * z0)
            worst = det if det < worst else worst
        out[i] = worst
    return out


def trial_jacobians(points: np.ndarray, hexahedra: np.ndarray, weights: np.ndarray, owner: np.ndarray,
                    shifts: np.ndarray) -> np.ndarray:
    """Scaled Jacobians of hexahedra under trial moves of some of their corners, every trial at once.

    In trial ``t`` the corner ``j`` of cell ``i`` is at ``points[hexahedra[i, j]] + weights[i, j] *
    shifts[t, owner[i]]`` (a corner of weight 0 stays). Bit for bit :func:`scaled_jacobians` of
    the moved points, the moves of one trial made together (a point shared by two cells must
    move alike in both), but each cell's unit edges and corners that no move touches are
    worked out once for all trials: a local optimiser's trials (a node's column moved by its
    levels' shares, a layer node moved alone) touch a third of a cell's edges and half its corners.

    Parameters
    ----------
    points : (n, 3) float array
    hexahedra : (m, 8) int array, VTK order
    weights : (m, 8) float array
    owner : (m,) int array
        Each cell's mover: its row of ``shifts``.
    shifts : (T, k, 3) float array

    Returns
    -------
    (T, m) float array
    """
    hexahedra = np.ascontiguousarray(hexahedra, dtype=np.int64)
    shifts = np.ascontiguousarray(shifts, dtype=np.float64)
    if hexahedra.size == 0:
        return np.zeros((len(shifts), 0))
    points = np.ascontiguousarray(points, dtype=np.float64)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    owner = np.ascontiguousarray(owner, dtype=np.int64)
    parts = run_sliced(lambda s: _trial_kernel(points, hexahedra[s], weights[s], owner[s], shifts), len(hexahedra),
                       max(1, SJ_SLICE // max(len(shifts), 1)))
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)


@njit(cache=True, inline="always")
def _unit(p, a, b, u, k):
    """Edge ``k`` from corner ``a`` to corner ``b`` of ``p`` (8, 3) into row ``k`` of ``u`` as a unit vector
    (the arithmetic of :func:`_scaled_jacobians_kernel`)."""
    x, y, z = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
    length = np.sqrt(x * x + y * y + z * z)
    length = length if length > 1e-300 else 1e-300
    u[k, 0], u[k, 1], u[k, 2] = x / length, y / length, z / length


@njit(cache=True, inline="always")
def _corner(u, c):
    """The determinant of corner ``c``'s signed unit edges (rows of ``u``)."""
    e0, e1, e2 = _FRAME_EDGE_I64[c, 0], _FRAME_EDGE_I64[c, 1], _FRAME_EDGE_I64[c, 2]
    s0, s1, s2 = _FRAME_SIGN_F64[c, 0], _FRAME_SIGN_F64[c, 1], _FRAME_SIGN_F64[c, 2]
    x0, x1, x2 = s0 * u[e0, 0], s0 * u[e0, 1], s0 * u[e0, 2]
    y0, y1, y2 = s1 * u[e1, 0], s1 * u[e1, 1], s1 * u[e1, 2]
    z0, z1, z2 = s2 * u[e2, 0], s2 * u[e2, 1], s2 * u[e2, 2]
    return x0 * (y1 * z2 - y2 * z1) + x1 * (y2 * z0 - y0 * z2) + x2 * (y0 * z1 - y1 * z0)


@njit(cache=True, nogil=True)
def _trial_kernel(points, hexahedra, weights, owner, shifts):
    trials = shifts.shape[0]
    out = np.empty((trials, hexahedra.shape[0]))
    base = np.empty((8, 3))
    p = np.empty((8, 3))
    u = np.empty((12, 3))
    moving = np.zeros(8, np.bool_)
    edge_moves = np.zeros(12, np.bool_)
    corner_moves = np.zeros(8, np.bool_)
    for i in range(hexahedra.shape[0]):
        for j in range(8):
            v = hexahedra[i, j]
            base[j, 0], base[j, 1], base[j, 2] = points[v, 0], points[v, 1], points[v, 2]
            moving[j] = weights[i, j] != 0.0
        for k in range(12):
            edge_moves[k] = moving[_EDGE_FROM[k]] or moving[_EDGE_TO[k]]
            _unit(base, _EDGE_FROM[k], _EDGE_TO[k], u, k)
        still = 1.0                                  # the worst of the corners no move touches
        for c in range(8):
            corner_moves[c] = (edge_moves[_FRAME_EDGE_I64[c, 0]] or edge_moves[_FRAME_EDGE_I64[c, 1]]
                               or edge_moves[_FRAME_EDGE_I64[c, 2]])
            if not corner_moves[c]:
                det = _corner(u, c)
                still = det if det < still else still
        o = owner[i]
        for t in range(trials):
            for j in range(8):
                if moving[j]:
                    w = weights[i, j]
                    p[j, 0] = base[j, 0] + w * shifts[t, o, 0]
                    p[j, 1] = base[j, 1] + w * shifts[t, o, 1]
                    p[j, 2] = base[j, 2] + w * shifts[t, o, 2]
                else:
                    p[j, 0], p[j, 1], p[j, 2] = base[j, 0], base[j, 1], base[j, 2]
            for k in range(12):
                if edge_moves[k]:
                    _unit(p, _EDGE_FROM[k], _EDGE_TO[k], u, k)
            worst = still
            for c in range(8):
                if corner_moves[c]:
                    det = _corner(u, c)
                    worst = det if det < worst else worst
            out[t, i] = worst
    return out


def scaled_jacobians_reference(points: np.ndarray, hexahedra: np.ndarray) -> np.ndarray:
    """:func:`scaled_jacobians` in numpy (the same arguments and values): the reference its kernel is tested against."""
    p = points[hexahedra]  # (m, 8, 3)
    edges = p[:, _EDGES[:, 1]] - p[:, _EDGES[:, 0]]  # (m, 12, 3)
    edges /= np.maximum(np.linalg.norm(edges, axis=2, keepdims=True), 1e-300)
    frames = edges[:, _FRAME_EDGE] * _FRAME_SIGN[None, :, :, None]  # (m, 8, 3, 3)
    a, b, c = frames[:, :, 0], frames[:, :, 1], frames[:, :, 2]
    return np.einsum("mck,mck->mc", a, np.cross(b, c)).min(axis=1)


# Six tetrahedra about the diagonal 0-6, each positively oriented in VTK order.
_TETS = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])


def hex_volumes(points: np.ndarray, hexahedra: np.ndarray) -> np.ndarray:
    """Signed volume of each VTK hexahedron, as 6 tetrahedra about its 0-6 diagonal.

    Returns
    -------
    (m,) float array (mm^3); negative for an inverted cell.
    """
    p = np.asarray(points)[np.asarray(hexahedra)]
    a, b, c, d = (p[:, _TETS[:, k]] for k in range(4))
    return np.einsum("mtk,mtk->m", b - a, np.cross(c - a, d - a)) / 6.0


def thickness_table(distances: np.ndarray, nominal) -> dict:
    """The paper's Tables 1 and 2 for one set of inner-node distances (mm).

    ``nominal`` is the wall thickness asked for: one number, or one per node (a
    thickness map), each distance then measured against its own (``nominal_mm`` is
    their mean).
    """
    d = np.asarray(distances, dtype=float)
    rel = d / nominal
    return {
        "nominal_mm": float(np.mean(nominal)),
        "min": float(d.min()), "max": float(d.max()), "mean": float(d.mean()), "std": float(d.std()),
        "share_ge_d": float(np.mean(rel >= 1.0)),
        "share_ge_0.9d": float(np.mean(rel >= 0.9)),
        "share_within_5pct": float(np.mean(np.abs(rel - 1.0) <= 0.05)),
        "share_within_10pct": float(np.mean(np.abs(rel - 1.0) <= 0.10)),
        "nodes": int(d.size),
    }


def _triangles(surface: QuadSurface) -> np.ndarray:
    return surface.triangles()


def intersections(outer: QuadSurface, inner: QuadSurface, spacing: float) -> dict:
    """Self-intersections of the inner surface and crossings of the outer one.

    A crossing is *local* when the two triangles come from quads less than about
    three quad widths apart on the outer surface (a fold), else *global* (two
    distant parts of the wall meeting, as across a narrow lumen).
    """
    tri = _triangles(inner)
    pairs = intersect.self_intersections(inner.points, tri)
    n_quads = len(inner.quads)
    quad_of = np.arange(len(tri)) % n_quads
    centres = outer.points[outer.quads].mean(axis=1)
    if len(pairs):
        gap = np.linalg.norm(centres[quad_of[pairs[:, 0]]] - centres[quad_of[pairs[:, 1]]], axis=1)
        is_global = gap > 3.0 * spacing
    else:
        is_global = np.zeros(0, bool)
    crossing = intersect.surfaces_intersect(inner.points, tri, outer.points, _triangles(outer))
    bad_quads = np.unique(np.concatenate([quad_of[pairs.ravel()], quad_of[crossing[:, 0]]])) \
        if len(pairs) or len(crossing) else np.zeros(0, int)
    return {
        "local_self_intersections": int(np.sum(~is_global)),
        "global_self_intersections": int(np.sum(is_global)),
        "inner_outer_crossings": int(len(crossing)),
        "overlapping_quads": bad_quads,
    }


def wall_quality(mesh: HexMesh, outer: QuadSurface, inner: QuadSurface, outer_reference: TriangleSurface,
                 nominal: float, spacing: float, truth: TriangleSurface | None = None) -> tuple[dict, dict, np.ndarray]:
    """Every check of a built wall.

    Parameters
    ----------
    mesh : HexMesh
    outer, inner : QuadSurface
    outer_reference : TriangleSurface
        A fine triangulation of the outer surface the thickness is measured to.
    nominal : float or (k,) float array
        The wall thickness ``d`` asked for (mm), or the target per outer node.
    spacing : float
        Quad size (mm), to tell local from global intersections.
    truth : TriangleSurface, optional
        The true organ surface (phantoms): thickness is also measured to it.

    Returns
    -------
    report : dict
        JSON-ready.
    cell_data : dict of str to (m,) arrays
        ``scaled_jacobian`` and ``overlapping`` per hexahedron.
    thickness : (k,) float array
        Distance of each inner node to ``outer_reference`` (mm).
    """
    sj = scaled_jacobians(mesh.points, mesh.hexahedra)
    cross = intersections(outer, inner, spacing)
    n_quads = len(mesh.surface_quads)
    overlapping = np.zeros(len(mesh.hexahedra), bool)
    for layer in range(mesh.n_layers):
        overlapping[layer * n_quads + cross["overlapping_quads"]] = True
    distance = geometry.closest_points(inner.points, outer_reference.points, outer_reference.triangles)[0]
    report = {
        "cells": int(len(sj)),
        "nodes": int(len(mesh.points)),
        "layers": int(mesh.n_layers),
        "inverted_cells": int(np.sum(sj <= 0)),
        "degenerate_cells": int(np.sum((sj > 0) & (sj < DEGENERATE))),
        "overlapping_cells": int(overlapping.sum()),
        "scaled_jacobian": {"min": float(sj.min()), "mean": float(sj.mean()),
                            "p01": float(np.percentile(sj, 1)),
                            # Verdict (the library behind VTK's mesh quality) calls 0.5-1 acceptable for hexahedra.
                            "share_ge_0.5": float(np.mean(sj >= ACCEPTABLE))},
        "intersections": {k: v for k, v in cross.items() if k != "overlapping_quads"},
        "thickness": thickness_table(distance, nominal),
    }
    if truth is not None:
        true_outer = geometry.closest_points(inner.points, truth.points, truth.triangles)[0]
        report["thickness_to_truth"] = thickness_table(true_outer, nominal)
    report["valid"] = report["inverted_cells"] == 0 and report["degenerate_cells"] == 0 \
        and report["overlapping_cells"] == 0
    return report, {"scaled_jacobian": sj, "overlapping": overlapping.astype(np.uint8)}, distance
