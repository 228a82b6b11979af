"""Local material axes per hexahedron: e1 around, e2 along, e3 out through the wall.

Fibre-reinforced laws (Holzapfel-Gasser-Ogden and the like) need a frame in every
element. Each hexahedron gets an orthonormal, right-handed frame:

* ``e3``, radial: the cell's own through-wall direction, from the centre of its inner
  face (corners 0-3) to the centre of its outer face (corners 4-7), i.e. up its column
  and out of the organ.
* ``e2``, longitudinal: a smooth field of directions along the organ, averaged over the
  cell's outer quad and projected onto the plane normal to ``e3``: the gradient of a
  harmonic function (:func:`harmonic_direction`: cotangent Laplacian on the quads'
  triangles), 0 on one cut end and 1 on the other, or from pole to pole on a closed
  organ (the spline's poles ``v = 0`` and ``v = 1`` where the outer nodes have
  parameters), or from the rim to the farthest point on a cup. The spline's own ``S_v``
  is the obvious alternative but follows the fit's parameter lines, which wander: on a
  fitted straight tube (r = 20 mm, 100 mm, 3 mm quads) the cells' ``S_v`` were up to 6.3
  degrees (mean 1.2) off the axis, the harmonic field 3.2 at most, at the wavy cut
  rims, and 0.1 in the middle half. That matters: with E1 = 10 E2 and a soft
  in-plane shear modulus, a 6 degree tilt softens the hoop direction by about 20 %.
* ``e1 = e2 x e3``, circumferential, so that ``e1 x e2 = e3``.

At a pole every field along the organ turns once around the pole (no smooth tangent
field exists on a closed surface), so within ``pole_radius`` of a pole (by default five
quad edges, where the field would turn by more than about 12 degrees from one cell to
the next) ``e2`` is instead a fixed direction normal to the pole-to-pole axis, projected
onto each cell's tangent plane: the frame stays defined and smooth inside the polar cap
and turns at its rim. Those cells are flagged (``Frames.pole``) and the smoothness
check (:func:`frame_smoothness`) counts the neighbour pairs there apart. At a cut end
nothing special is needed: the field runs straight into the rim.

``--fibre-angles a0,a1,...`` gives one helix angle per layer, in degrees from ``e1``
about ``e3``: ``fibre = cos(a) e1 + sin(a) e2`` (0 circumferential, 90 longitudinal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.sparse.linalg import spsolve

from ..errors import GeometryError, InputError
from ..mesh import HexMesh, QuadSurface
from ..mesh.geometry import triangle_areas
from ..mesh.topology import boundary_components

__all__ = ["Frames", "cell_frames", "harmonic_direction", "fibre_directions",
           "frame_smoothness", "POLE_EDGES", "SMOOTH_DEGREES"]

#: Radius of the polar caps with a fixed reference direction, in quad edges.
POLE_EDGES = 5.0
#: Neighbouring cells' axes differing by more than this (degrees) are reported.
SMOOTH_DEGREES = 15.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


@dataclass(frozen=True)
class Frames:
    """Orthonormal right-handed material axes per hexahedron.

    Attributes
    ----------
    e1, e2, e3 : (m, 3) float arrays
        Circumferential, longitudinal and radial (outward) unit vectors.
    pole : (m,) bool array
        Cells whose ``e2`` is the fixed reference direction (polar caps).
    """

    e1: np.ndarray
    e2: np.ndarray
    e3: np.ndarray
    pole: np.ndarray

    def cell_data(self) -> dict:
        """``{"e1", "e2", "e3"}`` for :attr:`HexMesh.cell_data`."""
        return {"e1": self.e1, "e2": self.e2, "e3": self.e3}


def _cotangent_laplacian(points: np.ndarray, triangles: np.ndarray) -> sp.csr_matrix:
    """Stiffness matrix of linear elements (cotangent weights).

    Negative weights (obtuse triangles, as the diagonals of sheared quads make) are kept:
    clipping them makes the operator inconsistent, and on a fitted straight tube turned
    the field by up to 5.7 degrees off the axis in its middle half (0.1 kept).
    """
    p = points[triangles]
    rows, cols, weights = [], [], []
    for k in range(3):
        i, j = triangles[:, (k + 1) % 3], triangles[:, (k + 2) % 3]
        a, b = p[:, (k + 1) % 3] - p[:, k], p[:, (k + 2) % 3] - p[:, k]
        cot = np.einsum("mk,mk->m", a, b) / np.maximum(np.linalg.norm(np.cross(a, b), axis=1), 1e-300)
        rows += [i, j]
        cols += [j, i]
        weights += [0.5 * cot, 0.5 * cot]
    n = len(points)
    w = sp.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return (sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w).tocsr()


def _edge_graph(points: np.ndarray, triangles: np.ndarray) -> sp.csr_matrix:
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    length = np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1)
    n = len(points)
    return sp.csr_matrix((length, (e[:, 0], e[:, 1])), shape=(n, n)).maximum(
        sp.csr_matrix((length, (e[:, 1], e[:, 0])), shape=(n, n)))


def _farthest(graph: sp.csr_matrix, sources) -> int:
    distance = dijkstra(graph, directed=False, indices=np.atleast_1d(sources), min_only=True)
    distance[~np.isfinite(distance)] = -1.0
    return int(np.argmax(distance))


def harmonic_direction(outer: QuadSurface, ends: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A smooth field along the organ on an outer mesh without parameters.

    The field is the gradient of ``f``, harmonic on the surface (cotangent Laplacian on
    the quads' triangles), with ``f = 0`` on the first end and ``f = 1`` on the second:
    the two cut ends of a tube (its two longest boundary loops unless ``ends`` are
    given), the rim and the farthest node of a cup (one boundary loop), or two poles of
    a closed organ (the ends of an approximate geodesic diameter: the node farthest
    from an arbitrary node, and the node farthest from that one).

    Parameters
    ----------
    outer : QuadSurface
    ends : list of two int arrays, optional
        Node indices where ``f = 0`` and ``f = 1`` (a single node is a pole).

    Returns
    -------
    direction : (n, 3) float array
        Unit gradient of ``f`` at each node (area-weighted mean of its triangles').
    poles : (p, 3) float array
        The single-node ends (poles), where the field turns around.
    """
    points, triangles = outer.points, outer.triangles()
    n = len(points)
    if ends is None:
        loops = sorted(boundary_components(triangles, n), key=len, reverse=True)
        graph = _edge_graph(points, triangles)
        if len(loops) >= 2:
            ends = [loops[0], loops[1]]
        elif len(loops) == 1:
            ends = [loops[0], np.array([_farthest(graph, loops[0])])]
        else:
            a = _farthest(graph, 0)
            ends = [np.array([a]), np.array([_farthest(graph, a)])]
    low, high = (np.unique(np.asarray(e, dtype=np.int64)) for e in ends)
    poles = [e[0] for e in (low, high) if len(e) == 1]
    if not len(low) or not len(high) or np.intersect1d(low, high).size:
        raise GeometryError("the two ends of the direction field must be distinct, non-empty node sets")
    value = np.full(n, np.nan)
    value[low], value[high] = 0.0, 1.0
    fixed = np.isfinite(value)
    lap = _cotangent_laplacian(points, triangles)
    free = np.flatnonzero(~fixed)
    if len(free):
        rhs = -lap[free][:, np.flatnonzero(fixed)] @ value[fixed]
        value[free] = spsolve(lap[free][:, free].tocsc(), rhs)
    if not np.all(np.isfinite(value)):
        raise GeometryError("the direction field is undefined on a part of the surface not connected to its ends")
    # Gradient of the linear interpolant on each triangle, then an area-weighted mean per node.
    p = points[triangles]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.maximum(np.linalg.norm(normal, axis=1), 1e-300)
    unit_normal = normal / area2[:, None]
    grad = np.zeros((len(triangles), 3))
    for k in range(3):
        edge = p[:, (k + 2) % 3] - p[:, (k + 1) % 3]   # the edge opposite corner k, counter-clockwise
        grad += value[triangles[:, k], None] * np.cross(unit_normal, edge)
    grad /= area2[:, None]
    area = triangle_areas(points, triangles)
    direction = np.zeros((n, 3))
    for k in range(3):
        np.add.at(direction, triangles[:, k], area[:, None] * grad)
    return _unit(direction), points[np.array(poles, dtype=np.int64)].reshape(-1, 3)


def _reference(poles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Two orthonormal directions normal to the organ's pole axis: (2, 3)."""
    if len(poles) >= 2:
        axis = poles[1] - poles[0]
    elif len(poles) == 1:
        axis = poles[0] - points.mean(axis=0)
    else:
        axis = np.array([0.0, 0.0, 1.0])
    axis = axis / max(np.linalg.norm(axis), 1e-300)
    first = np.eye(3)[int(np.argmin(np.abs(axis)))]
    first = _unit(first - first @ axis * axis)
    return np.stack([first, np.cross(axis, first)])


def _tangent(v: np.ndarray, e3: np.ndarray) -> np.ndarray:
    return v - np.einsum("mk,mk->m", v, e3)[:, None] * e3


def cell_frames(mesh: HexMesh, outer: QuadSurface, direction: np.ndarray, poles: np.ndarray = (),
                pole_radius: float | None = None) -> Frames:
    """Material axes of every hexahedron.

    Parameters
    ----------
    mesh : HexMesh
        Built by :func:`~thickwall.wall.hexmesh.build_hexmesh` (cell ``l * s + q`` on
        quad ``q`` of ``mesh.surface_quads``).
    outer : QuadSurface
        The outer surface the mesh was built on (its nodes are ``mesh.outer_nodes``).
    direction : (n, 3) float array
        The field along the organ at each outer node.
    poles : (p, 3) float array
        Points where the field turns around (none on a tube).
    pole_radius : float, optional
        Radius of the polar caps (mm); default ``POLE_EDGES`` median quad edges.

    Returns
    -------
    Frames
    """
    direction = np.asarray(direction, dtype=float)
    if direction.shape != outer.points.shape:
        raise InputError("direction must give one vector per outer node")
    poles = np.asarray(poles, dtype=float).reshape(-1, 3)
    corners = mesh.points[mesh.hexahedra[:, :8]]
    e3 = corners[:, 4:].mean(axis=1) - corners[:, :4].mean(axis=1)
    flat = np.linalg.norm(e3, axis=1) == 0
    if flat.any():
        # A degenerate cell (an invalid wall kept with allow_invalid) whose faces share a
        # centroid: through the wall is the normal of its face 0-3 (pointing to face 4-7, as e3 does), or z
        # where that collapsed too.
        face = corners[flat]
        e3[flat] = np.cross(face[:, 2] - face[:, 0], face[:, 3] - face[:, 1])
        e3[flat & (np.linalg.norm(e3, axis=1) == 0)] = (0.0, 0.0, 1.0)
    e3 = _unit(e3)
    quad = np.arange(len(mesh.hexahedra)) % len(mesh.surface_quads)
    nodes = mesh.surface_quads[quad]
    along = _tangent(direction[nodes].sum(axis=1), e3)
    if pole_radius is None:
        edges = outer.edges()
        pole_radius = POLE_EDGES * float(np.median(np.linalg.norm(outer.points[edges[:, 0]] - outer.points[edges[:, 1]],
                                                                  axis=1)))
    centre = outer.points[nodes].mean(axis=1)
    pole = np.zeros(len(e3), bool)
    for p in poles:
        pole |= np.linalg.norm(centre - p, axis=1) < pole_radius
    # Where the field's own directions cancel over the cell (at a pole node) it is undefined too.
    pole |= np.linalg.norm(along, axis=1) < 0.5 * np.linalg.norm(direction[nodes], axis=2).sum(axis=1)
    if pole.any():
        ref = _reference(poles, outer.points)
        a, b = _tangent(np.broadcast_to(ref[0], e3[pole].shape), e3[pole]), \
            _tangent(np.broadcast_to(ref[1], e3[pole].shape), e3[pole])
        use_b = np.linalg.norm(b, axis=1) > 2 * np.linalg.norm(a, axis=1)
        along[pole] = np.where(use_b[:, None], b, a)
    e2 = _unit(along)
    e1 = np.cross(e2, e3)
    lost = np.linalg.norm(e1, axis=1) < 1e-12
    if lost.any():
        # The field along the organ vanishes or runs through the wall there: any axis across e3.
        seed = np.where(np.abs(e3[lost, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        e1[lost] = np.cross(seed, e3[lost])
    e1 = _unit(e1)
    e2 = np.cross(e3, e1)
    return Frames(e1, e2, e3, pole)


def fibre_directions(frames: Frames, layer: np.ndarray, angles_deg) -> np.ndarray:
    """Helical fibres, ``cos(a) e1 + sin(a) e2`` with one angle ``a`` (degrees) per layer.

    Returns
    -------
    (m, 3) float array of unit vectors.
    """
    angles = np.radians(np.asarray(angles_deg, dtype=float).ravel())
    layer = np.asarray(layer)
    if not np.all(np.isfinite(angles)):
        raise InputError("fibre angles must be finite numbers of degrees")
    if len(angles) != int(layer.max()) + 1:
        raise InputError(f"{len(angles)} fibre angles given for {int(layer.max()) + 1} layers (one per layer)")
    a = angles[layer][:, None]
    return np.cos(a) * frames.e1 + np.sin(a) * frames.e2


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.einsum("mk,mk->m", a, b), -1.0, 1.0)))


def _transport(v: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotate ``v`` by the smallest rotation taking unit ``source`` onto unit ``target`` (rows)."""
    axis = np.cross(source, target)
    cos = np.einsum("mk,mk->m", source, target)[:, None]
    # Rodrigues with the unnormalised axis: v cos + (k x v) + k (k.v) / (1 + cos).
    return v * cos + np.cross(axis, v) + axis * np.einsum("mk,mk->m", axis, v)[:, None] / np.maximum(1 + cos, 1e-12)


def neighbour_pairs(mesh: HexMesh) -> np.ndarray:
    """Pairs of cells sharing a face: (p, 2) int array (same layer side by side, and stacked)."""
    quads = mesh.surface_quads
    s = len(quads)
    e = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]]])
    owner = np.tile(np.arange(s), 4)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, owner = key[order], owner[order]
    same = np.flatnonzero(np.all(key[1:] == key[:-1], axis=1))
    side = np.stack([owner[same], owner[same + 1]], axis=1)
    layers = mesh.n_layers
    pairs = [side + l * s for l in range(layers)]
    pairs += [np.stack([np.arange(s) + l * s, np.arange(s) + (l + 1) * s], axis=1) for l in range(layers - 1)]
    return np.concatenate(pairs)


def frame_smoothness(mesh: HexMesh, frames: Frames, limit: float = SMOOTH_DEGREES) -> dict:
    """How much the axes turn between neighbouring cells, and where they turn by more than ``limit``.

    Two angles per pair of face neighbours: the plain angle between their ``e1`` (and
    their ``e2``), which includes the turn of the wall itself (about one quad edge over
    the radius of curvature), and the turn of the field within the wall: the angle
    between one cell's ``e1`` and the other's carried over by the smallest rotation that
    takes its ``e3`` onto the first one's (the same for ``e2``). The pairs over ``limit``
    are counted by the latter, at the poles (a cell of the pair in a polar cap) and
    elsewhere.

    Returns
    -------
    dict
        JSON-ready: pair count, the largest and 99th-percentile angles away from the
        poles, the pairs over ``limit``, and the largest departures from a unit,
        orthogonal, right-handed frame.
    """
    pairs = neighbour_pairs(mesh)
    a, b = pairs[:, 0], pairs[:, 1]
    plain1 = _angles(frames.e1[a], frames.e1[b])
    plain2 = _angles(frames.e2[a], frames.e2[b])
    turn = _angles(frames.e1[a], _unit(_transport(frames.e1[b], frames.e3[b], frames.e3[a])))
    at_pole = frames.pole[pairs].any(axis=1)
    over = turn > limit
    away = ~at_pole
    orth = max(float(np.abs(np.einsum("mk,mk->m", frames.e1, frames.e2)).max()),
               float(np.abs(np.einsum("mk,mk->m", frames.e2, frames.e3)).max()),
               float(np.abs(np.einsum("mk,mk->m", frames.e3, frames.e1)).max()))
    unit = max(float(np.abs(np.linalg.norm(e, axis=1) - 1).max()) for e in (frames.e1, frames.e2, frames.e3))
    handed = np.einsum("mk,mk->m", np.cross(frames.e1, frames.e2), frames.e3)

    def stats(angle):
        return {"max_deg": float(angle[away].max()) if away.any() else 0.0,
                "p99_deg": float(np.percentile(angle[away], 99)) if away.any() else 0.0}

    return {"neighbour_pairs": int(len(pairs)), "limit_deg": float(limit), "e1": stats(plain1),
            "e2": stats(plain2), "field_turn": stats(turn),
            "over_limit": {"at_poles": int(np.sum(over & at_pole)), "elsewhere": int(np.sum(over & away))},
            "pole_cells": int(frames.pole.sum()),
            "largest_unit_error": unit, "largest_dot_between_axes": orth,
            "left_handed_cells": int(np.sum(handed <= 0))}
