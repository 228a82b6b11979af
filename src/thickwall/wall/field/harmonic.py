"""A harmonic field across the wall, and the streamlines of its gradient.

In the wall ``W = {0 < phi < T}`` (``phi`` the organ's distance field, ``T`` the local
target thickness), the field ``u`` solves Laplace's equation with ``u = 0`` on the outer
surface and ``u = 1`` on the inner one (Jones et al. 2000, Yezzi & Prince 2003). Its
gradient has no zero in a shell, so its streamlines run from every outer point to the
inner surface and two of them never meet or cross (they are the solutions of one
smooth ODE); its level sets ``u = c`` are surfaces nested between the two sides. Where
the organ curves more sharply than the wall is thick, the inner surface creases and
the streamlines crowd towards the crease instead of folding over each other.

Discretisation: the 7-point Laplacian on the band's nodes, with the boundaries where
they cross the grid's edges (Shortley & Weller 1938: the boundary value at its
fractional distance along the edge, found by linear interpolation of ``phi`` and of
``phi - T``), so the surfaces need not lie on nodes. A node past a cut rim is outside
the domain with no flux through it (the cut face is a Neumann boundary). The system is
an M-matrix; across a shell a few voxels thick its condition number grows only as
``(T / h)^2``, so BiCGSTAB with a Jacobi preconditioner converges in tens of iterations.
Its inner products run on one BLAS thread: OpenBLAS splits a long dot product between its
threads, the rounding of the partial sums then depends on how many there are, and every
later step of the wall on the field's last bits (the shared real rectum's first geometric
wall had a worst cell of 0.177 on two threads, 0.017 on one). So the wall is the same
whatever the threads, in a batch (one per case, :mod:`thickwall.batch.runner`) and alone.

Streamlines are integrated in ``u`` itself (``dx/du = grad u / |grad u|^2``, midpoint
steps of at most ``max_step`` mm, the gradient interpolated trilinearly from central
differences at the nodes, hence continuous): a streamline reaches the level ``c`` at
"time" ``c``, so the layer nodes are where it crosses the level sets of the layer
fractions (:func:`trace`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, bicgstab
from threadpoolctl import threadpool_limits

from ...errors import GeometryError
from .distance import DistanceBand
from .grid import NEIGHBOURS

__all__ = ["HarmonicField", "harmonic_field", "trace", "MIN_FRACTION"]

#: A boundary closer to a node than this share of the spacing counts at this share.
MIN_FRACTION = 1e-3
#: A streamline that ends farther than this from its level (in ``u``) has stalled.
STALLED = 0.02


@dataclass(frozen=True)
class HarmonicField:
    """``u`` on the band: solved in the wall, extended a little beyond it.

    Attributes
    ----------
    band : DistanceBand
    level : (b,) float array
        ``phi - T``: the inner surface is its zero level set.
    u : (b,) float array
        The harmonic field in the wall; outside it, ``phi / T`` (below 0) towards the
        outer side and ``1 + level / T`` (above 1) towards the lumen, so that ``u`` is
        continuous and rises through both surfaces.
    gradient : (b, 3) float array
    domain : (b,) bool array
        Nodes where Laplace's equation was solved.
    iterations : int
    residual : float
        Relative residual of the linear solve.
    """

    band: DistanceBand
    level: np.ndarray
    u: np.ndarray
    gradient: np.ndarray
    domain: np.ndarray
    iterations: int
    residual: float


def harmonic_field(band: DistanceBand, target: np.ndarray, rtol: float = 1e-8, maxiter: int = 2000,
                   thin: np.ndarray | None = None, gap: float = 0.0, level: np.ndarray | None = None) -> HarmonicField:
    """Solve for ``u`` between the outer surface (``phi = 0``) and the inner one (``phi = target``).

    Parameters
    ----------
    band : DistanceBand
    target : (b,) float array
        The local target thickness ``T`` at each band node (mm, > 0).
    rtol, maxiter : float, int
        Of the BiCGSTAB solve.
    thin : (b,) bool array, optional
        Nodes in a section thinner than two walls plus ``gap``, whose lumen (a slit ``gap``
        wide) may be narrower than the grid: between two such nodes whose feet lie on
        opposite sides of the section (their offsets from their feet point against each
        other), the medial surface is crossed, and ``u = 1`` is set ``gap / 2`` before it,
        the medial surface being where the two distances meet (``phi_i + s = phi_j + h - s``).
    gap : float
        The lumen kept open there (mm).
    level : (b,) float array, optional
        The inner surface as the zero level of this (negative in the wall, in mm) instead of
        ``phi - target``: a segmented lumen's signed distance (the wall between two segmented
        surfaces); ``target`` then only scales ``u``'s extension past the surfaces.

    Returns
    -------
    HarmonicField
    """
    grid, phi = band.grid, band.phi
    target = np.asarray(target, dtype=np.float64)
    level = phi - target if level is None else np.asarray(level, dtype=np.float64)
    domain = (phi > 0) & (level < 0) & ~band.beyond
    nodes = np.flatnonzero(domain)
    m = len(nodes)
    column = np.full(grid.size, -1, np.int64)
    column[nodes] = np.arange(m)
    h = grid.h
    diagonal = np.zeros(m)
    rhs = np.zeros(m)
    rows, cols, values = [], [], []
    for axis in range(3):
        arms, known, unknown, neumann = [], [], [], []
        for step in (-1, 1):
            j = grid.neighbour(nodes, axis, step)
            present = j >= 0
            jj = np.maximum(j, 0)
            outer_side = present & (phi[jj] <= 0) & ~band.beyond[jj]
            inner_side = present & (level[jj] >= 0) & ~band.beyond[jj] & ~outer_side
            inside = present & domain[jj]
            fraction = np.ones(m)
            value = np.zeros(m)
            with np.errstate(divide="ignore", invalid="ignore"):
                fo = phi[nodes] / (phi[nodes] - phi[jj])
                fi = -level[nodes] / (level[jj] - level[nodes])
            fraction[outer_side] = fo[outer_side]
            fraction[inner_side] = fi[inner_side]
            if thin is not None:
                offset_i = grid.positions(nodes) - band.foot[nodes]
                offset_j = grid.positions(jj) - band.foot[jj]
                across = inside & thin[nodes] & thin[jj] & (np.einsum("nd,nd->n", offset_i, offset_j) < 0)
                medial = (h + phi[jj] - phi[nodes]) / (2 * h) - 0.5 * gap / h
                fraction[across] = medial[across]
                value[across] = 1.0
                inner_side = inner_side | across
                inside = inside & ~across
            value[inner_side] = 1.0
            fraction = np.clip(fraction, MIN_FRACTION, 1.0)
            arms.append(fraction * h)
            known.append(outer_side | inner_side)
            unknown.append(np.where(inside, column[jj], -1))
            neumann.append(~(inside | outer_side | inner_side))
            known[-1] = (known[-1], value)
        (a, b) = arms
        (kl, vl), (kr, vr) = known
        ul, ur = unknown
        nl, nr = neumann
        both = ~nl & ~nr
        cl = np.where(both, 2.0 / (a * (a + b)), np.where(nr & ~nl, 2.0 / a ** 2, 0.0))
        cr = np.where(both, 2.0 / (b * (a + b)), np.where(nl & ~nr, 2.0 / b ** 2, 0.0))
        for c, known_side, v, u_col in ((cl, kl, vl, ul), (cr, kr, vr, ur)):
            c = c * h * h
            diagonal += c
            rhs += np.where(known_side, c * v, 0.0)
            link = u_col >= 0
            rows.append(np.flatnonzero(link))
            cols.append(u_col[link])
            values.append(-c[link])
    if m == 0:
        raise GeometryError("the wall is thinner than the grid of its field everywhere; choose a thicker wall")
    isolated = diagonal <= 0
    diagonal[isolated] = 1.0
    rhs[isolated] = np.clip(phi[nodes[isolated]] / target[nodes[isolated]], 0, 1)
    matrix = sp.csr_matrix((np.concatenate(values + [diagonal]),
                            (np.concatenate(rows + [np.arange(m)]), np.concatenate(cols + [np.arange(m)]))),
                           shape=(m, m))
    start = np.clip(phi[nodes] / target[nodes], 0.0, 1.0)
    inverse = 1.0 / matrix.diagonal()
    preconditioner = LinearOperator((m, m), matvec=lambda x: inverse * x)
    count = [0]

    def counted(_):
        count[0] += 1

    with threadpool_limits(1, user_api="blas"):        # the same sums whatever the threads (above)
        solution, info = bicgstab(matrix, rhs, x0=start, rtol=rtol, maxiter=maxiter, M=preconditioner,
                                  callback=counted)
        residual = float(np.linalg.norm(matrix @ solution - rhs) / max(np.linalg.norm(rhs), 1e-300))
    if info < 0 or not np.all(np.isfinite(solution)) or residual > 1e-4:
        raise GeometryError(f"the wall's harmonic field did not converge (residual {residual:.2g})")
    u = np.where(phi <= 0, phi / target, 1.0 + level / target)
    u[nodes] = np.clip(solution, 0.0, 1.0)
    u = _extend_beyond(band, u, domain)
    gradient = _gradient(band, u)
    return HarmonicField(band, level, u, gradient, domain, int(count[0]), residual)


def _extend_beyond(band: DistanceBand, u: np.ndarray, domain: np.ndarray, sweeps: int = 3) -> np.ndarray:
    """Nodes past a cut rim take the mean of their neighbours' values (zero normal derivative)."""
    grid = band.grid
    known = ~band.beyond
    u = u.copy()
    for _ in range(sweeps):
        todo = np.flatnonzero(~known)
        if len(todo) == 0:
            break
        total = np.zeros(len(todo))
        count = np.zeros(len(todo))
        for axis, step in NEIGHBOURS:
            j = grid.neighbour(todo, axis, step)
            ok = (j >= 0) & known[np.maximum(j, 0)]
            total[ok] += u[j[ok]]
            count[ok] += 1
        set_now = count > 0
        u[todo[set_now]] = total[set_now] / count[set_now]
        known[todo[set_now]] = True
    return u


def _gradient(band: DistanceBand, u: np.ndarray) -> np.ndarray:
    """Central differences of ``u`` at every node (one-sided where a neighbour is missing)."""
    grid = band.grid
    nodes = np.arange(grid.size)
    out = np.zeros((grid.size, 3))
    for axis in range(3):
        lo = grid.neighbour(nodes, axis, -1)
        hi = grid.neighbour(nodes, axis, 1)
        u_lo = np.where(lo >= 0, u[np.maximum(lo, 0)], u)
        u_hi = np.where(hi >= 0, u[np.maximum(hi, 0)], u)
        span = ((lo >= 0).astype(float) + (hi >= 0)) * grid.h
        out[:, axis] = np.where(span > 0, (u_hi - u_lo) / np.maximum(span, 1e-300), 0.0)
    return out


def trace(field: HarmonicField, starts: np.ndarray, levels: np.ndarray, max_step: float,
          tolerance: float = 1e-4, max_rounds: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Follow the streamline of ``grad u`` from each start to each level ``u = c``.

    Parameters
    ----------
    field : HarmonicField
    starts : (n, 3) float array
        Points on the outer surface (``u = 0``).
    levels : (L + 1,) float array
        Increasing, from 0 to 1: the layer fractions' cumulative levels.
    max_step : float
        Longest step (mm).
    tolerance : float
        A level is reached within this much ``u``.
    max_rounds : int
        Steps per level at most.

    Returns
    -------
    points : (L + 1, n, 3) float array
        ``points[0]`` the starts; ``points[l]`` where each streamline meets ``u = levels[l]``;
        ``points[L]`` where it meets ``u = 1``; or, for a streamline that stalls on its way
        there, where it first met the inner surface's level (``field.level`` interpolated, at
        0): in a section thinner than two walls the inner surface is a slit the grid may not
        resolve, and ``u`` interpolated across it stays under 1, though the streamline has
        reached it (the inner end is then put exactly on it, by the caller).
    stalled : (n,) bool array
        Streamlines that left the band or did not reach the last level.
    """
    grid = field.band.grid
    x = np.array(starts, dtype=np.float64)
    n = len(x)
    out = np.empty((len(levels), n, 3))
    out[0] = x
    stalled = np.zeros(n, bool)

    def velocity(points):
        g, complete = grid.interpolate(field.gradient, points)
        g2 = np.einsum("nd,nd->n", g, g)
        return g, g2, complete

    u, _ = grid.interpolate(field.u, x)
    arrived = np.zeros(n, bool)                   # met the inner surface's level on the way to u = 1
    arrival = np.zeros((n, 3))
    for l in range(1, len(levels)):
        goal = levels[l]
        last = l == len(levels) - 1
        for _ in range(max_rounds):
            active = np.flatnonzero((u < goal - tolerance) & ~stalled)
            if len(active) == 0:
                break
            p = x[active]
            g, g2, complete = velocity(p)
            weak = g2 < 1e-24
            du = np.minimum(goal - u[active], max_step * np.sqrt(g2))
            half = p + (0.5 * du / np.maximum(g2, 1e-300))[:, None] * g
            gm, gm2, complete_mid = velocity(half)
            moved = p + (du / np.maximum(gm2, 1e-300))[:, None] * gm
            bad = weak | (gm2 < 1e-24) | ~complete | ~complete_mid
            stalled[active[bad]] = True
            ok = ~bad
            x[active[ok]] = moved[ok]
            if last:
                # u and the inner surface's level at once (one corner lookup)
                (u[active[ok]], level), known = grid.interpolate_all((field.u, field.level), moved[ok])
                first = known & (level >= 0) & ~arrived[active[ok]]
                arrival[active[ok][first]] = moved[ok][first]
                arrived[active[ok][first]] = True
            else:
                u[active[ok]] = grid.interpolate(field.u, moved[ok])[0]
        # One Newton step onto the level from either side (a last step may overshoot it).
        g, g2, _ = velocity(x)
        fix = ~stalled & (np.abs(u - goal) > tolerance) & (g2 > 1e-24)
        shift = ((goal - u[fix]) / g2[fix])[:, None] * g[fix]
        length = np.linalg.norm(shift, axis=1)
        shift *= np.minimum(1.0, max_step / np.maximum(length, 1e-300))[:, None]
        x[fix] += shift
        u[fix] = grid.interpolate(field.u, x[fix])[0]
        stalled |= np.abs(u - goal) > STALLED
        if last:
            rescued = stalled & arrived
            x[rescued] = arrival[rescued]
            stalled &= ~rescued
        out[l] = x
    return out, stalled
