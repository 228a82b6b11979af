"""Where the lumen is too narrow for two walls: detect it before meshing and cap the thickness.

The paper leaves global intersections as future work: where the organ is narrower than
twice the wall (a pinched or collapsed lumen, or the thin edge of a flattened section),
the inner surfaces of opposite walls would cross. Before any offset we cast a ray from
every outer node along its inward normal to the opposite side of the organ; the distance
``w`` is the local lumen width. The wall thickness there is capped at ``(w - gap) / 2``
so that a gap of at least ``gap`` stays open, and the cap is spread smoothly over the
surface so the inner surface has no step.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from . import geometry
from .errors import GeometryError
from .mesh import QuadSurface, TriangleSurface

log = logging.getLogger(__name__)

__all__ = ["ThicknessPlan", "lumen_width", "deepest_reach", "plan_thickness", "DEFAULT_GAP"]

#: Default smallest lumen kept open, as a share of the wall thickness.
DEFAULT_GAP = 0.2
#: Sections whose deepest point is below this share of the wall are too thin for it.
THIN_SECTION = 0.8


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
    """

    target: np.ndarray
    width: np.ndarray
    capped: np.ndarray
    nominal: float
    gap: float

    def summary(self) -> dict:
        shortfall = self.nominal - self.target
        return {"gap_mm": self.gap, "capped_share": float(np.mean(self.capped)),
                "capped_nodes": int(self.capped.sum()),
                "largest_shortfall_mm": float(shortfall.max()) if len(shortfall) else 0.0,
                "narrowest_lumen_mm": float(np.min(self.width)) if np.isfinite(self.width).any() else None}


def lumen_width(outer: QuadSurface, reference: TriangleSurface, max_distance: float) -> np.ndarray:
    """Distance from each outer node, along its inward normal, to the opposite wall.

    Returns
    -------
    (n,) float array, ``inf`` where nothing is hit within ``max_distance``.
    """
    start = 1e-3 * max_distance
    origins = outer.points - start * outer.normals
    hits = geometry.ray_hits(origins, -outer.normals, reference.points, reference.triangles, max_distance,
                             ignore_within=1e-3 * max_distance)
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
    depth = deepest_reach(outer, reference, np.minimum(width, 2 * nominal + gap), enough=THIN_SECTION * nominal)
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
    return ThicknessPlan(target, width, capped, float(nominal), gap)
