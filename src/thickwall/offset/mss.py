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
* an external force along the outer normal, proportional to the depth still
  missing (it vanishes at the target, so it biases nothing);
* Kelvin-Voigt dampers on every spring, and a drag proportional to the mass;
* a weak spring keeping each column (outer node -> particle) near the outer normal;
* contact springs between particles that come from distant parts of the outer
  surface (the two sides of a sharp edge, or of a narrow lumen) and come closer than
  ``contact`` times the quad size: the paper's open problem of global intersections.

Integration is symplectic Euler with a time step below the Gershgorin bound of the
mass-scaled stiffness and damping matrices. Every step is guarded: a particle whose
move would fold a cell, judged by oriented angles (the paper's Figure 5) and by the
corner Jacobians of the full-wall hexahedron, first tries half the move and is
otherwise held where it is. Every ``check_every`` steps the lattice stiffness at the
held particles is raised by ``stiffening``, spread over the 2-neighbourhood with
factor ``q**e`` and capped at ``max_stiffening`` (the paper's correction); stiffened
particles get a proportional mass, so the stable time step does not shrink and the
equilibrium is unchanged. The run stops when the wall has settled: 99 % of the
particles moved less than ``tolerance`` times the thickness over ``check_every``
steps (and the largest move less than ten times that).
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import GeometryError
from ..mesh import QuadSurface
from ..quality import scaled_jacobians
from .common import inner_normals, quad_normals, quads_keep_orientation

log = logging.getLogger(__name__)

__all__ = ["MSSOptions", "MSSReport", "offset_mss", "lattice_springs"]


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
    projection_every: int = 5
    max_move: float = 0.02
    tightening: float = 0.5
    min_corner_angle: float = 5.0
    min_jacobian: float = 0.32
    orthogonal: float = 0.2
    own_point: float = 1.0
    drag: float = 0.3
    contact: float = 0.75
    start_depth: float = 0.02

    def __post_init__(self):
        for name in ("lattice", "external", "damping_ratio", "stiffening", "max_stiffening", "tolerance",
                     "max_move", "own_point", "drag", "contact"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise GeometryError(f"MSS option {name} must be a positive number, got {value!r}")
        for name in ("orthogonal", "min_corner_angle", "min_jacobian", "start_depth", "tightening"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise GeometryError(f"MSS option {name} must not be negative, got {value!r}")
        for name in ("max_steps", "check_every", "projection_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise GeometryError(f"MSS option {name} must be a whole number >= 1, got {value!r}")
        if not 0 < self.min_ratio <= 1 or not 0 <= self.pretension < 0.5 or not 0 < self.spread < 1:
            raise GeometryError("MSS options min_ratio, pretension or spread out of range")
        if self.min_jacobian >= 1 or self.min_corner_angle >= 90:
            raise GeometryError("MSS options min_jacobian (< 1) or min_corner_angle (< 90) out of range")


@dataclass(frozen=True)
class MSSReport:
    """What the mass-spring run did."""

    steps: int
    converged: bool
    inverted_quads: int
    stiffened_nodes: int
    time_step: float
    seconds: float
    particle_updates_per_second: float
    options: dict = field(default_factory=dict)


def lattice_springs(quads: np.ndarray) -> np.ndarray:
    """Unique springs of a quad lattice: the 4 edges and 2 diagonals of every quad, (e, 2) int."""
    pairs = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]],
                            quads[:, [0, 2]], quads[:, [1, 3]]])
    return np.unique(np.sort(pairs, axis=1), axis=0)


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


def _cell_jacobians(inner, outer, quads, reference_normals, min_sine):
    """Scaled Jacobian of each full-wall hexahedron; -1 where an inner corner turns the wrong way."""
    cells = np.concatenate([quads, quads + len(inner)], axis=1)
    sj = scaled_jacobians(np.concatenate([inner, outer]), cells)
    if min_sine > 0:
        sj[~quads_keep_orientation(inner, quads, reference_normals, min_sine)] = -1.0
    return sj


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
    o, n, quads = outer.points, outer.normals, outer.quads
    t = np.asarray(thickness, dtype=float)
    n_nodes = len(o)
    springs = lattice_springs(quads)
    i, j = springs[:, 0], springs[:, 1]
    incidence = sp.csr_matrix((np.r_[-np.ones(len(springs)), np.ones(len(springs))],
                               (np.r_[np.arange(len(springs)), np.arange(len(springs))], np.r_[i, j])),
                              shape=(len(springs), n_nodes))
    incidence_t = incidence.T.tocsr()
    outer_vec = o[j] - o[i]
    outer_len = np.linalg.norm(outer_vec, axis=1)
    curvature = np.einsum("ek,ek->e", n[j] - n[i], outer_vec) / outer_len**2
    t_edge = 0.5 * (t[i] + t[j])
    reference_quad_normals = quad_normals(o, quads)
    tree = cKDTree(reference_points)

    K = 1.0
    spacing = float(np.median(outer_len))
    contact = options.contact * spacing
    pairs = np.zeros((0, 2), int)
    anchor = K * (2.0 + options.external)
    c_anchor = 2.0 * options.damping_ratio * np.sqrt(anchor)
    multiplier = np.ones(n_nodes)

    def edge_parameters():
        # Stiffened springs are also made shorter: a taut patch smooths a fold away
        # (a membrane under pure tension has no folded equilibrium).
        mean_multiplier = 0.5 * (multiplier[i] + multiplier[j])
        slack = mean_multiplier ** options.tightening
        k_e = options.lattice * K * mean_multiplier
        c_e = 2.0 * options.lattice_damping * np.sqrt(k_e)
        k_node = np.bincount(springs.ravel(), np.r_[k_e, k_e], n_nodes)
        c_node = np.bincount(springs.ravel(), np.r_[c_e, c_e], n_nodes)
        # Mass scaling: a stiffened node gets a mass in proportion, so the stable time
        # step does not shrink. The equilibrium, which is all we want, is unchanged.
        base = 2 * options.lattice * K * np.median(np.bincount(springs.ravel(), minlength=n_nodes)) + anchor
        mass = np.maximum(1.0, (2 * k_node + anchor) / base)
        # Gershgorin bounds of the mass-scaled stiffness and damping matrices.
        omega = np.sqrt(np.max((2 * k_node + anchor) / mass))
        damp = np.max((2 * c_node + c_anchor) / mass + options.drag)
        return k_e, c_e, mass, 0.9 * 2.0 / (omega + damp), slack

    k_e, c_e, mass, dt, slack = edge_parameters()
    min_sine = np.sin(np.radians(options.min_corner_angle))
    blocked = np.zeros(n_nodes, bool)
    x = o - options.start_depth * t[:, None] * n
    # Quads that start folded (a bad outer surface) cannot be held to a state they never had.
    x_checked = x.copy()
    was_fine = _cell_jacobians(x, o, quads, reference_quad_normals, min_sine) >= options.min_jacobian
    quads_of_node = sp.csr_matrix((np.ones(quads.size), (quads.ravel(), np.repeat(np.arange(len(quads)), 4))),
                                  shape=(n_nodes, len(quads)))

    def node_quads(nodes):
        return np.unique(quads_of_node[nodes].indices)
    v = np.zeros_like(x)
    steps, converged, n_inverted = 0, False, 0
    for steps in range(1, options.max_steps + 1):
        if steps % options.projection_every == 1 or options.projection_every == 1:
            # The tangent plane of the nearest sample stays a good projection between updates.
            _, nearest = tree.query(x)
            q, nq = reference_points[nearest], reference_normals[nearest]
            # Particles of distant parts of the wall (two sides of a crease or of a narrow
            # lumen) that come close push each other apart: no global intersection.
            pairs = cKDTree(x).query_pairs(contact, output_type="ndarray")
            if len(pairs):
                pairs = pairs[np.linalg.norm(o[pairs[:, 0]] - o[pairs[:, 1]], axis=1) > 2.5 * spacing]
        depth = np.einsum("nk,nk->n", q - x, nq)
        force = (K * (t - depth))[:, None] * -nq
        force -= (c_anchor * 0.5 * np.einsum("nk,nk->n", v, nq))[:, None] * nq
        r = x - o
        dist = np.linalg.norm(r, axis=1)
        e_r = r / np.maximum(dist, 1e-12)[:, None]
        force += (options.own_point * K * (t - dist))[:, None] * e_r
        force -= (c_anchor * 0.5 * options.own_point * np.einsum("nk,nk->n", v, e_r))[:, None] * e_r
        force -= (options.external * K * np.maximum(t - depth, 0.0))[:, None] * n
        # Keep the columns (outer node -> particle) near the outer normal, so the
        # hexahedra stay square; weak, so it yields where the organ is too sharp.
        force -= options.orthogonal * K * (r - np.einsum("nk,nk->n", r, n)[:, None] * n)
        progress_edge = np.clip(0.5 * (depth[i] / t[i] + depth[j] / t[j]), 0.0, 1.0)
        ratio = np.maximum(1.0 - progress_edge * t_edge * curvature, options.min_ratio)
        rest = outer_len * (1.0 - options.pretension) * ratio / slack
        d = incidence @ x
        length = np.linalg.norm(d, axis=1)
        e = d / np.maximum(length, 1e-12)[:, None]
        rel = np.einsum("ek,ek->e", incidence @ v, e)
        g = (k_e * (length - rest) + c_e * rel)[:, None] * e
        force -= incidence_t @ g
        if len(pairs):
            sep = x[pairs[:, 1]] - x[pairs[:, 0]]
            dist_p = np.linalg.norm(sep, axis=1)
            push = (anchor * np.maximum(contact - dist_p, 0.0) / np.maximum(dist_p, 1e-12))[:, None] * sep
            np.subtract.at(force, pairs[:, 0], push)
            np.add.at(force, pairs[:, 1], push)
        force -= (options.drag * mass)[:, None] * v  # mass-proportional: slow modes of heavy nodes settle
        v += dt * force / mass[:, None]
        # A particle never moves more than a small share of the thickness per step: the
        # springs are non-linear, and this keeps a stiffened patch from blowing up.
        speed = np.linalg.norm(v, axis=1) * dt
        limit = options.max_move * t
        fast = speed > limit
        v[fast] *= (limit[fast] / speed[fast])[:, None]
        # Guarded step: a particle whose move would fold a cell (oriented angles, the
        # paper's Figure 5, and the hexahedron's corner Jacobians) first tries half the
        # move, then stays where it is this step; its stiffness is raised at the check.
        trial = x + dt * v
        risky = np.arange(len(quads))
        for round_ in range(8):  # holding particles back can fold a neighbouring cell: repeat
            sj = _cell_jacobians(trial, o, quads[risky], reference_quad_normals[risky], min_sine)
            folded = risky[(sj < options.min_jacobian) & was_fine[risky]]
            if not len(folded):
                break
            stuck = np.unique(quads[folded])
            trial[stuck] = x[stuck] + (0.5 * dt * v[stuck] if round_ == 0 else 0.0)
            if round_:
                v[stuck] = 0.0
            blocked[stuck] = True
            risky = node_quads(stuck)
        else:
            trial, v = x.copy(), np.zeros_like(v)
        x = trial
        if steps % options.check_every == 0:
            # Converged when nothing moves any more: free particles balance, held ones
            # stay held (their force points into a fold and will not change).
            step_moves = np.linalg.norm(x - x_checked, axis=1)
            # A few particles in contact or against a held neighbour chatter at the
            # micrometre level; the wall has settled when nearly all are still.
            moved = max(float(np.percentile(step_moves, 99)), float(step_moves.max()) / 10)
            x_checked = x.copy()
            n_blocked = int(blocked.sum())
            log.debug("MSS step %d: %d blocked, max move %.2e, dt %.3f, stiffening %.1f, depth %.3f..%.3f",
                      steps, n_blocked, moved, dt, multiplier.max(), depth.min(), depth.max())
            if progress is not None:
                progress(steps, options.max_steps, f"MSS step {steps}: {n_blocked} particles held")
            if n_blocked:
                hit = np.zeros(n_nodes)
                multiplier[blocked] = np.minimum(multiplier[blocked] * options.stiffening, options.max_stiffening)
                hit[blocked] = multiplier[blocked]
                multiplier = np.maximum(multiplier, _spread(hit, springs, options.spread, 2))
                k_e, c_e, mass, dt, slack = edge_parameters()
                blocked[:] = False
            # Never before the particles could have crossed the wall twice at full speed.
            if moved < options.tolerance * float(np.mean(t)) and steps >= 2.0 / options.max_move:
                converged = True
                break
    n_inverted = int(np.sum(~quads_keep_orientation(x, quads, reference_quad_normals, 0.0)))
    seconds = time.perf_counter() - t0
    if not converged:
        log.warning("MSS stopped after %d steps without converging (%d inverted quads)", steps, n_inverted)
    report = MSSReport(steps, converged, n_inverted, int(np.sum(multiplier > 1)), float(dt), seconds,
                       n_nodes * steps / max(seconds, 1e-9), asdict(options))
    log.info("MSS: %d particles, %d steps, %.2f s, %d inverted quads", n_nodes, steps, seconds, n_inverted)
    return outer.with_points(x, inner_normals(x, quads, n)), report
