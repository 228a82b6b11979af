"""The paper's second method: a discrete offset grown by a mass-spring system.

One particle per outer node starts just inside the outer surface and is driven
inwards until the forces balance (the paper's Section 4; unit masses, scaled up
where the lattice is stiffened):

* lattice springs (Hooke) along every quad edge and both diagonals, with rest
  lengths *calibrated from the outer surface's curvature*: an edge of length
  ``l`` and normal curvature ``k`` has length ``l (1 - s k)`` on the parallel
  surface at depth ``s``; the rest length follows the particles' depth as they
  grow, is floored at ``min_ratio * l`` where the curvature radius is below the
  thickness, and is ``pretension`` shorter so the membrane stays taut (a taut
  lattice does not buckle or fold);
* a spring of rest length ``t`` to the particle's own outer point ``S(u, v)``;
* a spring of rest length ``t`` to its orthogonal projection on the outer
  surface (nearest dense sample, then its tangent plane), which is what makes the
  wall thickness right;
* an external force along the particle's column direction, proportional to the depth
  still missing (it vanishes at the target, so it biases nothing);
* Kelvin-Voigt dampers on every spring, and a drag proportional to the mass;
* a weak spring keeping each column (outer node -> particle) near its direction;
* contact springs between particles that come from distant parts of the outer
  surface (the two sides of a sharp edge, or of a narrow lumen) and come closer than
  ``contact`` times the quad size (or a fifth of the thickness if that is larger); they
  may not come closer than half that: the paper's open problem of global intersections.

The column directions are the outer normals, except over convex edges sharper than the
wall (curvature radius below ``t``): there the normals would meet at the edge's centre of
curvature, above the wall, where the inner quads collapse and the guard holds the
particles short of the wall (measured on the S-bent rectum: 6 % of the nodes 10-38 %
thin, all on its 4.3 mm edges, each held by a cell at the guard's Jacobian). So the
normal field is smoothed there until it converges no faster than to a focus at depth
``t / focus`` (:func:`column_directions`; ``focus`` 0.5 keeps the inner quads at least
half as wide as the outer ones): the columns lean towards the crease of the inner level
set, which is at depth ``t``, and reach it with unfolded cells. The lattice's rest lengths
follow the columns' convergence. Reaching the crease narrows those cells' inner faces, and
on unstructured (remeshed) quads the guard then held 6 % of the S-bent rectum's wall 10-40 %
short; there, the cells whose straight columns end on less than ``crease_ratio`` of their
outer area (:func:`.common.crease_cells`) are guarded at ``crease_jacobian`` (0.25) instead of
``min_jacobian`` (0.32), which brings its remeshed walls from 93.7-95.4 % to 96.0-97.6 % within
10 % of d and leaves walls without such edges as they were. B-spline grids, whose rows
follow the edges, reach the crease without it and keep ``min_jacobian`` everywhere.

Integration is symplectic Euler with a time step below the Gershgorin bound of the
mass-scaled stiffness and damping matrices. Every step is guarded: a particle whose
move would fold a cell, judged by oriented angles (the paper's Figure 5) and by the
corner Jacobians of the full-wall hexahedron, or bring it closer than half the contact
distance to a particle of a distant part of the wall, first tries half the move and is
otherwise held where it is; the cells around held particles are checked again until
none folds (holding a particle back can fold its neighbour's cell). Every ``check_every`` steps the lattice stiffness at the
held particles is raised by ``stiffening``, spread over the 2-neighbourhood with
factor ``q**e`` and capped at ``max_stiffening`` (the paper's correction; the rest lengths
stay as calibrated unless ``tightening`` shortens them too); stiffened
particles get a proportional mass, so the stable time step does not shrink and the
equilibrium is unchanged. The run stops when the wall has settled: 99 % of the
particles moved less than ``tolerance`` times the thickness over ``check_every``
steps (and the largest move less than ten times that).

The steps themselves run in compiled loops (:mod:`thickwall.wall.offset.kernels`). Each
particle's nearest dense sample is followed by a walk downhill on the samples'
neighbour graph every step; every ``projection_every`` steps a global search (the
nearest of every 4th sample, then the walk) catches particles near the medial axis,
whose nearest sample can jump to another branch of the surface. Contact
candidates are kept in a Verlet list: all pairs within the contact distance plus a
margin, searched again once some particle has moved half the margin, so no contact is
missed between searches.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ...errors import GeometryError
from ...mesh import QuadSurface
from ...mesh.geometry import query_workers
from ...mesh.topology import row_keys, unique_edges
from ..quality import scaled_jacobians
from . import kernels
from .common import column_directions, crease_cells, inner_normals, quad_normals, quads_keep_orientation

log = logging.getLogger(__name__)

__all__ = ["MSSOptions", "MSSReport", "offset_mss", "lattice_springs", "column_directions", "crease_cells"]


@dataclass(frozen=True)
class MSSOptions:
    """Parameters of the mass-spring offset; every default is relative to the geometry.

    Stiffnesses are relative to ``K``, the stiffness of the two distance springs
    (unit masses, so only ratios and the time step matter).
    """

    lattice: float = 0.1
    external: float = 0.5
    pretension: float = 0.1
    min_ratio: float = 0.05
    damping_ratio: float = 1.0
    lattice_damping: float = 0.3
    stiffening: float = 2.0
    spread: float = 0.5
    max_stiffening: float = 16.0
    tolerance: float = 2e-3
    max_steps: int = 800
    check_every: int = 10
    projection_every: int = 50
    max_move: float = 0.02
    tightening: float = 0.0
    min_corner_angle: float = 5.0
    min_jacobian: float = 0.32
    orthogonal: float = 0.2
    own_point: float = 1.0
    drag: float = 0.3
    contact: float = 0.75
    start_depth: float = 0.02
    focus: float = 0.5
    floor_jacobian: float = 0.22
    crease_ratio: float = 0.6
    crease_jacobian: float = 0.25

    def __post_init__(self):
        for name in ("lattice", "external", "damping_ratio", "stiffening", "max_stiffening", "tolerance",
                     "max_move", "own_point", "drag", "contact"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise GeometryError(f"MSS option {name} must be a positive number, got {value!r}")
        for name in ("orthogonal", "min_corner_angle", "min_jacobian", "start_depth", "tightening", "floor_jacobian",
                     "crease_ratio", "crease_jacobian"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise GeometryError(f"MSS option {name} must not be negative, got {value!r}")
        for name in ("max_steps", "check_every", "projection_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise GeometryError(f"MSS option {name} must be a whole number >= 1, got {value!r}")
        if not (isinstance(self.focus, (int, float)) and 0 < self.focus < 1):
            raise GeometryError(f"MSS option focus must be in (0, 1), got {self.focus!r}")
        if not 0 < self.min_ratio <= 1 or not 0 <= self.pretension < 0.5 or not 0 < self.spread < 1:
            raise GeometryError("MSS options min_ratio, pretension or spread out of range")
        if self.min_jacobian >= 1 or self.min_corner_angle >= 90:
            raise GeometryError("MSS options min_jacobian (< 1) or min_corner_angle (< 90) out of range")
        if self.crease_ratio > 1 or self.crease_jacobian >= 1:
            raise GeometryError("MSS options crease_ratio (<= 1) or crease_jacobian (< 1) out of range")


@dataclass(frozen=True)
class MSSReport:
    """What the mass-spring run did.

    ``seconds`` is the whole call, ``step_seconds`` the stepping loop alone (with its
    nearest-sample and contact searches, without the set-up), over which
    ``particle_updates_per_second`` (particles x steps / s) is measured.
    """

    steps: int
    converged: bool
    inverted_quads: int
    stiffened_nodes: int
    time_step: float
    seconds: float
    step_seconds: float
    particle_updates_per_second: float
    options: dict = field(default_factory=dict)
    crease_cells: int = 0


def lattice_springs(quads: np.ndarray) -> np.ndarray:
    """Unique springs of a quad lattice: the 4 edges and 2 diagonals of every quad, (e, 2) int."""
    pairs = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]],
                            quads[:, [0, 2]], quads[:, [1, 3]]])
    return unique_edges(np.sort(pairs, axis=1))


def _spread(values: np.ndarray, springs: np.ndarray, factor: float, depth: int) -> np.ndarray:
    """Max-propagate ``values`` ``depth`` rings out, times ``factor`` per ring."""
    out = values.copy()
    front = values.copy()
    for _ in range(depth):
        nxt = np.zeros_like(front)
        np.maximum.at(nxt, springs[:, 0], front[springs[:, 1]] * factor)
        np.maximum.at(nxt, springs[:, 1], front[springs[:, 0]] * factor)
        out = np.maximum(out, nxt)
        front = nxt
    return out


def _guard_thresholds(inner, outer, quads, reference_normals, min_sine, min_jacobian, floor=0.0):
    """Each cell's guard thresholds: the options' (``min_jacobian`` a float or one per cell),
    or less where the cell starts below them.

    A sheared outer quad (a corner under asin(min_jacobian), 19 degrees by default) never
    reaches ``min_jacobian``, however tall its column grows; it is held to half its
    starting value instead, so that it cannot fold either, but never below ``floor``
    unless it starts within a tenth of it (the wall is judged by a minimum scaled Jacobian
    of 0.2; a cell that starts at 0.29 would otherwise be let down to 0.145). Quads that start folded (a bad
    outer surface) cannot be held to a state they never had: (0, -inf), not guarded.

    Returns
    -------
    min_sines, min_jacobians : (m,) float arrays
    """
    n = len(inner)
    sj = scaled_jacobians(np.concatenate([inner, outer]), np.concatenate([quads, quads + n], axis=1))
    p = inner[quads]                                           # (m, 4, 3)
    a, b = np.roll(p, -1, axis=1) - p, np.roll(p, 1, axis=1) - p
    unit = reference_normals / np.linalg.norm(reference_normals, axis=1, keepdims=True)
    turn = np.einsum("mck,mk->mc", np.cross(a, b), unit)
    sine = (turn / np.maximum(np.linalg.norm(a, axis=2) * np.linalg.norm(b, axis=2), 1e-300)).min(axis=1)
    guarded = (sj > 0) & (sine > 0)
    kept = np.maximum(0.5 * sj, np.minimum(floor, 0.9 * sj))
    min_jacobians = np.where(guarded, np.minimum(min_jacobian, kept), -np.inf)
    min_sines = np.where(guarded, np.minimum(min_sine, 0.5 * sine), 0.0)
    return min_sines, min_jacobians


def _one_per_cell(points: np.ndarray, cell: float) -> np.ndarray:
    """Index of the first of ``points`` (n, 3) in each occupied cube of side ``cell``: (k,) int array."""
    keys = np.floor((points - points.min(axis=0)) / max(cell, 1e-12)).astype(np.int64)
    return np.unique(row_keys(keys), return_index=True)[1].astype(np.int64)


def _node_quads(quads: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """The quads of each node as CSR arrays (start (n + 1,), index (4 m,))."""
    order = np.argsort(quads.ravel(), kind="stable")
    start = np.searchsorted(quads.ravel()[order], np.arange(n_nodes + 1))
    return start.astype(np.int64), (order // 4).astype(np.int64)


def offset_mss(outer: QuadSurface, thickness: np.ndarray, reference_points: np.ndarray,
               reference_normals: np.ndarray, options: MSSOptions = MSSOptions(),
               progress=None) -> tuple[QuadSurface, MSSReport]:
    """Grow the inner surface of the wall with the mass-spring system.

    Parameters
    ----------
    outer : QuadSurface
    thickness : (n,) float array
        Wanted wall thickness at each node (mm).
    reference_points, reference_normals : (r, 3) float arrays
        Dense samples of the outer surface (spacing well below the thickness) and
        their outward normals, for the orthogonal projection.
    options : MSSOptions
    progress : callable(step, total, message), optional

    Returns
    -------
    inner : QuadSurface
    report : MSSReport
    """
    t0 = time.perf_counter()
    o, n = np.ascontiguousarray(outer.points, float), np.ascontiguousarray(outer.normals, float)
    quads = np.ascontiguousarray(outer.quads, np.int64)
    t = np.ascontiguousarray(thickness, dtype=float)
    n_nodes = len(o)
    springs = lattice_springs(quads)
    i, j = springs[:, 0], springs[:, 1]
    outer_vec = o[j] - o[i]
    outer_len = np.linalg.norm(outer_vec, axis=1)
    # The particles are driven along columns that converge no faster than to a focus
    # below the wall; the lattice's rest lengths follow the columns' convergence.
    columns = column_directions(o, n, springs, t, options.focus)
    curvature = np.einsum("ek,ek->e", columns[j] - columns[i], outer_vec) / outer_len**2
    edge_curvature = 0.5 * (t[i] + t[j]) * curvature
    reference_quad_normals = quad_normals(o, quads)
    reference_points = np.ascontiguousarray(reference_points, dtype=float)
    reference_normals = np.ascontiguousarray(reference_normals, dtype=float)
    tree = cKDTree(reference_points)
    # Between full nearest-sample searches each particle walks downhill on the samples'
    # neighbour graph: it moves a small share of the thickness per step.
    gaps, neighbours = tree.query(reference_points, k=min(9, len(reference_points)), workers=-1)
    neighbours = neighbours[:, 1:].astype(np.int64)
    # The global search for particles deep below the surface: far from every sample, so
    # slow in a k-d tree (it visits every leaf within the depth); one sample per cell of
    # a quarter of the wall, or of two sample spacings (big leaves), gives a start for
    # the walk, which goes on to the nearest sample.
    cell = max(2.0 * float(np.median(gaps[:, 1])) if gaps.shape[1] > 1 else 0.0, 0.25 * float(np.mean(t)))
    coarse = _one_per_cell(reference_points, cell)
    coarse_tree = cKDTree(reference_points[coarse], leafsize=64)

    K = 1.0
    # Contacts act between particles of parts of the wall farther apart than a few times
    # this length, at a distance in proportion to it: the quad size, but no less than a
    # fifth of the thickness (the inner surface folds over a few quads where the organ
    # is sharper than the wall is thick, and on fine lattices a few quads are little).
    contact_scale = max(float(np.median(outer_len)), 0.2 * float(np.mean(t)))
    contact = options.contact * contact_scale
    contact_margin = contact
    pairs = np.zeros((0, 2), np.int64)
    anchor = K * (2.0 + options.external)
    c_anchor = 2.0 * options.damping_ratio * np.sqrt(anchor)
    multiplier = np.ones(n_nodes)
    median_springs = float(np.median(np.bincount(springs.ravel(), minlength=n_nodes)))

    def edge_parameters():
        # With ``tightening`` > 0, stiffened springs are also made shorter (a taut patch
        # smooths a fold away), but a taut patch also pulls its particles up, short of the
        # wall: on a real colon segment's ragged rim 13 % of the wall ended 10-40 % thin
        # with 0.5, 5 % with 0 (the default), and every corpus wall valid with 0.5 stayed valid.
        mean_multiplier = 0.5 * (multiplier[i] + multiplier[j])
        slack = mean_multiplier ** options.tightening
        k_e = options.lattice * K * mean_multiplier
        c_e = 2.0 * options.lattice_damping * np.sqrt(k_e)
        k_node = np.bincount(springs.ravel(), np.r_[k_e, k_e], n_nodes)
        c_node = np.bincount(springs.ravel(), np.r_[c_e, c_e], n_nodes)
        # Mass scaling: a stiffened node gets a mass in proportion, so the stable time
        # step does not shrink. The equilibrium, which is all we want, is unchanged.
        base = 2 * options.lattice * K * median_springs + anchor
        mass = np.maximum(1.0, (2 * k_node + anchor) / base)
        # Gershgorin bounds of the mass-scaled stiffness and damping matrices.
        omega = np.sqrt(np.max((2 * k_node + anchor) / mass))
        damp = np.max((2 * c_node + c_anchor) / mass + options.drag)
        rest = outer_len * (1.0 - options.pretension) / slack
        return k_e, c_e, mass, 0.9 * 2.0 / (omega + damp), rest

    k_e, c_e, mass, dt, rest = edge_parameters()
    min_sine = float(np.sin(np.radians(options.min_corner_angle)))
    held = np.zeros(n_nodes, bool)
    x = o - options.start_depth * t[:, None] * columns
    x_checked = x.copy()
    v = np.zeros_like(x)
    # On a B-spline grid (``uv`` known) the rows run along the organ's edges and the guard
    # at min_jacobian reaches the crease already (the demo rectum: 99.9 % of its wall within
    # 5 % of d, min SJ 0.38; with the crease guard 99.4 % and 0.30): it serves unstructured
    # (remeshed) quads only.
    crease = crease_cells(o, columns, t, quads, reference_quad_normals, options.crease_ratio) \
        if outer.uv is None else np.zeros(len(quads), bool)
    guard_jacobian = np.where(crease, min(options.crease_jacobian, options.min_jacobian), options.min_jacobian)
    cells = kernels.Cells(quads, reference_quad_normals,
                          *_guard_thresholds(x, o, quads, reference_quad_normals, min_sine, guard_jacobian,
                                            options.floor_jacobian),
                          *_node_quads(quads, n_nodes))

    def step_constants():
        return (kernels.Lattice(springs, k_e, c_e, rest, edge_curvature),
                kernels.Constants(dt, options.own_point * K, options.external * K, options.orthogonal * K,
                                  options.drag, c_anchor, contact, anchor, options.max_move, options.min_ratio,
                                  min_sine, options.min_jacobian))

    def contact_candidates():
        # Particles of distant parts of the wall (two sides of a crease or of a narrow
        # lumen) that come close push each other apart: no global intersection. The
        # candidates lie within contact + margin; the kernel stops for a new search once
        # some particle has moved half the margin (a Verlet list), so no contact is missed.
        return kernels.close_pairs(x, o, contact + contact_margin, 2.5 * contact_scale), x.copy()

    lattice, constants = step_constants()
    pairs, x_searched = contact_candidates()
    nearest = tree.query(x, workers=query_workers(len(x)))[1].astype(np.int64)
    walked_at, slack = x.copy(), np.zeros(n_nodes)       # where each particle last walked, how far it may go
    depth = np.zeros(n_nodes)
    steps, converged = 0, False
    t_loop = time.perf_counter()
    while steps < options.max_steps:
        # Run to the next check or full nearest-sample search, whichever comes first.
        stop = min(options.max_steps, (steps // options.check_every + 1) * options.check_every,
                   (steps // options.projection_every + 1) * options.projection_every)
        done, last_depth = kernels.mss_steps(stop - steps, x, v, o, columns, reference_points, reference_normals,
                                             nearest, neighbours, t, mass, lattice, cells, pairs, constants,
                                             held, x_searched, contact_margin, walked_at, slack)
        if done:
            steps, depth = steps + done, last_depth
        if steps < stop:
            pairs, x_searched = contact_candidates()
            continue
        if steps % options.projection_every == 0:
            # The walk downhill finds the nearest sample of a moving particle; this global
            # search makes sure it is not a local one.
            start = coarse[coarse_tree.query(x, workers=query_workers(len(x)))[1]].astype(np.int64)
            kernels.track_nearest(x, start, reference_points, neighbours)
            closer = np.sum((reference_points[start] - x) ** 2, axis=1) \
                < np.sum((reference_points[nearest] - x) ** 2, axis=1)
            nearest[closer] = start[closer]
            slack[closer] = 0.0
        if steps % options.check_every == 0:
            # Converged when nothing moves any more: free particles balance, held ones
            # stay held (their force points into a fold and will not change).
            step_moves = np.linalg.norm(x - x_checked, axis=1)
            # A few particles in contact or against a held neighbour chatter at the
            # micrometre level; the wall has settled when nearly all are still.
            moved = max(float(np.percentile(step_moves, 99)), float(step_moves.max()) / 10)
            x_checked = x.copy()
            n_held = int(held.sum())
            if log.isEnabledFor(logging.DEBUG):
                log.debug("MSS step %d: %d held, max move %.2e, dt %.3f, stiffening %.1f, depth %.3f..%.3f",
                          steps, n_held, moved, dt, multiplier.max(), depth.min(), depth.max())
            if progress is not None:
                progress(steps, options.max_steps, f"MSS step {steps}: {n_held} particles held")
            if n_held:
                hit = np.zeros(n_nodes)
                multiplier[held] = np.minimum(multiplier[held] * options.stiffening, options.max_stiffening)
                hit[held] = multiplier[held]
                multiplier = np.maximum(multiplier, _spread(hit, springs, options.spread, 2))
                k_e, c_e, mass, dt, rest = edge_parameters()
                lattice, constants = step_constants()
                held[:] = False
            # Never before the particles could have crossed the wall twice at full speed.
            if moved < options.tolerance * float(np.mean(t)) and steps >= 2.0 / options.max_move:
                converged = True
                break
    n_inverted = int(np.sum(~quads_keep_orientation(x, quads, reference_quad_normals, 0.0)))
    t_end = time.perf_counter()
    seconds, step_seconds = t_end - t0, t_end - t_loop
    if not converged:
        log.warning("MSS stopped after %d steps without converging (%d inverted quads)", steps, n_inverted)
    report = MSSReport(steps, converged, n_inverted, int(np.sum(multiplier > 1)), float(dt), seconds,
                       step_seconds, n_nodes * steps / max(step_seconds, 1e-9), asdict(options),
                       int(np.sum(crease)))
    log.info("MSS: %d particles, %d steps, %.2f s, %d inverted quads", n_nodes, steps, seconds, n_inverted)
    return outer.with_points(x, inner_normals(x, quads, n)), report
