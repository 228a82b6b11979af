"""Where the lumen is too narrow for two walls: detect it before meshing and cap the thickness.

The paper leaves global intersections as future work: where the organ is narrower than
twice the wall (a pinched or collapsed lumen, or the thin edge of a flattened section),
the inner surfaces of opposite walls would cross. Before any offset we cast a ray from
every outer node along its inward normal to the opposite side of the organ; the distance
``w`` is the local lumen width. The wall thickness there is capped at ``(w - gap) / 2``
so that a gap of at least ``gap`` stays open. Only the wall a ray leaves the organ
through counts, so folds of the same wall that face each other across a crease outside
the organ (where a ray starts over the crease and enters the organ first) are no lumen.

A pinched section seen along its length (the thin edge of a flattened lumen) has a wide
``w`` but no room for the wall: the deepest probe along the node's inward normal is
short of ``THIN_SECTION`` walls, and it lies on the section's mid-surface, with the
organ's surface about as near on both sides (:func:`thin_sections`). There the target is
capped to that depth. A normal that only passes near the next fold also has shallow
probes, but the surface near them is on one side (the fold): no cap there.

The caps are spread by a gradient limit, not by averaging: a node's target may exceed a
neighbour's by at most ``slope`` times their distance (a min-plus distance transform on
the quad edges, Dijkstra from every node at once), so the inner surface has no step, leans
by at most atan(slope) from the outer one, and a cap stays where the lumen is narrow
instead of spreading ten rings. A node counts as capped when its target is more than
``MATERIAL`` (5 %) below the wall, the share the report's thickness classes resolve.

A wall at least as thick as the organ's largest inscribed sphere's radius leaves no lumen
anywhere; :func:`inscribed_radius` estimates that radius and the plan refuses such a wall.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from ..mesh import intersect
from ..mesh.geometry import closest_points
from ..errors import GeometryError
from ..mesh import QuadSurface, TriangleSurface

log = logging.getLogger(__name__)

__all__ = ["ThicknessPlan", "lumen_width", "inward_widths", "deepest_reach", "thin_sections",
           "inscribed_radius", "gradient_limited", "plan_thickness", "DEFAULT_GAP", "DEFAULT_SLOPE"]

#: Default smallest lumen kept open, as a share of the wall thickness.
DEFAULT_GAP = 0.2
#: Sections whose deepest point is below this share of the wall are too thin for it.
THIN_SECTION = 0.8
#: The thin-section test looks for the organ's other side within this many depths of
#: the deepest probe (a section whose faces are 35 degrees apart still has both sides).
SIDES = 1.25
#: Default gradient limit of the target thickness (mm per mm along the surface).
DEFAULT_SLOPE = 0.5
#: A node is capped when its target is below (1 - MATERIAL) walls.
MATERIAL = 0.05
#: Outer nodes whose full inward ray is cast for :func:`inscribed_radius`, at most.
RADIUS_RAYS = 500


@dataclass(frozen=True)
class ThicknessPlan:
    """Target thickness per outer node, after capping.

    Attributes
    ----------
    target : (n,) float array
        Thickness to build at each outer node (mm).
    width : (n,) float array
        Lumen width along the inward normal (``inf`` where no opposite wall was found).
    capped : (n,) bool array
        Nodes whose target is materially below the nominal thickness (by over ``MATERIAL``).
    nominal : float
    gap : float
    inscribed_radius : float
        Estimated radius of the largest sphere inside the organ (mm), from below.
    """

    target: np.ndarray
    width: np.ndarray
    capped: np.ndarray
    nominal: float
    gap: float
    inscribed_radius: float

    def recapped(self, target: np.ndarray) -> "ThicknessPlan":
        """The same plan with a lower ``target`` (caps found later, as the geometric offset's)."""
        target = np.minimum(self.target, target)
        return ThicknessPlan(target, self.width, target < self.nominal * (1 - MATERIAL), self.nominal, self.gap,
                             self.inscribed_radius)

    def summary(self) -> dict:
        shortfall = self.nominal - self.target
        return {"gap_mm": self.gap, "capped_share": float(np.mean(self.capped)),
                "capped_nodes": int(self.capped.sum()),
                "largest_shortfall_mm": float(shortfall.max()) if len(shortfall) else 0.0,
                "narrowest_lumen_mm": float(np.min(self.width)) if np.isfinite(self.width).any() else None,
                "inscribed_radius_mm": self.inscribed_radius}


def lumen_width(outer: QuadSurface, reference: TriangleSurface, max_distance: float) -> np.ndarray:
    """Distance from each outer node, along its inward normal, to the opposite wall.

    Returns
    -------
    (n,) float array, ``inf`` where nothing is hit within ``max_distance``.
    """
    return inward_widths(outer.points, outer.normals, reference, max_distance)


def inward_widths(points: np.ndarray, normals: np.ndarray, reference: TriangleSurface,
                  max_distance: float) -> np.ndarray:
    """Distance from each point (n, 3), along minus its outward normal (n, 3), to the wall
    where the ray leaves the closed ``reference`` (``inf`` if none within ``max_distance``)."""
    # No ray inside the organ is longer than its bounding box's diagonal: clip to it, so
    # that the start a little inside the surface stays little for a huge max_distance.
    max_distance = min(max_distance, float(np.linalg.norm(np.ptp(reference.points, axis=0))))
    start = 1e-3 * max_distance
    # Only the wall a ray leaves through counts: where the reference's chords pass inside
    # the node (convex parts, coarse quads), the ray enters through them first.
    hits = intersect.ray_hits(points - start * normals, -normals, reference.points, reference.triangles,
                             max_distance, ignore_within=start, exits_only=True)
    return hits + start


def deepest_reach(outer: QuadSurface, reference: TriangleSurface, length: np.ndarray,
                  samples: int = 12, enough: float = np.inf) -> np.ndarray:
    """Largest distance to the outer surface met along each inward normal, up to ``length``.

    No point of the wall under a node can be deeper than this: across a narrow lumen it
    is half the lumen's width, and at the thin edge of a pinched section the half-height
    of the section, where a ray along the section would see a wide lumen.

    Parameters
    ----------
    outer : QuadSurface
    reference : TriangleSurface
        A fine triangulation of the same surface.
    length : (n,) float array
        How far to probe along each inward normal (mm).
    samples : int
        Probes per normal.
    enough : float
        Depths of at least this much are all alike to the caller: they are reported as
        ``enough`` (the search stops there, which is what makes it fast).

    Returns
    -------
    (n,) float array (mm)
    """
    # The nearest vertex of the fine reference is close enough for a cap decision
    # (it overestimates by at most half its spacing) and far cheaper than exact distances.
    # Probes far from every vertex are slow to answer in a k-d tree; big leaves and an
    # upper bound on the distance keep it fast.
    tree = cKDTree(reference.points, leafsize=64)

    def reach(nodes, fractions):
        probes = outer.points[nodes, None, :] - (length[nodes, None] * fractions)[:, :, None] \
            * outer.normals[nodes, None, :]
        distance = tree.query(probes.reshape(-1, 3), distance_upper_bound=enough, workers=-1)[0]
        return np.minimum(distance, enough).reshape(len(nodes), len(fractions)).max(axis=1)

    # Half-way down is the deepest point of an open lumen: most nodes are settled there.
    depth = reach(np.arange(len(outer.points)), np.array([0.5]))
    rest = np.flatnonzero(depth < enough)
    if len(rest):
        depth[rest] = np.maximum(depth[rest], reach(rest, (np.arange(samples) + 1) / samples))
    return depth


def inscribed_radius(outer: QuadSurface, reference: TriangleSurface, depth: np.ndarray | None = None,
                     rays: int = RADIUS_RAYS, tree: cKDTree | None = None) -> float:
    """Estimate, from below, the radius of the largest sphere that fits inside the organ.

    The midpoint of a node's inward ray to the opposite wall is inside the organ, so its
    distance to the surface is the radius of a sphere inside it. The estimate is the
    largest such distance over ``rays`` nodes spread over the surface (their rays cast
    right across the organ) and over ``depth``, the deepest reach under the nodes
    (:func:`deepest_reach`), which finds the thick parts the spread nodes may miss.

    Parameters
    ----------
    outer : QuadSurface
    reference : TriangleSurface
        A fine triangulation of the same outer surface.
    depth : float array, optional
        Deepest reach under nodes whose probes stay inside the organ (on an open tube,
        a ray may leave through a cut end).
    rays : int
    tree : cKDTree, optional
        Of ``reference.points``.

    Returns
    -------
    float
        At most the true radius, but for the distances being to the nearest reference
        vertex, which may exceed those to the surface by the size of its triangles.
    """
    tree = tree or cKDTree(reference.points)
    nodes = np.unique(np.linspace(0, len(outer.points) - 1, min(rays, len(outer.points))).round().astype(int))
    across = float(np.linalg.norm(np.ptp(reference.points, axis=0)))
    width = inward_widths(outer.points[nodes], outer.normals[nodes], reference, across)
    hit = np.isfinite(width)                 # a ray out through an open end has no midpoint inside
    middle = outer.points[nodes[hit]] - 0.5 * width[hit, None] * outer.normals[nodes[hit]]
    radius = tree.query(middle)[0].max() if hit.any() else 0.0
    return float(max(radius, np.max(depth) if depth is not None and len(depth) else 0.0))


def thin_sections(points: np.ndarray, normals: np.ndarray, reference: TriangleSurface, length: np.ndarray,
                  below: float = np.inf, samples: int = 12, sides: float = SIDES,
                  tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Whether the deepest probe under each point lies between two sides of the organ.

    The deepest of ``samples`` probes along the node's inward normal (up to ``length``) is
    at depth ``r`` below the surface. In a section thinner than the wall, seen along its
    length, it lies on the section's mid-surface: surface points at about ``r`` lie on
    both sides of it. Where the normal only passes near another fold, they lie on one
    side (that fold), and the lumen beyond it is wide: no thin section. The sides are
    told apart by the directions from the probe to its closest point on the surface and
    to the reference vertices within ``sides * r`` (plus a vertex spacing): one more than
    120 degrees from the first is on the other side.

    Parameters
    ----------
    points, normals : (k, 3) float arrays
        Points on the surface and their outward unit normals.
    reference : TriangleSurface
        A fine closed triangulation of the surface.
    length : (k,) float array
        How far to probe along each inward normal (mm).
    below : float
        Only probes shallower than this are tested for sides (the others: False).
    samples : int
    sides : float
        Radius, in deepest depths, in which the other side is looked for (> 1).
    tree : cKDTree, optional
        Of ``reference.points``.

    Returns
    -------
    two_sided : (k,) bool array
    depth : (k,) float array
        The deepest probe's distance to the nearest reference vertex (mm).
    """
    tree = tree or cKDTree(reference.points)
    fractions = (np.arange(samples) + 1) / samples
    probes = points[:, None, :] - (length[:, None] * fractions)[:, :, None] * normals[:, None, :]
    distance = tree.query(probes.reshape(-1, 3), workers=-1)[0]
    pick = np.arange(len(points)) * samples + distance.reshape(len(points), samples).argmax(axis=1)
    depth = distance[pick]
    two_sided = np.zeros(len(points), bool)
    test = np.flatnonzero(depth < below)
    if len(test) == 0:
        return two_sided, depth
    point = probes.reshape(-1, 3)[pick[test]]
    own = closest_points(point, reference.points, reference.triangles)[1] - point
    own /= np.maximum(np.linalg.norm(own, axis=1, keepdims=True), 1e-12)
    spacing = float(np.median(tree.query(reference.points[:: max(1, len(reference.points) // 2000)], k=2)[0][:, 1]))
    for k, near in enumerate(tree.query_ball_point(point, sides * depth[test] + spacing)):
        u = reference.points[near] - point[k]
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
        two_sided[test[k]] = bool(np.min(u @ own[k]) < -0.5)
    return two_sided, depth


def _is_closed(quads: np.ndarray) -> bool:
    """Whether every edge of the quads is shared by two of them."""
    e = np.sort(np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]]]), axis=1)
    return bool(np.all(np.unique(e, axis=0, return_counts=True)[1] >= 2))


def _edge_graph(points: np.ndarray, quads: np.ndarray) -> sp.csr_matrix:
    """Symmetric sparse graph of the quad edges, weighted by their lengths."""
    e = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    w = np.maximum(np.linalg.norm(points[e[:, 1]] - points[e[:, 0]], axis=1), 1e-12)
    n = len(points)
    return sp.csr_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))


def gradient_limited(target: np.ndarray, points: np.ndarray, quads: np.ndarray, slope: float) -> np.ndarray:
    """The largest field below ``target`` whose rise along any quad edge is at most ``slope``
    times its length: ``min_j (target_j + slope * d(i, j))``, ``d`` the shortest path on
    the quad edges.

    Computed as one Dijkstra run from a virtual source joined to every node ``j`` by an
    edge of length ``target_j / slope`` (a min-plus distance transform); nodes already at
    the largest target do not need the source.

    Parameters
    ----------
    target : (n,) float array, > 0
    points : (n, 3) float array
    quads : (m, 4) int array
    slope : float, > 0

    Returns
    -------
    (n,) float array, <= target
    """
    low = np.flatnonzero(target < target.max())
    if len(low) == 0:
        return target.copy()
    return min_plus(_edge_graph(points, quads), target, slope, low)


def min_plus(graph: sp.spmatrix, values: np.ndarray, slope: float, sources: np.ndarray | None = None) -> np.ndarray:
    """``min(values_i, min_j (values_j + slope * d(i, j)))``: a min-plus distance transform.

    ``d(i, j)`` is the shortest path from ``j`` to ``i`` along ``graph``'s edges (a sparse
    (n, n) matrix of edge lengths, ``graph[a, b]`` the edge from ``a`` to ``b``; symmetric for an
    undirected graph), ``j`` over ``sources`` (default: every node). One Dijkstra run from a
    virtual source joined to every source ``j`` by an edge of length ``values_j / slope``.

    Parameters
    ----------
    graph : (n, n) sparse matrix
    values : (n,) float array, > 0
    slope : float, > 0
    sources : (s,) int array, optional

    Returns
    -------
    (n,) float array, <= ``values``
    """
    n = len(values)
    sources = np.arange(n) if sources is None else np.asarray(sources)
    graph = sp.coo_matrix(graph)
    rows = np.concatenate([np.zeros(len(sources), np.int64), graph.row + 1])
    cols = np.concatenate([sources + 1, graph.col + 1])
    lengths = np.concatenate([values[sources] / slope, graph.data])
    full = sp.csr_matrix((lengths, (rows, cols)), shape=(n + 1, n + 1))
    reach = dijkstra(full, directed=True, indices=0)[1:]
    return np.minimum(values, slope * reach)


def plan_thickness(outer: QuadSurface, reference: TriangleSurface, nominal: float,
                   gap: float | None = None, slope: float = DEFAULT_SLOPE, sections: bool = True) -> ThicknessPlan:
    """Capped target thickness for every outer node.

    Parameters
    ----------
    outer : QuadSurface
    reference : TriangleSurface
        A fine triangulation of the same outer surface (for the ray casts).
    nominal : float
        The wall thickness asked for (mm).
    gap : float, optional
        Smallest lumen to keep open (mm); default ``DEFAULT_GAP * nominal``.
    slope : float
        Gradient limit of the target along the surface (mm per mm), > 0.
    sections : bool
        Also cap where the deepest point under a node is short of the wall
        (:func:`thin_sections`); without it only the lumen width along the inward normal caps.

    Returns
    -------
    ThicknessPlan
    """
    gap = DEFAULT_GAP * nominal if gap is None else float(gap)
    if gap < 0:
        raise GeometryError("the lumen gap must not be negative")
    if not slope > 0:
        raise GeometryError("the thickness slope must be positive")
    width = lumen_width(outer, reference, 2 * nominal + gap)
    target = np.minimum(nominal, np.maximum(width - gap, 0.0) / 2)
    # Depths of a wall or more prove a lumen: the search may stop there.
    length = np.minimum(width, 2 * nominal + gap)
    tree = cKDTree(reference.points)
    depth = deepest_reach(outer, reference, length, enough=nominal * (1 + 1e-6))
    inside = np.isfinite(width) | _is_closed(outer.quads)      # short rays that hit nothing stay inside
    radius = inscribed_radius(outer, reference, depth[inside], tree=tree)
    if nominal >= radius:
        raise GeometryError(f"a wall of {nominal:g} mm leaves no lumen anywhere: the largest sphere inside the "
                            f"organ has a radius of about {radius:.2f} mm; choose a thinner wall")
    # Where even the deepest point under a node is well short of the wall (a pinched
    # section seen along its length), cap there too; but not where the normal only
    # passes near the next fold (the lumen beyond is wide): the section must be two-sided.
    thin = (depth < THIN_SECTION * nominal) & sections
    if thin.any():
        candidates = np.flatnonzero(thin)
        thin[candidates] = thin_sections(outer.points[candidates], outer.normals[candidates], reference,
                                         length[candidates], tree=tree)[0]
    target[thin] = np.minimum(target[thin], np.maximum(depth[thin] - gap / 2, 0.0))
    if np.all(target < 0.05 * nominal):
        raise GeometryError(f"a wall of {nominal:g} mm leaves no lumen anywhere: the organ is at most "
                            f"{np.nanmax(np.where(np.isfinite(width), width, np.nan)):.2f} mm across")
    target = gradient_limited(np.maximum(target, 0.05 * nominal), outer.points, outer.quads, slope)
    capped = target < nominal * (1 - MATERIAL)
    if capped.any():
        log.info("lumen narrower than two walls at %d nodes (%.1f %%): thickness capped down to %.2f mm",
                 capped.sum(), 100 * capped.mean(), target.min())
    return ThicknessPlan(target, width, capped, float(nominal), gap, radius)
