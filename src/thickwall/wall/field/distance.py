"""The organ's signed distance on a narrow band of grid nodes around its outer surface.

``phi(x)`` is the distance from ``x`` to the outer surface (its fine reference
triangulation; :func:`~thickwall.mesh.geometry.star_closest_finder`, exact where the
closest triangle touches one of the node's three nearest vertices, which holds in a band
a wall deep, and otherwise over by about ``e^2 / 2 phi`` for triangles of edge ``e``),
positive inside the organ. Its level set ``phi = t`` is the inner surface of a wall of
thickness ``t``: the set of points exactly ``t`` deep, which cannot cross itself or the
outer surface, however sharply the organ curves (where the organ is more convex than
the wall is thick, the level set creases instead of folding).

Only the nodes from a little outside the surface to a little deeper than the wall are
computed: the band grows from the voxels holding the outer nodes, one ring of axis
neighbours at a time, keeping the nodes whose distance lies in the window
(:func:`distance_band`). Its cost is one closest-point query per band node.

The sign is that of ``(foot - x) . n``, ``n`` the reference's vertex normals
interpolated at the foot point. On an open surface (a cut organ), a node whose foot lies
on the cut rim and which lies past the rim rather than under it is *beyond* the wall
(``beyond``): fields treat it as outside the domain, with no flux through the cut.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit

from ...errors import FieldSizeError, GeometryError
from ...mesh import TriangleSurface
from ...mesh.geometry import star_closest_finder, triangle_areas, vertex_normals
from ...mesh.topology import boundary_edges
from ..thickness import min_plus
from .grid import NEIGHBOURS, BandGrid, ijk_at, node_at

__all__ = ["DistanceBand", "distance_band", "ascent_values", "slope_limited", "MAX_BAND_NODES", "BEYOND_SINE",
           "BAND_OVERLAP"]

#: Band nodes at most (each costs a closest-point query and about 200 bytes).
MAX_BAND_NODES = 12_000_000
#: A band whose volume (area times depth) holds this many times ``max_nodes`` is refused before
#: it is grown: only an organ flat over nearly all of it (its inside far shallower than the
#: band's depth) or a surface lying on itself as many times over would take fewer nodes.
BAND_OVERLAP = 16.0
#: Frontier nodes measured at once while the band grows (bounds the closest-point queries' memory).
BAND_CHUNK = 1_000_000
#: A node whose foot is on a cut rim is beyond the wall when its offset from the foot
#: leans past the normal by more than this sine (about 15 degrees).
BEYOND_SINE = 0.25


@dataclass(frozen=True)
class DistanceBand:
    """Signed distances to the outer surface at the band's grid nodes.

    Attributes
    ----------
    grid : BandGrid
    phi : (b,) float array
        Distance to the surface (mm), positive inside the organ.
    foot : (b, 3) float array
        Closest point of each node on the surface.
    triangle : (b,) int array
        A reference triangle holding the foot.
    weights : (b, 3) float array
        The foot's barycentric weights in it.
    beyond : (b,) bool array
        Nodes past a cut rim (never on a closed surface).
    """

    grid: BandGrid
    phi: np.ndarray
    foot: np.ndarray
    triangle: np.ndarray
    weights: np.ndarray
    beyond: np.ndarray


def distance_band(reference: TriangleSurface, seeds: np.ndarray, h: float, inside: float, outside: float,
                  max_nodes: int = MAX_BAND_NODES) -> DistanceBand:
    """Signed distances on the grid nodes within ``[-outside, inside]`` of the surface.

    Parameters
    ----------
    reference : TriangleSurface
        A fine triangulation of the outer surface, outward-oriented; open where the organ is cut.
    seeds : (n, 3) float array
        Points on the surface (the outer nodes): the band grows from their voxels.
    h : float
        Grid spacing (mm).
    inside, outside : float
        Depth of the band inside and outside the surface (mm).
    max_nodes : int
        A band larger than this raises FieldSizeError (a GeometryError).

    Returns
    -------
    DistanceBand
    """
    if not (h > 0 and inside > 0 and outside >= 0):
        raise GeometryError("the distance band needs a positive spacing and depth")
    v, t = reference.points, reference.triangles
    # The band's nodes are about its volume over h^3; grown, a band far over the budget would
    # take gigabytes before it is found so (a closed spline squeezed over a cut: 2.4 GB).
    estimate = float(triangle_areas(v, t).sum()) * (inside + outside) / h ** 3
    if estimate > BAND_OVERLAP * max_nodes:
        raise _too_large(max_nodes, h, f" (about {estimate:.2g})")
    origin, shape = BandGrid.covering(v, h, max(inside, outside) + 2 * h)
    grid = BandGrid(origin, float(h), shape, np.zeros(0, np.int64))
    find = star_closest_finder(v, t)
    normals = vertex_normals(v, t)
    rim = np.zeros(len(v), bool)
    rim[boundary_edges(t).ravel()] = True

    def measure(linear):
        x = origin + h * grid.ijk(linear)
        dist, foot, tri, w = find(x)
        n = np.einsum("nk,nkd->nd", w, normals[t[tri]])
        offset = foot - x
        along = np.einsum("nd,nd->n", offset, n)
        phi = np.where(along >= 0, dist, -dist)
        beyond = np.zeros(len(x), bool)
        if rim.any():
            on_rim = np.all((w <= 1e-9) | rim[t[tri]], axis=1)
            norm = np.maximum(np.linalg.norm(n, axis=1), 1e-300)
            across = np.linalg.norm(offset - (along / norm ** 2)[:, None] * n, axis=1)
            beyond = on_rim & (across > BEYOND_SINE * dist) & (dist > 1e-9 * h)
        return phi, foot, tri, w, beyond

    base = np.floor((np.asarray(seeds, dtype=np.float64) - origin) / h).astype(np.int64)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    # Visited nodes as a bit set over the box (an eighth of a byte a node).
    visited = np.zeros(int(np.prod(shape)) // 8 + 1, np.uint8)

    def unseen(linear):
        linear = _sorted_unique(linear[linear >= 0])
        return linear[((visited[linear >> 3] >> (linear & 7).astype(np.uint8)) & 1) == 0]

    def mark(linear):
        np.bitwise_or.at(visited, linear >> 3, (1 << (linear & 7)).astype(np.uint8))

    frontier = unseen(grid.linear((base[:, None, :] + corners[None]).reshape(-1, 3)))
    mark(frontier)
    kept = []
    count = 0
    while len(frontier):
        grown = []
        for start in range(0, len(frontier), BAND_CHUNK):
            chunk = frontier[start:start + BAND_CHUNK]
            phi, foot, tri, w, beyond = measure(chunk)
            keep = (phi <= inside) & (phi >= -outside)
            kept.append((chunk[keep], phi[keep], foot[keep], tri[keep], w[keep], beyond[keep]))
            grown.append(kept[-1][0])
            count += len(grown[-1])
            if count > max_nodes:
                raise _too_large(max_nodes, h)
        ijk = grid.ijk(np.concatenate(grown))
        candidates = []
        for axis, step in NEIGHBOURS:
            moved = ijk.copy()
            moved[:, axis] += step
            candidates.append(grid.linear(moved))
        frontier = unseen(np.concatenate(candidates)) if candidates else np.zeros(0, np.int64)
        mark(frontier)
    linear = np.concatenate([k[0] for k in kept])
    order = np.argsort(linear, kind="stable")
    parts = [np.concatenate([k[i] for k in kept])[order] for i in range(1, 6)]
    return DistanceBand(BandGrid(origin, float(h), shape, linear[order]), *parts)


def _too_large(max_nodes: int, h: float, about: str = "") -> FieldSizeError:
    return FieldSizeError(f"the wall's distance field would need over {max_nodes:.3g} grid nodes at {h:.2g} mm"
                          f"{about}; choose a thicker wall or coarser quads")


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    """``np.unique`` of an int array by sorting (faster here than numpy's hash table)."""
    values = np.sort(values, kind="stable")
    if len(values) == 0:
        return values
    return values[np.concatenate([[True], values[1:] != values[:-1]])]


def ascent_values(band: DistanceBand) -> np.ndarray:
    """The distance at the end of the steepest ascent of ``phi`` from each node: (b,) float array.

    Each node points to the neighbour (of 26) towards which ``phi`` rises most steeply (none at
    a local maximum); the pointers are followed to their end (pointer doubling). From a point under
    the surface the ascent runs inwards, then along the ridge of ``phi`` (the organ's medial
    surface) while it rises: it ends where the organ is locally thickest. So it is the
    half-thickness of a thin section (a collapsed lumen, seen from its flat sides or from its
    edge alike), but not the small depth at which the normals over a sharp convex edge
    meet, where the ridge goes on rising into the organ. An ascent that reaches the band's
    inner edge ends there (the organ is at least that deep). Nodes past a cut rim do not lead
    anywhere. The pointers are found in compiled code (:func:`_ascent_pointers`; its
    numpy version, :func:`ascent_pointers_reference`, is its test's reference).
    """
    grid, phi = band.grid, band.phi
    up = _ascent_pointers(np.ascontiguousarray(grid.index, dtype=np.int64), *grid.table,
                          np.ascontiguousarray(phi, dtype=np.float64), np.ascontiguousarray(band.beyond))
    for _ in range(64):
        nxt = up[up]
        if np.array_equal(nxt, up):
            break
        up = nxt
    return phi[up]


#: The 26 neighbour offsets of a node, in the order the ascent tries them (ties go to the first): all
#: 26, so that a ridge that rises along a diagonal has no false maximum.
_OFFSETS = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)],
                    dtype=np.int64)


@njit(cache=True)
def _ascent_pointers(index, shape, blocks, slots, phi, beyond):
    """Each band node's steepest-ascent neighbour among the 26 (itself at a local maximum): (b,) int array."""
    n = len(index)
    up = np.arange(n)
    for p in range(n):
        i, j, k = ijk_at(index[p], shape)
        best, here = phi[p], phi[p]
        ui, uj, uk = i, j, k
        for o in range(len(_OFFSETS)):
            di, dj, dk = _OFFSETS[o, 0], _OFFSETS[o, 1], _OFFSETS[o, 2]
            q = node_at(i + di, j + dj, k + dk, shape, blocks, slots)
            if q < 0 or beyond[q] or not phi[q] > here:
                continue
            rise = (phi[q] - here) / np.sqrt(float(di * di + dj * dj + dk * dk))
            if up[p] == p:
                length = 1.0
            else:
                ei, ej, ek = ui - i, uj - j, uk - k
                length = max(np.sqrt(float(ei * ei + ej * ej + ek * ek)), 1.0)
            if rise > (best - here) / length:
                best, up[p] = phi[q], q
                ui, uj, uk = i + di, j + dj, k + dk
    return up


def ascent_pointers_reference(band: DistanceBand) -> np.ndarray:
    """:func:`_ascent_pointers` in numpy (its reference in the tests)."""
    grid, phi = band.grid, band.phi
    nodes = np.arange(grid.size)
    best, up = phi.copy(), nodes.copy()
    ijk = grid.ijk(grid.index)
    for offset in _OFFSETS:
        j = grid.find_sorted(grid.linear(ijk + offset))
        ok = j >= 0
        jj = np.maximum(j, 0)
        rise = (phi[jj] - phi) / np.linalg.norm(offset)          # steepest by slope, not by value
        higher = ok & ~band.beyond[jj] & (phi[jj] > phi) & (rise > (best - phi) / np.where(up == nodes, 1.0, _length(
            ijk, up, grid)))
        best[higher], up[higher] = phi[jj[higher]], jj[higher]
    return up


def slope_limited(band: DistanceBand, values: np.ndarray, slope: float) -> np.ndarray:
    """The largest field under ``values`` that rises by at most ``slope`` per mm between band nodes.

    ``min_j (values_j + slope * d(i, j))``, ``d`` the shortest path along the grid's axis edges
    through the organ (a value passes along an edge from a node inside, ``phi > 0`` and not past
    a cut rim, only: nodes outside take values but pass none on, so nothing is passed across the
    outside, however close two parts of the surface come there). It is continuous by construction, wherever ``values`` jumps: a
    target taken from each point's foot jumps across the organ's medial surface where the two
    sides' targets differ, and its level set would then have a step there that no streamline
    can end on. A min-plus distance transform (:func:`~thickwall.wall.thickness.min_plus`) on
    the directed graph of those edges.

    Parameters
    ----------
    band : DistanceBand
    values : (b,) float array, > 0
    slope : float
        mm per mm, > 0.

    Returns
    -------
    (b,) float array, <= ``values``
    """
    values = np.asarray(values, dtype=np.float64)
    if not slope > 0:
        raise GeometryError("the slope limit must be positive")
    if len(values) == 0 or values.max() - values.min() <= 1e-12 * max(abs(values.max()), 1.0):
        return values.copy()
    grid = band.grid
    inside = (band.phi > 0) & ~band.beyond
    nodes = np.arange(grid.size)
    start, end = [], []
    for axis in range(3):
        j = grid.neighbour(nodes, axis, 1)
        ok = j >= 0
        a, b = nodes[ok], j[ok]
        # an edge passes a value on from a node inside only: outside nodes take, never give
        start += [a[inside[a]], b[inside[b]]]
        end += [b[inside[a]], a[inside[b]]]
    start, end = np.concatenate(start), np.concatenate(end)
    graph = sp.coo_matrix((np.full(len(start), grid.h), (start, end)), shape=(grid.size, grid.size))
    return min_plus(graph, values, slope)


def _length(ijk, up, grid):
    """Length (in voxels) of the step from each node to ``up``."""
    return np.maximum(np.linalg.norm(grid.ijk(grid.index[up]) - ijk, axis=1), 1.0)
