"""Where the lumen is too narrow for two walls: detect it before meshing and cap the thickness.

The paper leaves global intersections as future work: where the organ is narrower than
twice the wall (a pinched or collapsed lumen, or the thin edge of a flattened section),
the inner surfaces of opposite walls would cross. Before any offset we cast a ray from
every outer node along its inward normal to the opposite side of the organ; the distance
``w`` is the local lumen width. The wall thickness there is capped at ``(w - gap) / 2``
so that a gap of at least ``gap`` stays open, and the cap is spread smoothly over the
surface so the inner surface has no step.

A wall at least as thick as the organ's largest inscribed sphere's radius leaves no lumen
anywhere; :func:`inscribed_radius` estimates that radius and the plan refuses such a wall.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..mesh import intersect
from ..errors import GeometryError
from ..mesh import QuadSurface, TriangleSurface

log = logging.getLogger(__name__)

__all__ = ["ThicknessPlan", "lumen_width", "deepest_reach", "inscribed_radius", "plan_thickness",
           "DEFAULT_GAP"]

#: Default smallest lumen kept open, as a share of the wall thickness.
DEFAULT_GAP = 0.2
#: Sections whose deepest point is below this share of the wall are too thin for it.
THIN_SECTION = 0.8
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
        Nodes whose target is below the nominal thickness.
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
    return _inward_hits(outer.points, outer.normals, reference, max_distance)


def _inward_hits(points, normals, reference, max_distance):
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
        distance = tree.query(probes.reshape(-1, 3), distance_upper_bound=enough)[0]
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
    width = _inward_hits(outer.points[nodes], outer.normals[nodes], reference, across)
    hit = np.isfinite(width)                 # a ray out through an open end has no midpoint inside
    middle = outer.points[nodes[hit]] - 0.5 * width[hit, None] * outer.normals[nodes[hit]]
    radius = tree.query(middle)[0].max() if hit.any() else 0.0
    return float(max(radius, np.max(depth) if depth is not None and len(depth) else 0.0))


def _is_closed(quads: np.ndarray) -> bool:
    """Whether every edge of the quads is shared by two of them."""
    e = np.sort(np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]]]), axis=1)
    return bool(np.all(np.unique(e, axis=0, return_counts=True)[1] >= 2))


def _neighbour_matrix(quads: np.ndarray, n: int) -> sp.csr_matrix:
    e = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]]])
    a = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    a = ((a + a.T) > 0).astype(float)
    degree = np.asarray(a.sum(axis=1)).ravel()
    return sp.diags(1.0 / np.maximum(degree, 1)) @ a


def plan_thickness(outer: QuadSurface, reference: TriangleSurface, nominal: float,
                   gap: float | None = None, smoothing: int = 10) -> ThicknessPlan:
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
    smoothing : int
        Rounds of spreading the cap to the neighbours (each keeps the cap where it is lower).

    Returns
    -------
    ThicknessPlan
    """
    gap = DEFAULT_GAP * nominal if gap is None else float(gap)
    if gap < 0:
        raise GeometryError("the lumen gap must not be negative")
    width = lumen_width(outer, reference, 2 * nominal + gap)
    target = np.minimum(nominal, np.maximum(width - gap, 0.0) / 2)
    # Depths of a wall or more prove a lumen: the search may stop there.
    depth = deepest_reach(outer, reference, np.minimum(width, 2 * nominal + gap), enough=nominal * (1 + 1e-6))
    inside = np.isfinite(width) | _is_closed(outer.quads)      # short rays that hit nothing stay inside
    radius = inscribed_radius(outer, reference, depth[inside])
    if nominal >= radius:
        raise GeometryError(f"a wall of {nominal:g} mm leaves no lumen anywhere: the largest sphere inside the "
                            f"organ has a radius of about {radius:.2f} mm; choose a thinner wall")
    # Where even the deepest point under a node is well short of the wall (a pinched
    # section seen along its length), cap there too; a little short of the wall is what
    # a sharp edge looks like, and the contact springs keep its two sides apart.
    thin = depth < THIN_SECTION * nominal
    target[thin] = np.minimum(target[thin], np.maximum(depth[thin] - gap / 2, 0.0))
    if np.all(target < 0.05 * nominal):
        raise GeometryError(f"a wall of {nominal:g} mm leaves no lumen anywhere: the organ is at most "
                            f"{np.nanmax(np.where(np.isfinite(width), width, np.nan)):.2f} mm across")
    # Spread the cap smoothly: a node's target is at most the mean of its neighbours' plus
    # what it had, so the inner surface has no step where the cap starts.
    if np.any(target < nominal):
        average = _neighbour_matrix(outer.quads, len(target))
        for _ in range(smoothing):
            target = np.minimum(target, 0.5 * (target + average @ target))
    target = np.maximum(target, 0.05 * nominal)
    capped = target < nominal * (1 - 1e-9)
    if capped.any():
        log.info("lumen narrower than two walls at %d nodes (%.1f %%): thickness capped down to %.2f mm",
                 capped.sum(), 100 * capped.mean(), target.min())
    return ThicknessPlan(target, width, capped, float(nominal), gap, radius)
