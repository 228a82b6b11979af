"""The geometric offset: the inner surface a level set of the organ's distance, columns along a harmonic field.

The paper's conclusion names "a purely geometric orientation" as the next step. This
method builds the wall from two fields and no tuned force:

1. ``phi``, the exact distance to the outer surface, on a narrow band of a voxel grid
   (:func:`~thickwall.wall.field.distance_band`). The inner surface is its level set
   ``phi = T``, ``T`` each point's target thickness (``d``, a thickness map, or the cap
   where the lumen is narrower than two walls): every inner node lies exactly ``T`` from
   the outer surface, and the level set cannot cross itself or the outer surface; where the
   organ is more convex than the wall is thick it creases, with no fold. ``T`` at a point is
   its foot's target, limited to rise at most ``slope`` mm per mm through the organ
   (:func:`~thickwall.wall.field.slope_limited`): a foot's target alone jumps across a
   medial surface whose two sides' targets differ (a section capped on one side more than on
   the other), and the level set would have a step there that no streamline can end on.
2. ``u``, the harmonic field in the wall between them (0 on the outer surface, 1 on the
   inner; :func:`~thickwall.wall.field.harmonic_field`). Each outer node's column is the
   streamline of ``grad u`` from it to the inner surface, and its layer nodes are where
   the streamline crosses the level sets ``u = c_l`` of the layer fractions. Streamlines
   of one smooth gradient field never cross, so neither do the columns, and the layers
   are nested level sets.

The grid's spacing is derived from the wall and the quads: at most half the quads' edge
and a quarter of the typical target thickness (``GeometricOptions``). Each inner node is
finally moved onto the exact level set (Newton steps along the exact distance's
gradient, with the closest-point search), so its distance to the outer surface is its
target to within ``1e-3`` mm whatever the grid.

Streamlines cannot cross, but their discrete columns can where the field is not resolved: a
focus of the outer surface's normals shallower than the wall, a crease of the inner surface
finer than the grid (the shared real rectum at 5.5 mm has such a site where three lobes meet).
Where cells then still fold, cross, or have a scaled Jacobian under ``thin_below`` after the
optimisers, the wall is thinned there (depth times ``thin_factor``, spread by the slope limit)
and solved again, while each round leaves fewer such cells and at most ``thin_budget`` of the
nodes end over 10 % short; those nodes keep their target and count as short of it. A round that
leaves no fewer such cells is judged piece by piece before it is given up: thinning one site can
fold cells elsewhere that were only poor (on the shared real rectum at 2 mm, a second round
thinned about its last 2 folded columns and left 14), so the pieces of thinned nodes where it
left more invalid columns than before keep their depth, and the rest is solved again without
them. A thin wall's columns end before the focus, so the fix converges to a valid wall; over a
collapsed section the gap kept open (build's retry) is the fix instead, at the wall's thickness.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from ...errors import GeometryError
from ...mesh import QuadSurface, TriangleSurface
from ...mesh.geometry import closest_point_finder, star_closest_finder, vertex_normals
from ..field import ascent_values, distance_band, harmonic_field, slope_limited, trace
from ..thickness import DEFAULT_SLOPE, gradient_limited
from ..quality import DEGENERATE, intersections, scaled_jacobians, trial_jacobians
from ..untangle import column_cells, untangle_patches
from ...mesh.topology import edge_adjacency, masked_regions, quad_boundary_edges
from .common import inner_normals
from .kernels import greedy_sets
from .rims import MIN_JACOBIAN

log = logging.getLogger(__name__)

#: An end this close to the inner surface's exact level (mm) is on it: it takes no more Newton steps.
SNAPPED = 1e-6

__all__ = ["GeometricOptions", "GeometricResult", "offset_geometric", "offset_to_lumen", "column_lengths",
           "grid_spacing", "open_gap"]


@dataclass(frozen=True)
class GeometricOptions:
    """Parameters of the geometric offset; each relative to the geometry.

    Attributes
    ----------
    across : float
        Grid nodes across the median target thickness (the spacing is that over this).
    quad_share : float
        The grid spacing is at most this share of the quads' median edge.
    step_share : float
        Streamline steps of at most this share of the grid spacing.
    snap_rounds : int
        Newton steps of each inner node onto the exact level set.
    relax_goal : float
        Columns of cells whose worst scaled Jacobian is below this are relaxed (the
        share Verdict calls acceptable for hexahedra starts at 0.5).
    relax_rounds : int
        Rounds of relaxation at most.
    optimise_goal : float
        Then the inner nodes of cells below this are moved on their level set to raise
        their worst cell (:func:`_optimise`), and the layer nodes of cells still below it
        (:func:`_optimise_layers`). 0.5, the relaxation's goal (the start of Verdict's
        acceptable range): at 0.3 the optimisers left the cells between 0.3 and 0.5 to the
        relaxation alone (on a warped S-rectum, 304 of its 371 cells under 0.5 were in the
        innermost layer, worst at inner quads with 27-degree corners). Development on held-out
        set 14's walls (seen): the share of cells >= 0.5 up on every one with cells under it
        (its closed S-rectum 98.3 -> 99.3 %, worst cell 0.301 -> 0.318; its segment 0.362 ->
        0.501). Judged on held-out set 17 (BENCHMARKS.md): 11 of 13 walls meet every target
        against 10 of 13 at 0.3, the share up on 11, the worst cell up on 8 and down on one
        (a cut S-rectum's cloud, 0.300 -> 0.227): monotone in each node's worst cell, the
        optimisers are followed by steps that are not (rims put back into their planes,
        thinning rounds).
    untangle_goal : float
        Last, the free nodes of each patch of cells still below this move together
        (:func:`~thickwall.wall.untangle.untangle_patches`: folds that no single node's move
        undoes). 0.3: with the patches grown to every cell under 0.5 (held-out set 16's run at
        e174aad), the bent tube's wall to its lumen ended at 0.181 where the smaller patches
        under 0.3 reach 0.232 (0.212 with every goal at 0.3): a larger patch's joint optimum
        raises its worst cell less. Its smooth penalty can leave cells it did not aim at under
        0.5 (on the shared real rectum's 2 mm wall the columns under 0.5 rose 952 -> 1003
        through it), so where it moved nodes the two optimisers run once more after it.
    optimise_rounds : int
        Rounds of that at most.
    open_voxels : float
        The lumen gap kept open in thin sections is at least this many grid spacings
        (:func:`open_gap`); 0 keeps the gap asked. build's retry uses 2 where the wall misses.
    thin_rounds : int
        Rounds at most of thinning the wall where its cells still fold or cross
        (:func:`offset_geometric`); 0 never thins.
    thin_below : float
        A column of cells whose worst scaled Jacobian is under this, or whose inner side
        crosses the wall, is thinned (0.2: the least a wall should have).
    thin_factor : float
        Each round multiplies those nodes' depth by this (then the slope limit spreads it).
    thin_budget : float
        At most this share of the nodes may end over 10 % short of their target by thinning
        (a wall is asked to have 95 % of its nodes within 10 %).
    """

    across: float = 4.0
    quad_share: float = 0.5
    step_share: float = 0.2
    snap_rounds: int = 4
    relax_goal: float = 0.5
    relax_rounds: int = 10
    optimise_goal: float = 0.5
    untangle_goal: float = 0.3
    optimise_rounds: int = 8
    open_voxels: float = 0.0
    thin_rounds: int = 3
    thin_below: float = 0.2
    thin_factor: float = 0.8
    thin_budget: float = 0.05

    def __post_init__(self):
        if not (self.across >= 1 and 0 < self.quad_share <= 1 and 0 < self.step_share <= 1
                and self.snap_rounds >= 0 and self.open_voxels >= 0 and self.thin_rounds >= 0
                and 0 < self.thin_factor < 1 and 0 <= self.thin_budget <= 1):
            raise GeometryError(f"invalid geometric offset options {self}")


@dataclass(frozen=True)
class GeometricResult:
    """The inner surface, every level's nodes, and what it took.

    Attributes
    ----------
    inner : QuadSurface
    columns : (L + 1, n, 3) float array
        ``columns[l, k]``: column ``k`` at level ``l`` (0 outer, L inner).
    target : (n,) float array
        The target thickness at each outer node, after the thin-section cap (mm).
    report : dict
        JSON-ready: grid spacing, band and wall nodes, solver iterations, stalled
        streamlines, the inner nodes' distance from their level set, seconds.
    thinned : (n,) bool array, optional
        The nodes whose wall was thinned where its cells would fold (None: none).
    """

    inner: QuadSurface
    columns: np.ndarray
    target: np.ndarray
    report: dict
    thinned: np.ndarray | None = None


def grid_spacing(outer: QuadSurface, thickness, options: GeometricOptions | None = None) -> float:
    """The band grid's spacing (mm): at most ``quad_share`` of the quads' median edge and the median target over ``across``."""
    options = options or GeometricOptions()
    return min(options.quad_share * _median_edge(outer), float(np.median(thickness)) / options.across)


def open_gap(gap: float, h: float, voxels: float = 2.0) -> float:
    """The lumen gap kept open in thin sections on a grid of spacing ``h``: at least ``voxels`` spacings.

    A slit narrower than two voxels holds no grid node between its two inner surfaces: the
    harmonic field cannot tell them apart, and the streamlines of its two sides cross (the
    collapsed rectums of the hard-shape corpus, at 0.6 mm asked on a 0.75 mm grid: 58 inverted
    and 298 overlapping cells). The capped walls are then that much thinner, and more nodes are
    capped (those over slits between the gap asked and this one), so build uses it only as a
    retry, where the wall with the gap asked misses.
    """
    if gap < voxels * h:
        log.info("geometric offset: the lumen gap kept open in thin sections is %.2f mm (%g voxels), not %.2f",
                 voxels * h, voxels, gap)
    return max(float(gap), voxels * h)


def _rim_mask(quads: np.ndarray, n: int) -> np.ndarray:
    """(n,) bool: the nodes on the quads' boundary (cut rims)."""
    rim = np.zeros(n, bool)
    boundary = quad_boundary_edges(quads)
    if len(boundary):
        rim[boundary.ravel()] = True
    return rim


def _median_edge(outer: QuadSurface) -> float:
    p = outer.points[outer.quads]
    return float(np.median(np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2)))


def _snap(points: np.ndarray, field, level_at, h: float, rounds: int,
          planes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Move each streamline's end along its own last direction onto the inner surface.

    ``level_at(x) -> (G, grad G)`` is the inner surface's exact level function (zero on it,
    negative in the wall, in mm: ``phi - T`` for a wall of target ``T``, the lumen's signed
    distance for a segmented lumen). Newton steps along the unit gradient ``g`` of ``u`` at
    the end (the streamline's direction, so ends that crowd into a crease of the inner surface
    keep their order): ``s -= G / max(grad G . g, 0.3)``, each step at most ``h``. ``planes``
    (n, 3): unit normals of the cut planes the ends must stay in (zero rows for none); ``g``
    is then taken in the plane.

    Returns
    -------
    points : (n, 3) float array
    off : (n,) float array
        ``-G`` at the returned points (mm): how far short of the inner surface each end is.
    """
    g, _ = field.band.grid.interpolate(field.gradient, points)
    if planes is not None:
        g = g - np.einsum("nd,nd->n", g, planes)[:, None] * planes
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
    x = np.array(points, dtype=np.float64)
    value, gradient = level_at(x)
    for _ in range(rounds):
        # Only the ends not yet on the inner surface take another step (and another query).
        go = np.flatnonzero(np.abs(value) > SNAPPED)
        if len(go) == 0:
            break
        slope = np.maximum(np.einsum("nd,nd->n", gradient[go], g[go]), 0.3)
        x[go] += np.clip(-value[go] / slope, -h, h)[:, None] * g[go]
        value[go], gradient[go] = level_at(x[go])
    return x, -value


def _signed(find, normals: np.ndarray, triangles: np.ndarray, x: np.ndarray):
    """Signed distance (positive where the surface's normals point away: inside it) and its
    gradient at ``x`` (n, 3), by the exact closest points ``find``; also the feet's weights and triangles."""
    d, foot, tri, w = find(x)
    n = np.einsum("nk,nkd->nd", w, normals[triangles[tri]])
    sign = np.where(np.einsum("nd,nd->n", foot - x, n) >= 0, 1.0, -1.0)
    gradient = sign[:, None] * (x - foot) / np.maximum(d, 1e-12)[:, None]
    return sign * d, gradient, tri, w


def _rim_planes(outer: QuadSurface) -> np.ndarray:
    """Unit normal of the cut plane at each node of a planar cut rim, (n, 3); zero rows elsewhere.

    A rim is planar when its nodes lie in a plane to a tenth of the quads' median edge
    (a synthetic or an image-plane cut).
    """
    n = len(outer.points)
    planes = np.zeros((n, 3))
    rim = quad_boundary_edges(outer.quads)
    if len(rim) == 0:
        return planes
    label = connected_components(coo_matrix((np.ones(len(rim)), (rim[:, 0], rim[:, 1])), shape=(n, n)),
                                 directed=False)[1]
    nodes = np.unique(rim)
    edge = _median_edge(outer)
    for piece in np.unique(label[nodes]):
        members = nodes[label[nodes] == piece]
        if len(members) < 3:
            continue
        centre = outer.points[members].mean(axis=0)
        normal = np.linalg.svd(outer.points[members] - centre, full_matrices=False)[2][2]
        if np.abs((outer.points[members] - centre) @ normal).max() <= 0.1 * edge:
            planes[members] = normal
    return planes


def _resnap_rims(outer: QuadSurface, columns: np.ndarray, planes: np.ndarray, field, level_at, levels: np.ndarray,
                 h: float, rounds: int) -> np.ndarray:
    """The inner ends of planar-rim columns snapped onto the level set within their planes, layer nodes by
    their shares; guarded as :func:`_planar_rims`."""
    nodes = np.flatnonzero(np.any(planes != 0, axis=1))
    if len(nodes) == 0:
        return columns
    end, _ = _snap(columns[-1, nodes], field, level_at, h, rounds, planes[nodes])
    moved = columns.copy()
    moved[:, nodes] += levels[:, None, None] * (end - columns[-1, nodes])[None]
    return _guarded(columns, moved, nodes, outer.quads)


def _guarded(before: np.ndarray, columns: np.ndarray, nodes: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """``columns`` where ``nodes`` moved from ``before``, except the nodes of any cell that got worse and is
    then below ``rims.MIN_JACOBIAN``: those go back."""
    if len(nodes) == 0:
        return columns
    columns = columns.copy()
    touched = np.flatnonzero(np.isin(quads, nodes).any(axis=1))
    floor = np.minimum(_cell_jacobians(before, quads[touched]), MIN_JACOBIAN) - 1e-12
    for _ in range(4):
        spoilt = _cell_jacobians(columns, quads[touched]) < floor
        if not spoilt.any():
            break
        back = np.intersect1d(quads[touched[spoilt]], nodes)
        columns[:, back] = before[:, back]
    return columns


def _planar_rims(outer: QuadSurface, columns: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Every level's node of each column on a planar cut rim put back into its rim node's plane.

    The streamlines of a rim run along the cut face (no flux through it), but the band's
    grid resolves that face only to a voxel; a planar cut (``planes``, :func:`_rim_planes`)
    is kept exact where its cells allow (none may fall below ``rims.MIN_JACOBIAN`` by it).
    """
    nodes = np.flatnonzero(np.any(planes != 0, axis=1))
    if len(nodes) == 0:
        return columns
    moved = columns.copy()
    normal = planes[nodes]
    off = np.einsum("lkd,kd->lk", moved[1:, nodes] - outer.points[nodes][None], normal)
    moved[1:, nodes] -= off[:, :, None] * normal[None]
    # Guarded: the nodes of a cell that gets worse and is then below MIN_JACOBIAN go back.
    return _guarded(columns, moved, nodes, outer.quads)


def _cell_jacobians(columns: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Worst scaled Jacobian over the layers of each quad's column of cells: (m,) float array."""
    count, n = columns.shape[0] - 1, columns.shape[1]
    return scaled_jacobians(columns.reshape(-1, 3), column_cells(quads, n, count)).reshape(count, len(quads)).min(axis=0)


def _relax(outer: QuadSurface, columns: np.ndarray, levels: np.ndarray, snap, goal: float,
           rounds: int) -> tuple[np.ndarray, int]:
    """Tangential relaxation of the inner nodes of poor cells, on their level set.

    A node of a column of cells whose worst scaled Jacobian is under ``goal`` is offered
    half the way to its inner neighbours' centroid (a Laplacian step on the inner
    surface), put back on the level set by ``snap``; its layer nodes move with it by their levels' shares. The moves
    of a round stand together, except those of the nodes of a cell that got worse and is
    then under ``goal`` (cells above it may give a little).

    Returns
    -------
    columns : (L + 1, n, 3) float array
    moved : int
        Nodes moved.
    """
    quads = outer.quads
    n = len(outer.points)
    edges = outer.edges()
    degree = np.bincount(edges.ravel(), minlength=n).astype(float)
    moved = np.zeros(n, bool)
    columns = columns.copy()
    for _ in range(rounds):
        worst = _cell_jacobians(columns, quads)
        poor = worst < goal
        if not poor.any():
            break
        nodes = np.unique(quads[poor])
        inner = columns[-1]
        mean = np.zeros((n, 3))
        np.add.at(mean, edges[:, 0], inner[edges[:, 1]])
        np.add.at(mean, edges[:, 1], inner[edges[:, 0]])
        mean /= np.maximum(degree, 1)[:, None]
        proposal = snap(0.5 * (inner[nodes] + mean[nodes]))
        touched = np.flatnonzero(np.isin(quads, nodes).any(axis=1))
        floor = np.minimum(worst[touched], goal) - 1e-12
        keep = np.ones(len(nodes), bool)
        for _check in range(8):
            trial = columns.copy()
            trial[:, nodes[keep]] += levels[:, None, None] * (proposal[keep] - columns[-1][nodes[keep]])[None]
            # Cells may get worse only while they stay above the goal: the nodes of any
            # other cell that got worse go back.
            spoilt = _cell_jacobians(trial, quads[touched]) < floor
            if not spoilt.any():
                break
            keep &= ~np.isin(nodes, quads[touched[spoilt]])
        else:
            keep[:] = False
        if not keep.any():
            break
        columns = trial
        moved[nodes[keep]] = True
    return columns, int(moved.sum())


def _overlapping(outer: QuadSurface, inner_points: np.ndarray, h: float) -> np.ndarray:
    """(m,) bool: the quads whose inner side crosses another's or the outer surface (the wall's overlap check)."""
    inner = outer.with_points(inner_points, inner_normals(inner_points, outer.quads, outer.normals))
    out = np.zeros(len(outer.quads), bool)
    out[intersections(outer, inner, h)["overlapping_quads"]] = True
    return out


def _failing(outer: QuadSurface, columns: np.ndarray, h: float, below: float
             ) -> tuple[int, int, np.ndarray, np.ndarray, float]:
    """The quads whose column of cells is invalid (inverted, degenerate, its inner side crossing the
    wall) or has a scaled Jacobian under ``below``: ``(invalid count, count, (m,) bool mask, (m,) bool
    mask of the invalid ones, the worst cell's scaled Jacobian)``."""
    worst = _cell_jacobians(columns, outer.quads)
    invalid = (worst < DEGENERATE) | _overlapping(outer, columns[-1], h)
    failing = invalid | (worst < below)
    return int(invalid.sum()), int(failing.sum()), failing, invalid, float(worst.min(initial=1.0))


def _worse_regions(quads: np.ndarray, changed: np.ndarray, before: tuple, after: tuple) -> np.ndarray:
    """(n,) bool: the nodes of the regions a thinning round made invalid where they were not.

    A region is a piece of the ``changed`` nodes (those whose target the round lowered, joined
    through the quads); its quads are those with a node in it (a quad touches one region at
    most). It is worse when more of its quads are invalid after the round than before
    (:func:`_failing`'s masks ``before`` and ``after``); more poor ones are not worse: they may be
    poor for a higher worst cell, and the round's totals judge those.
    """
    worse = np.zeros(len(changed), bool)
    label, touched, region = masked_regions(quads, changed)
    if len(touched) == 0:
        return worse
    pieces, index = np.unique(region, return_inverse=True)
    bad = (np.bincount(index, after[3][touched], len(pieces)) > np.bincount(index, before[3][touched], len(pieces)))
    log.debug("thinning: %d of %d regions worse for it", int(bad.sum()), len(pieces))
    worse[changed] = np.isin(label[changed], pieces[bad])
    return worse




def _quads_of(quads: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Node -> quads incidence (CSR): the quads of node ``k`` are ``order[start[k]:start[k + 1]] // 4``."""
    flat = quads.ravel()
    order = np.argsort(flat, kind="stable")
    return order, np.searchsorted(flat[order], np.arange(n + 1))


def _poor_nodes(columns: np.ndarray, quads: np.ndarray, goal: float) -> np.ndarray:
    """The nodes of the quads whose column of cells has a scaled Jacobian under ``goal``."""
    return np.unique(quads[_cell_jacobians(columns, quads) < goal])


def _independent_sets(quads: np.ndarray, nodes: np.ndarray, n: int) -> list[np.ndarray]:
    """``nodes`` split greedily into sets of which no two share a quad: in their order, each node
    joins the first set that none of its quads' nodes is in yet (:func:`.kernels.greedy_sets`)."""
    nodes = np.asarray(nodes, dtype=np.int64)
    order, start = _quads_of(quads, n)
    label = greedy_sets(np.ascontiguousarray(quads, dtype=np.int64), nodes, n, order, start)
    return [nodes[label == s] for s in range(int(label.max(initial=-1)) + 1)]


def _own_quads(group: np.ndarray, order: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quads of each node of ``group`` one after another (:func:`_quads_of`'s incidence), the node
    each of them is listed for, and where each node's run begins (for ``np.minimum.reduceat``: every
    node has at least one quad)."""
    counts = start[group + 1] - start[group]
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    offsets = np.repeat(start[group] - first, counts)
    return order[offsets + np.arange(int(counts.sum()))] // 4, np.repeat(group, counts), first


def _rank(worst: np.ndarray, inverted: np.ndarray, worst_now: np.ndarray, inverted_now: np.ndarray) -> np.ndarray:
    """How good each node's trial move is, (k,) float: its worst cell, less 2 for each of its
    inverted cells (fewer inverted cells first, then the worst one), and ``-inf`` for a move that
    lowers the worst cell or inverts more cells than now (no move may do either)."""
    allowed = (inverted <= inverted_now) & (worst >= worst_now - 1e-12)
    return np.where(allowed, worst - 2.0 * inverted, -np.inf)


def _project(points: np.ndarray, level_at, h: float, rounds: int) -> np.ndarray:
    """Points moved onto the inner surface along the gradient of its own level function.

    ``level_at`` as :func:`_snap` takes it. Newton steps ``x -= G grad G / |grad G|^2`` of at
    most ``h``: the closest point of the level set where ``G`` is a distance. Unlike
    :func:`_snap`'s steps along the harmonic field's direction, these do not overshoot where
    that direction runs along the inner surface (at the tip of a slit), and they keep the order
    of points that face a convex part of it.
    """
    x = np.array(points, dtype=np.float64)
    for _ in range(rounds):
        value, gradient = level_at(x)
        go = np.abs(value) > SNAPPED
        if not go.any():
            break
        step = -value[go, None] * gradient[go] / np.maximum(np.einsum("nd,nd->n", gradient[go], gradient[go]),
                                                           1e-6)[:, None]
        length = np.linalg.norm(step, axis=1, keepdims=True)
        x[go] += step * np.minimum(1.0, h / np.maximum(length, 1e-300))
    return x


def _untangle(outer: QuadSurface, columns: np.ndarray, levels: np.ndarray, snap, project=None,
              rings: tuple[int, ...] = (1, 2, 4)) -> tuple[np.ndarray, int]:
    """Re-place the inner nodes of each cluster of inverted columns: Tutte's embedding or the ring's affine map.

    Where streamlines crowd into a crease of the inner surface (behind a tip or a ridge of the
    organ sharper than the wall), their ends come closer than the grid resolves and their
    order is lost: a cluster of inverted columns. Each cluster, grown by ``r`` rings of nodes,
    is given two proposals from the ring of columns around it:

    - Tutte's embedding: its inner nodes at the uniform-weight harmonic positions from the ring
      (each node the mean of its neighbours, which has no fold where the ring is convex in its
      plane), then snapped onto the level set by ``snap``; layer nodes move by their levels' shares;
    - the ring's affine map: the displacement ``inner - outer`` of the ring's columns fitted by
      least squares as ``A x + b`` and applied to the cluster's outer nodes, then moved onto the
      level set by ``project`` (:func:`_project`; ``snap`` if None), the layer nodes on the
      straight column by their levels. Where a flattened section's end (a U narrower than the
      wall) fans its columns into the tip of the slit that is its lumen, the harmonic positions
      of the inner nodes fall between the slit's two sides, and snapping them picks either side;
      the fan itself is a contraction towards the tip, an affine map (a held-out flattened
      S-rectum's 312 inverted columns: 151 after this at one ring where Tutte's embedding
      left them all).

    Rim nodes stay. A cluster takes the better proposal if its columns have fewer inverted cells
    than now, or as many and a higher worst one; all of them together must invert fewer cells
    than before, or as many and not lower the worst; ring counts ``rings`` are tried in turn.

    Returns
    -------
    columns : (L + 1, n, 3) float array
    moved : int
        Nodes moved.
    """
    project = project or snap
    quads = outer.quads
    n = len(outer.points)
    edges = outer.edges()
    rim = _rim_mask(quads, n)
    adjacency = edge_adjacency(edges, n)
    moved = np.zeros(n, bool)
    columns = columns.copy()
    worst = _cell_jacobians(columns, quads)
    for r in rings:
        if worst.min() > 0:
            break
        region = np.zeros(n, bool)
        region[quads[worst <= 0].ravel()] = True
        for _ in range(r):
            region |= (adjacency @ region) > 0
        region &= ~rim
        free = np.flatnonzero(region)
        index = np.full(n, -1)
        index[free] = np.arange(len(free))
        inner = columns[-1]
        # L_ff x_f = A_fb x_b: each free node the mean of its neighbours, the ring held.
        link = adjacency[free].tocoo()
        inside = index[link.col] >= 0
        m = len(free)
        laplacian = coo_matrix((np.concatenate([-link.data[inside], np.bincount(link.row, link.data, minlength=m)]),
                                (np.concatenate([link.row[inside], np.arange(m)]),
                                 np.concatenate([index[link.col[inside]], np.arange(m)]))), shape=(m, m)).tocsc()
        rhs = coo_matrix((link.data[~inside], (link.row[~inside], link.col[~inside])), shape=(m, n)).tocsr() @ inner
        # A piece with no node of the ring (a whole closed surface) has no embedding to take.
        pieces = connected_components(laplacian, directed=False)[1]
        count = pieces.max() + 1
        held = np.bincount(pieces, weights=np.bincount(link.row[~inside], minlength=m) > 0, minlength=count) > 0
        keep = held[pieces]
        if not keep.any():
            continue
        placed = np.array(inner[free])
        placed[keep] = splu(laplacian[keep][:, keep].tocsc()).solve(rhs[keep])
        tutte = columns.copy()
        tutte[:, free] += levels[:, None, None] * (snap(placed) - inner[free])[None]
        # The ring's affine map, piece by piece (4 ring columns at least to fit it).
        base = columns[0]
        shift = inner - base
        ring_piece, ring_node = pieces[link.row[~inside]], link.col[~inside]
        proposal = np.array(inner[free])
        fitted = np.zeros(count, bool)
        for p in np.flatnonzero(held):
            ring = np.unique(ring_node[ring_piece == p])
            if len(ring) < 4:
                continue
            affine = np.linalg.lstsq(np.column_stack([base[ring], np.ones(len(ring))]), shift[ring], rcond=None)[0]
            mine = pieces == p
            proposal[mine] = base[free[mine]] + np.column_stack([base[free[mine]], np.ones(mine.sum())]) @ affine
            fitted[p] = True
        mapped = columns.copy()
        ends = project(proposal)
        mapped[:, free] = base[free][None] + levels[:, None, None] * (ends - base[free])[None]
        # Each piece kept or not as a whole, by its columns' inverted cells, then their worst.
        touched = np.flatnonzero(region[quads].any(axis=1))
        owner = pieces[index[quads[touched]].max(axis=1)]

        def summary(values):
            least = np.full(count, np.inf)
            np.minimum.at(least, owner, values)
            return least, np.bincount(owner, values <= 0, minlength=count)

        def better(a, b):
            return (a[1] < b[1]) | ((a[1] == b[1]) & (a[0] > b[0] + 1e-9))

        now_summary = summary(worst[touched])
        tutte_summary = summary(_cell_jacobians(tutte, quads[touched]))
        mapped_summary = summary(_cell_jacobians(mapped, quads[touched]))
        by_map = held & fitted & better(mapped_summary, now_summary) & better(mapped_summary, tutte_summary)
        by_tutte = held & ~by_map & better(tutte_summary, now_summary)
        if not (by_map | by_tutte).any():
            continue
        kept = columns.copy()
        for chosen, trial in ((by_map, mapped), (by_tutte, tutte)):
            nodes = free[chosen[pieces]]
            kept[:, nodes] = trial[:, nodes]
        # pieces that share a quad (by a diagonal) were judged apart: together they must invert
        # fewer cells, or as many and not lower the worst
        now = _cell_jacobians(kept, quads)
        fewer, same = (now <= 0).sum() < (worst <= 0).sum(), (now <= 0).sum() == (worst <= 0).sum()
        if not (fewer or (same and now.min() >= worst.min() - 1e-12)):
            continue
        columns, worst = kept, now
        moved[free[(by_map | by_tutte)[pieces]]] = True
    return columns, int(moved.sum())


def _optimise(outer: QuadSurface, columns: np.ndarray, levels: np.ndarray, snap, goal: float,
              rounds: int) -> tuple[np.ndarray, int]:
    """Move inner nodes of poor cells along their level set to raise their worst cell.

    For each inner node of a column of cells whose worst scaled Jacobian is under ``goal``,
    24 moves in the level set's tangent plane (8 directions, 0.1, 0.25 and 0.5 of the
    node's mean inner edge) are tried with its layer nodes moving by their levels' shares;
    the best move (:func:`_rank`: fewer of the node's own cells inverted, then a higher worst
    one; never more inverted, never a lower worst) is snapped back onto the level set and kept if
    it still is better. Nodes that share no quad move together (greedy
    independent sets), so each round can only raise every node's worst cell: a local,
    monotone optimisation of the minimum, as Knupp's for hexahedra.

    Returns
    -------
    columns : (L + 1, n, 3) float array
    moved : int
        Nodes moved.
    """
    quads = outer.quads
    n = len(outer.points)
    count = columns.shape[0] - 1
    order, start = _quads_of(quads, n)
    edges = outer.edges()
    moved = np.zeros(n, bool)
    columns = columns.copy()
    angles = np.arange(8) * np.pi / 4
    steps = np.array([0.1, 0.25, 0.5])
    for _ in range(rounds):
        poor = _poor_nodes(columns, quads, goal)
        if len(poor) == 0:
            break
        improved = False
        for group in _independent_sets(quads, poor, n):
            inner = columns[-1]
            length = np.linalg.norm(inner[edges[:, 0]] - inner[edges[:, 1]], axis=1)
            mean_edge = np.bincount(edges.ravel(), np.repeat(length, 2), minlength=n) \
                / np.maximum(np.bincount(edges.ravel(), minlength=n), 1)
            # The group's own quads (each holds one of the group's nodes) and the node it holds.
            own, holder, first = _own_quads(group, order, start)
            normal = columns[-1][group] - columns[-2][group]
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
            helper = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
            e1 = np.cross(normal, helper)
            e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
            e2 = np.cross(normal, e1)
            at = np.full(n, -1)
            at[group] = np.arange(len(group))
            cells = column_cells(quads[own], n, count)
            # the group's node of each cell moves at every level by that level's share
            corner = np.argmax(quads[own] == holder[:, None], axis=1)
            weights = np.zeros((count, len(own), 8))
            for level in range(count):
                weights[level, np.arange(len(own)), corner] = levels[level + 1]
                weights[level, np.arange(len(own)), corner + 4] = levels[level]
            owner = np.tile(at[holder], count)

            def score(shifts):
                # (T, k, 3) trial moves -> each node's worst cell and its inverted cells, (T, k) each
                sj = trial_jacobians(columns.reshape(-1, 3), cells, weights.reshape(-1, 8), owner,
                                     shifts).reshape(len(shifts), count, len(own))
                return (np.minimum.reduceat(sj.min(axis=1), first, axis=1),
                        np.add.reduceat((sj <= 0).sum(axis=1), first, axis=1))

            worst, inverted = (a[0] for a in score(np.zeros((1, len(group), 3))))
            base = _rank(worst, inverted, worst, inverted)
            best = base.copy()
            choice = np.zeros((len(group), 3))
            shifts = np.array([(step * mean_edge[group])[:, None] * (np.cos(angle) * e1 + np.sin(angle) * e2)
                               for step in steps for angle in angles])
            for shift, trial_worst, trial_inverted in zip(shifts, *score(shifts)):
                value = _rank(trial_worst, trial_inverted, worst, inverted)
                better = value > best + 1e-9
                best[better], choice[better] = value[better], shift[better]
            go = np.flatnonzero(best > base + 1e-9)
            if len(go) == 0:
                continue
            landed = snap(columns[-1][group[go]] + choice[go])
            shift = np.zeros((len(group), 3))
            shift[go] = landed - columns[-1][group[go]]
            after = _rank(*(a[0] for a in score(shift[None])), worst, inverted)
            keep = after > base + 1e-9
            shift[~keep] = 0.0
            columns[:, group] += levels[:, None, None] * shift[None]
            moved[group[keep]] = True
            improved |= bool(keep.any())
        if not improved:
            break
    return columns, int(moved.sum())


#: Unit directions of the trial moves of a layer node inside the wall (axes and cube diagonals).
_MOVES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, -1, 1], [-1, 1, 1], [1, 1, -1]], float)
_MOVES = np.concatenate([_MOVES, -_MOVES]) / np.linalg.norm(np.concatenate([_MOVES, -_MOVES]), axis=1,
                                                               keepdims=True)


def _optimise_layers(outer: QuadSurface, columns: np.ndarray, goal: float, rounds: int) -> tuple[np.ndarray, int]:
    """Move the layer nodes (between the outer and inner sides) of poor cells to raise their worst cell.

    The outer and inner nodes stay where they are (on the organ and on the inner surface);
    a layer node bounds the cells of two layers only, and nothing asks it to lie on a level
    set but the layer fractions, which small moves barely change. For each layer node of a
    column of cells whose worst scaled Jacobian is under ``goal``, 42 moves (14 directions,
    0.05, 0.15 and 0.3 of the node's mean edge in its level) are tried; the one that raises the
    worst of its own cells (the two layers it bounds) most, or inverts fewer of them without
    lowering the worst (:func:`_rank`), is kept. Nodes of one level that share no quad move
    together; rim nodes stay. Like :func:`_optimise`, a monotone optimisation of the minimum: no cell of a
    moved node gets worse than that node's worst was, and no moved node has more inverted cells.

    Returns
    -------
    columns : (L + 1, n, 3) float array
    moved : int
        Layer nodes moved.
    """
    count = columns.shape[0] - 1
    if count < 2:
        return columns, 0
    quads = outer.quads
    n = len(outer.points)
    order, start = _quads_of(quads, n)
    edges = outer.edges()
    rim = _rim_mask(quads, n)
    columns = columns.copy()
    moved = 0
    steps = np.array([0.05, 0.15, 0.3])
    for _ in range(rounds):
        candidates = _poor_nodes(columns, quads, goal)
        candidates = candidates[~rim[candidates]]
        if len(candidates) == 0:
            break
        improved = False
        for level in range(1, count):
            for group in _independent_sets(quads, candidates, n):
                own, holder, first = _own_quads(group, order, start)
                at = np.full(n, -1)
                at[group] = np.arange(len(group))
                cells = np.concatenate([np.concatenate([quads[own] + (l + 1) * n, quads[own] + l * n], axis=1)
                                        for l in (level - 1, level)])
                points = columns[level]
                length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
                mean_edge = np.bincount(edges.ravel(), np.repeat(length, 2), minlength=n) \
                    / np.maximum(np.bincount(edges.ravel(), minlength=n), 1)
                # the group's node is corner 0-3 (level l + 1) of its cells in the layer outside it,
                # corner 4-7 (level l) of those in the layer inside it
                corner = np.argmax(quads[own] == holder[:, None], axis=1)
                half = len(own)
                weights = np.zeros((2, half, 8))
                weights[0, np.arange(half), corner] = 1.0
                weights[1, np.arange(half), corner + 4] = 1.0
                owner = np.tile(at[holder], 2)

                def score(shifts):
                    # (T, k, 3) trial moves -> each node's worst cell and its inverted cells, (T, k) each
                    sj = trial_jacobians(columns.reshape(-1, 3), cells, weights.reshape(-1, 8), owner, shifts)
                    # the cells of the two layers, each a run per node in the group's order
                    out = np.minimum(np.minimum.reduceat(sj[:, :half], first, axis=1),
                                     np.minimum.reduceat(sj[:, half:], first, axis=1))
                    return out, (np.add.reduceat(sj[:, :half] <= 0, first, axis=1, dtype=np.int64)
                                 + np.add.reduceat(sj[:, half:] <= 0, first, axis=1, dtype=np.int64))

                here = columns[level, group].copy()
                worst, inverted = (a[0] for a in score(np.zeros((1, len(group), 3))))
                base = _rank(worst, inverted, worst, inverted)
                best, choice = base.copy(), np.zeros((len(group), 3))
                shifts = np.array([(step * mean_edge[group])[:, None] * direction[None]
                                   for step in steps for direction in _MOVES])
                for shift, trial_worst, trial_inverted in zip(shifts, *score(shifts)):
                    value = _rank(trial_worst, trial_inverted, worst, inverted)
                    better = value > best + 1e-9
                    best[better], choice[better] = value[better], shift[better]
                go = best > base + 1e-9
                if go.any():
                    columns[level, group[go]] = here[go] + choice[go]
                    moved += int(go.sum())
                    improved = True
        if not improved:
            break
    return columns, moved


def _columns(outer: QuadSurface, field, levels: np.ndarray, level_at, depth: np.ndarray, h: float,
             options: GeometricOptions):
    """Streamlines from the outer nodes to the inner surface, snapped onto it, rims kept, relaxed.

    ``level_at`` as :func:`_snap` takes it; ``depth`` (n,) the depth of a straight column
    where a streamline stalls. Returns the columns (L + 1, n, 3), the inner QuadSurface and
    the report's entries (stalled, relaxed and optimised nodes, the ends' distance from the
    inner surface).
    """
    columns, stalled = trace(field, outer.points, levels, options.step_share * h)
    if stalled.any():
        # A streamline that left the band or stopped (it should not): kept as far as it went,
        # then straight on to the inner surface.
        columns[:, stalled] = _finish_stalled(columns[:, stalled], outer.normals[stalled], levels, level_at,
                                              depth[stalled], h, options.snap_rounds)
        log.warning("geometric offset: %d streamlines left the field's band; straight on from where they stopped",
                    stalled.sum())
    # A streamline along a cut face may drift off it by the grid's resolution of that face:
    # back into a planar cut's plane, then onto the inner surface, twice.
    planes = _rim_planes(outer)
    for _ in range(2):
        columns = _planar_rims(outer, columns, planes)
        columns[-1], off = _snap(columns[-1], field, level_at, h, options.snap_rounds, planes)

    def snap(points):
        return _snap(points, field, level_at, h, options.snap_rounds)[0]

    def project(points):
        return _project(points, level_at, h, 3 * options.snap_rounds)

    columns, untangled = _untangle(outer, columns, levels, snap, project)
    columns, relaxed = _relax(outer, columns, levels, snap, options.relax_goal, options.relax_rounds)
    columns, optimised = _optimise(outer, columns, levels, snap, options.optimise_goal, options.optimise_rounds)
    columns, layered = _optimise_layers(outer, columns, options.optimise_goal, options.optimise_rounds)
    if layered:
        # the inner nodes again, now that the layer nodes have given them room
        columns, more = _optimise(outer, columns, levels, snap, options.optimise_goal, options.optimise_rounds)
        optimised += more
    columns, untangled_patches = untangle_patches(columns, outer.quads, snap, options.untangle_goal,
                                                   fixed=_rim_mask(outer.quads, len(outer.points)),
                                                   overlaps=lambda c: _overlapping(outer, c[-1], h))
    if untangled_patches:
        # its penalty is smooth, not monotone in any node's worst cell: the monotone ones again
        columns, more = _optimise(outer, columns, levels, snap, options.optimise_goal, options.optimise_rounds)
        columns, more_layered = _optimise_layers(outer, columns, options.optimise_goal, options.optimise_rounds)
        optimised, layered = optimised + more, layered + more_layered
    columns = _planar_rims(outer, columns, planes)
    # The optimisers' snaps do not keep a rim's ends in its plane; put back into it, they are
    # off their level set by as much: onto it again, within the plane.
    columns = _resnap_rims(outer, columns, planes, field, level_at, levels, h, options.snap_rounds)
    inner = outer.with_points(columns[-1], inner_normals(columns[-1], outer.quads, outer.normals))
    stats = {"stalled_streamlines": int(stalled.sum()), "untangled_nodes": untangled, "relaxed_nodes": relaxed, "optimised_nodes": optimised,
             "optimised_layer_nodes": layered, "patch_untangled_nodes": untangled_patches,
             "level_error_mm": {"max": float(np.abs(off).max()), "rms": float(np.sqrt(np.mean(off ** 2)))}}
    return columns, inner, stats


def _finish_stalled(columns: np.ndarray, normals: np.ndarray, levels: np.ndarray, level_at, depth: np.ndarray,
                    h: float, rounds: int) -> np.ndarray:
    """Columns whose streamlines stopped short, finished straight onto the inner surface.

    ``columns`` (L + 1, k, 3) as :func:`~thickwall.wall.field.trace` left them: the levels
    reached, then the point where the streamline stopped, repeated. From the last level
    reached, the column goes on along the chord from its outer node to where it stopped (the
    inward normal if it did not move) and ends where ``level_at`` (the inner surface's exact
    level function, grid-free) is zero, found by Newton steps of at most ``h`` along that
    line, starting ``depth`` along it if the stop is too close to the outer node to say;
    the levels not reached are spread along it by their fractions. A streamline that wandered
    on from its last level farther than the rest of its column could be long (twice the
    remaining share of ``depth``, and two steps of ``h``: one that slid along a slit thinner
    than the grid, say) counts as stopped at that level: its chord is the one to that level,
    and it starts the rest of ``depth`` beyond it.
    """
    columns = np.array(columns, dtype=np.float64)
    start, stop = columns[0], columns[-1].copy()
    # The last level each column reached: the last point before the repeated stop.
    moved = np.linalg.norm(np.diff(columns, axis=0), axis=2) > 1e-12          # (L, k)
    reached = np.where(moved.any(axis=0), levels.size - 2 - np.argmax(moved[::-1], axis=0), 0)
    last = columns[reached, np.arange(columns.shape[1])]
    rest = (1.0 - levels[reached]) * depth
    wandered = np.linalg.norm(stop - last, axis=1) > 2 * rest + 2 * h
    stop[wandered] = last[wandered]
    chord = stop - start
    length = np.linalg.norm(chord, axis=1)
    along = length > 0.1 * h
    direction = np.where(along[:, None], chord / np.maximum(length, 1e-300)[:, None], -normals)
    x = np.where(along[:, None], stop, start + depth[:, None] * direction)
    x[wandered & along] += rest[wandered & along, None] * direction[wandered & along]
    for _ in range(2 * rounds + 1):
        value, gradient = level_at(x)
        slope = np.maximum(np.einsum("nd,nd->n", gradient, direction), 0.3)
        x = x + np.clip(-value / slope, -h, h)[:, None] * direction
    for j in range(columns.shape[1]):
        r = int(reached[j])
        base, a = columns[r, j], levels[r]
        t = (levels[r + 1:] - a) / max(1.0 - a, 1e-12)
        columns[r + 1:, j] = base + t[:, None] * (x[j] - base)
    return columns


def column_lengths(columns: np.ndarray) -> np.ndarray:
    """Length of each column through its level nodes, (n,) mm: the wall's measured thickness."""
    return np.linalg.norm(np.diff(columns, axis=0), axis=2).sum(axis=0)


def offset_to_lumen(outer: QuadSurface, reference: TriangleSurface, lumen: TriangleSurface, levels: np.ndarray,
                    min_thickness: float = 0.5, options: GeometricOptions | None = None) -> GeometricResult:
    """The wall between the outer surface and a segmented lumen: its inner side on the lumen.

    The same fields as :func:`offset_geometric`, with the inner boundary the lumen itself:
    ``psi``, the signed distance to ``lumen`` (positive inside it), on the band's nodes; the
    wall is ``phi > 0`` and ``G = min(psi, phi - min_thickness) < 0``, so that where the
    lumen lies outside the organ, on its surface or closer to it than ``min_thickness`` (real
    lumens cross their outer sides at a few per cent of their vertices), the inner side keeps
    ``min_thickness`` from the outer one. Columns along the harmonic field's streamlines,
    each end moved onto ``G = 0`` exactly. The measured thickness, returned as ``target``, is
    the depth of each column's inner end: its distance to the outer surface, the quantity that
    ``-t`` prescribes to :func:`offset_geometric` (so a thickness map of these values rebuilds
    the same inner side) and that every wall's achieved thickness measures. Where columns bend
    (edges sharper than the wall) a column is longer than that depth; its length through its
    level nodes (:func:`column_lengths`) goes into ``report["column_length_mm"]``.

    Parameters
    ----------
    outer : QuadSurface
    reference : TriangleSurface
        A fine triangulation of the outer surface.
    lumen : TriangleSurface
        The wall's inner side, outward-oriented (normals out of the lumen, into the wall);
        open where the organ is cut.
    levels : (L + 1,) float array
    min_thickness : float
        Thinnest wall kept where the lumen comes too close (mm, > 0).
    options : GeometricOptions, optional

    Returns
    -------
    GeometricResult
        ``report`` adds ``min_thickness_nodes`` (inner nodes held at ``min_thickness``).
    """
    options = options or GeometricOptions()
    if not min_thickness > 0:
        raise GeometryError(f"the minimum wall thickness must be positive, got {min_thickness}")
    t0 = time.perf_counter()
    levels = np.asarray(levels, dtype=np.float64)
    lumen_find = closest_point_finder(lumen.points, lumen.triangles, weights=True)
    lumen_normals = vertex_normals(lumen.points, lumen.triangles)
    depth = np.maximum(lumen_find(outer.points)[0], min_thickness)
    typical = float(np.median(depth))
    h = grid_spacing(outer, typical, options)
    # Outer nodes far past the lumen's cut ends would make the band as deep as the organ.
    reach = min(float(depth.max()), 3.0 * float(np.percentile(depth, 95)))
    band = distance_band(reference, outer.points, h, inside=reach + 2 * h, outside=2 * h)
    star = star_closest_finder(lumen.points, lumen.triangles)
    dist, foot, tri, w = star(band.grid.positions())
    n = np.einsum("nk,nkd->nd", w, lumen_normals[lumen.triangles[tri]])
    psi = np.where(np.einsum("nd,nd->n", foot - band.grid.positions(), n) >= 0, dist, -dist)
    level = np.minimum(psi, band.phi - min_thickness)
    t1 = time.perf_counter()
    field = harmonic_field(band, np.full(band.grid.size, typical), level=level)
    t2 = time.perf_counter()
    find = closest_point_finder(reference.points, reference.triangles, weights=True)
    normals = vertex_normals(reference.points, reference.triangles)

    def level_at(x):
        phi, grad_phi = _signed(find, normals, reference.triangles, x)[:2]
        psi, grad_psi = _signed(lumen_find, lumen_normals, lumen.triangles, x)[:2]
        floor = phi - min_thickness < psi
        return np.where(floor, phi - min_thickness, psi), np.where(floor[:, None], grad_phi, grad_psi)

    columns, inner, stats = _columns(outer, field, levels, level_at, depth, h, options)
    phi_inner = _signed(find, normals, reference.triangles, columns[-1])[0]
    held = phi_inner < min_thickness + 1e-3
    if held.any():
        where = columns[-1][held].mean(axis=0)
        log.warning("the lumen lies outside the organ, on it or within %g mm of its outer side at %d nodes "
                    "(%.1f %%), around (%s) mm: the wall is kept %g mm thick there", min_thickness, held.sum(),
                    100 * held.mean(), ", ".join(f"{c:.1f}" for c in where), min_thickness)
    thickness = np.maximum(phi_inner, 0.0)
    lengths = column_lengths(columns)
    t3 = time.perf_counter()
    report = {"grid_mm": h, "band_nodes": band.grid.size, "wall_nodes": int(field.domain.sum()),
              "solver_iterations": field.iterations, "solver_residual": field.residual, **stats,
              "min_thickness_mm": float(min_thickness), "min_thickness_nodes": int(held.sum()),
              "column_length_mm": {"min": float(lengths.min()), "median": float(np.median(lengths)),
                                   "max": float(lengths.max())},
              "seconds": {"distance": t1 - t0, "harmonic": t2 - t1, "streamlines": t3 - t2},
              "options": asdict(options)}
    log.info("wall to the lumen: grid %.2f mm, %d band nodes (%d in the wall), thickness %.2f to %.2f mm",
             h, band.grid.size, report["wall_nodes"], thickness.min(), thickness.max())
    return GeometricResult(inner, columns, thickness, report)


def offset_geometric(outer: QuadSurface, reference: TriangleSurface, thickness: np.ndarray, levels: np.ndarray,
                     options: GeometricOptions | None = None, gap: float | None = None,
                     slope: float = DEFAULT_SLOPE) -> GeometricResult:
    """Inner surface and layer nodes of the wall, from the distance and harmonic fields.

    Parameters
    ----------
    outer : QuadSurface
        Outward-oriented; open at cut ends.
    reference : TriangleSurface
        A fine triangulation of the same surface (the distance is measured to it).
    thickness : (n,) float array
        Target thickness at each outer node (mm).
    levels : (L + 1,) float array
        Cumulative layer fractions, 0 to 1.
    options : GeometricOptions, optional
    gap : float, optional
        Smallest lumen kept open (mm). Where the steepest ascent of the distance from
        under a node ends less than ``T + gap / 2`` deep (a section thinner than two walls,
        however it is seen: :func:`~thickwall.wall.field.ascent_values`), the node's target
        is that depth less half the gap, then limited to ``slope`` mm per mm along the
        surface. None: no such cap.
    slope : float
        The targets' rise limit (mm per mm): of the cap along the surface, and of ``T`` through
        the organ (between the band's nodes).

    Returns
    -------
    GeometricResult
    """
    options = options or GeometricOptions()
    t0 = time.perf_counter()
    thickness = np.asarray(thickness, dtype=np.float64)
    given = thickness
    levels = np.asarray(levels, dtype=np.float64)
    h = grid_spacing(outer, thickness, options)
    if gap is not None and options.open_voxels > 0:
        gap = open_gap(gap, h, options.open_voxels)
    # The target at the reference's vertices, from the 4 nearest outer nodes (inverse distance).
    tree = cKDTree(outer.points)
    dist, near = tree.query(reference.points, k=min(4, len(outer.points)), workers=-1)
    dist, near = np.atleast_2d(dist.T).T, np.atleast_2d(near.T).T
    w = 1.0 / np.maximum(dist, 1e-9) ** 2
    # Deep enough that an ascent ending at the band's inner edge is never taken for a thin
    # section (``thin`` below: an ascent under ``T + gap / 2 + h``), with half a voxel to spare:
    # with a grid finer than half the gap, ``2 h`` alone is not.
    reach = float(thickness.max()) + max(2 * h, 0.5 * (gap or 0.0) + 1.5 * h)
    band = distance_band(reference, outer.points, h, inside=reach, outside=2 * h)
    sections = 0
    if gap is not None:
        ascent = ascent_values(band)
        grid = band.grid
        probe = np.rint((outer.points - 0.5 * h * outer.normals - grid.origin) / h).astype(np.int64)
        node = grid.find(grid.linear(probe))
        depth = np.where(node >= 0, ascent[np.maximum(node, 0)], np.inf)
        floor = 0.05 * float(thickness.max())
        capped = np.minimum(thickness, np.maximum(depth - gap / 2, floor))
        sections = int(np.sum(capped < thickness * (1 - 1e-9)))
        if sections:
            thickness = gradient_limited(capped, outer.points, outer.quads, slope)
            log.info("geometric offset: %d nodes over sections thinner than two walls, capped down to %.2f mm",
                     sections, thickness.min())
    t1 = time.perf_counter()
    find = closest_point_finder(reference.points, reference.triangles, weights=True)
    normals = vertex_normals(reference.points, reference.triangles)

    def solve(thickness):
        # The target at the reference's vertices and the band's nodes, the field, the columns.
        vertex_target = np.einsum("nk,nk->n", w, thickness[near]) / w.sum(axis=1)
        target = np.einsum("nk,nk->n", band.weights, vertex_target[reference.triangles[band.triangle]])
        # Each node's target is its foot's, which jumps across a medial surface whose two sides'
        # targets differ: limited to rise at most ``slope`` per mm through the organ, it is continuous.
        target = slope_limited(band, target, slope)
        thin = None if gap is None else ascent < target + 0.5 * gap + h   # nodes in sections capped by their depth
        field = harmonic_field(band, target, thin=thin, gap=gap or 0.0)
        stacked = np.stack([target, np.ones_like(target)], axis=1)

        def band_target(x, otherwise):
            # the band's (continuous) target interpolated at x; ``otherwise`` where no band node is near
            local = band.grid.interpolate(stacked, x)[0]
            return np.where(local[:, 1] > 0.5, local[:, 0], otherwise)

        def level_at(x):
            phi, gradient, tri, wt = _signed(find, normals, reference.triangles, x)
            return phi - band_target(x, np.einsum("nk,nk->n", wt, vertex_target[reference.triangles[tri]])), gradient

        columns, inner, stats = _columns(outer, field, levels, level_at, thickness, h, options)
        # Only the field's summary outlives the solve: the thinning rounds keep the wall they may
        # fall back to while they solve again, and two fields kept beside the one being solved
        # were the memory peak of a 1 mm wall (the shared real rectum's: 2.9 M band nodes).
        solved = {"wall_nodes": int(field.domain.sum()), "solver_iterations": field.iterations,
                  "solver_residual": field.residual}
        return solved, band_target, columns, inner, stats

    solved, band_target, columns, inner, stats = solve(thickness)
    planned = band_target
    t2 = time.perf_counter()
    # Where cells still fold or cross (a focus of the outer surface's normals shallower than
    # the wall, or a crease finer than the grid), the wall is thinned there, and spread by the
    # slope limit: a thinner wall's columns end before that focus. Each round must leave fewer
    # such cells. The thinned nodes keep their target: they count as short of it. Nodes over a
    # section thinner than two walls are not thinned (keeping the gap open, build's retry, mends
    # those at their thickness), and no more than ``thin_budget`` of the nodes end over 10 %
    # thinner: a wall that needs more is not the one asked for, and build's retries follow.
    built = thickness
    held = thickness < given * (1 - 1e-9)
    score = _failing(outer, columns, h, options.thin_below)
    for round_ in range(options.thin_rounds):
        bad = score[2]
        if not bad.any():
            break
        nodes = np.unique(outer.quads[bad])
        nodes = nodes[~held[nodes]]
        if len(nodes) == 0:
            break
        lowered = built.copy()
        lowered[nodes] *= options.thin_factor
        lowered = gradient_limited(lowered, outer.points, outer.quads, slope)
        short = float(np.mean(lowered < 0.9 * thickness))
        if short > options.thin_budget:
            log.warning("geometric offset: %d columns of cells fold or cross; thinning them would leave %.1f %% of "
                        "the nodes over 10 %% short of their target (at most %.1f %%): not thinned",
                        int(bad.sum()), 100 * short, 100 * options.thin_budget)
            break
        again = solve(lowered)
        after = _failing(outer, again[2], h, options.thin_below)
        if after[:2] >= score[:2]:
            # Thinning a site can fold its cells where they were only poor: of a round that is
            # worse as a whole, the regions it left with more invalid columns keep their depths
            # from before it, and the rest is solved again; kept if it leaves fewer invalid
            # columns, or as many, fewer failing ones and no lower a worst cell. (A round better
            # as a whole is kept whole: a region worse after one round may be mended by the next.)
            changed = np.abs(lowered - built) > 1e-9 * built
            worse = _worse_regions(outer.quads, changed, score, after)
            if worse.any() and not worse[changed].all():
                rest = np.where(worse, built, lowered)
                rescued = solve(rest)
                scored = _failing(outer, rescued[2], h, options.thin_below)
                if scored[0] < score[0] or (scored[0] == score[0] and scored[1] < score[1] and scored[4] >= score[4]):
                    log.info("geometric offset: thinned again without the %d nodes whose regions it folded more",
                             int(worse.sum()))
                    lowered, again, after = rest, rescued, scored
        log.warning("geometric offset: %d columns of cells fold or cross (%d invalid); thinned at %d nodes (down to "
                    "%.2f mm), %d are left (%d invalid)", score[1], score[0], int(np.sum(lowered < built * (1 - 1e-9))),
                    lowered.min(), after[1], after[0])
        if after[:2] >= score[:2]:
            break
        built, score = lowered, after
        solved, band_target, columns, inner, stats = again
    thinned = built < thickness * (1 - 1e-9)
    # Each node's target is its inner node's, where the (limited) target may be lower than its own.
    asked = np.asarray(thickness, dtype=np.float64)
    thickness = np.minimum(thickness, planned(columns[-1], np.inf))
    sections = max(sections, int(np.sum(thickness < asked * (1 - 1e-6))))
    t3 = time.perf_counter()
    report = {"grid_mm": h, "gap_mm": gap, "band_nodes": band.grid.size, **solved,
              "thin_section_nodes": sections, "thinned_nodes": int(thinned.sum()),
              "thinned_to_mm": float(built[thinned].min()) if thinned.any() else None, **stats,
              "seconds": {"distance": t1 - t0, "wall": t2 - t1, "thinning": t3 - t2},
              "options": asdict(options)}
    log.info("geometric offset: grid %.2f mm, %d band nodes (%d in the wall), %d solver iterations, "
             "inner nodes within %.2g mm of their level set", h, band.grid.size, report["wall_nodes"],
             solved["solver_iterations"], report["level_error_mm"]["max"])
    return GeometricResult(inner, columns, thickness, report, thinned)
