"""Untangling and smoothing of a layered wall: every free node of a patch of poor cells moved together.

The geometric offset's local optimisers move one node at a time among a few trial moves,
and keep a move only if that node's worst cell rises. Where two or three neighbouring
nodes must move together to unfold a cell (a column bent over its neighbour's layer
node, a fan of columns at a groove), no single move helps, and the fold stays. Here, as in
the optimisation-based untangling of Knupp (2001) and Escobar et al. (2003), the free
nodes of each patch of poor cells move together, by a gradient method (scipy's L-BFGS)
on one smooth function of their cells' corners::

    F = sum over the corners c of the patch's cells of  max(0, target - J_c)^4
        + pull * sum over the free nodes of |x - x_0|^2 / edge^2

``J_c`` is the corner's scaled Jacobian (the determinant of its three unit edges, the
measure :func:`~thickwall.wall.quality.scaled_jacobians` takes the minimum of), with its
exact gradient (compiled; :func:`corner_jacobians` is its numpy reference). The fourth power
weighs the worst corners most: an inverted one (``J_c < 0``) is pulled back first;
corners above ``target`` cost nothing, so good cells are left as they are; the small
``pull`` keeps the layer nodes near their layer fractions where nothing asks them to move.
The outer nodes stay on the organ; the inner nodes move in the plane across their column's
last segment and are then put back on the inner surface by the caller's ``snap`` (three
rounds: optimise, snap, optimise again from there); the nodes of fixed columns (rims on a
cut plane) stay. A patch (free nodes joined through their cells) keeps its new
nodes only if it then has fewer inverted cells, or as many and a higher worst cell, than
before (the same rank as the local optimisers'), and its inner side crosses no more of the
wall than before (the caller's ``overlaps``): the pass never makes a patch worse.

Measured on the shared real rectum's wall at 2 mm quads (5.5 mm, 3 layers), after the local
optimisers: inverted cells 6 -> 5, cells under 0.2 284 -> 197, 4.4 s.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numba import njit

from ..mesh.topology import masked_regions
from .quality import _CORNER_FRAMES, scaled_jacobians

log = logging.getLogger(__name__)

__all__ = ["column_cells", "corner_jacobians", "untangle_patches"]


def column_cells(quads: np.ndarray, n: int, count: int) -> np.ndarray:
    """The cells of ``count`` layers over ``quads``, layer by layer: (count * m, 8) int array.

    Cell ``l * m + q`` has quad ``q``'s nodes on level ``l + 1`` as its corners 0-3 and on
    level ``l`` as 4-7 (levels numbered from the outer surface, node ``k`` of level ``l``
    at ``l * n + k``), the order of the geometric offset's columns.
    """
    quads = np.asarray(quads)
    return np.concatenate([np.concatenate([quads + (l + 1) * n, quads + l * n], axis=1) for l in range(count)])


def corner_jacobians(points: np.ndarray, cells: np.ndarray, gradient: bool = False):
    """Scaled Jacobian of each corner of each hexahedron, and optionally its gradient.

    Parameters
    ----------
    points : (n, 3) float array
    cells : (m, 8) int array, VTK order
    gradient : bool
        Also return the derivatives of each corner's value by its three edge vectors.

    Returns
    -------
    J : (m, 8) float array
        ``det(e1, e2, e3) / (|e1| |e2| |e3|)`` of each corner's three edges (its right-handed
        frame); the minimum over a cell's corners is its scaled Jacobian.
    dJ : (m, 8, 3, 3) float array, only if ``gradient``
        ``dJ[i, c, k]`` the derivative of ``J[i, c]`` by corner ``c``'s edge ``k``.
    """
    p = np.asarray(points)[np.asarray(cells)]                      # (m, 8, 3)
    e = p[:, _CORNER_FRAMES] - p[:, :, None]                        # (m, 8, 3, 3)
    length = np.maximum(np.linalg.norm(e, axis=3), 1e-100)           # (m, 8, 3)
    e1, e2, e3 = e[:, :, 0], e[:, :, 1], e[:, :, 2]
    c23, c31, c12 = np.cross(e2, e3), np.cross(e3, e1), np.cross(e1, e2)
    scale = length.prod(axis=2)
    jac = np.einsum("mck,mck->mc", e1, c23) / scale
    if not gradient:
        return jac
    d = np.stack([c23, c31, c12], axis=2) / scale[:, :, None, None] \
        - jac[:, :, None, None] * e / (length ** 2)[:, :, :, None]
    return jac, d


def _node_gradient(points: np.ndarray, cells: np.ndarray, target: float, power: float = 2.0
                   ) -> tuple[float, np.ndarray]:
    """``sum max(0, target - J)^power`` over the cells' corners and its gradient by the points (numpy)."""
    jac, d = corner_jacobians(points, cells, gradient=True)
    p = np.asarray(points)[np.asarray(cells)]
    edges = np.linalg.norm(p[:, _CORNER_FRAMES] - p[:, :, None], axis=3).min(axis=2)
    short = np.where(edges >= 1e-12, np.maximum(target - jac, 0.0), 0.0)   # a zero edge: no direction
    d = np.where((edges >= 1e-12)[:, :, None, None], d, 0.0)
    value = float(np.sum(short ** power))
    g_edges = (-power * short ** (power - 1))[:, :, None, None] * d                   # (m, 8, 3, 3): dF / d edge
    ends = cells[:, _CORNER_FRAMES].ravel()                          # (m * 8 * 3,)
    own = np.repeat(cells.ravel(), 3)
    flat = g_edges.reshape(-1, 3)
    grad = np.stack([np.bincount(ends, flat[:, k], minlength=len(points))
                     - np.bincount(own, flat[:, k], minlength=len(points)) for k in range(3)], axis=1)
    return value, grad


@njit(cache=True)
def _penalty_kernel(points, cells, frames, target, power):
    """:func:`_node_gradient`, compiled: one pass over the cells' corners."""
    grad = np.zeros_like(points)
    value = 0.0
    e = np.empty((3, 3))
    length = np.empty(3)
    for i in range(cells.shape[0]):
        for c in range(8):
            o = cells[i, c]
            for k in range(3):
                p = cells[i, frames[c, k]]
                for d in range(3):
                    e[k, d] = points[p, d] - points[o, d]
                length[k] = np.sqrt(e[k, 0] ** 2 + e[k, 1] ** 2 + e[k, 2] ** 2)
            # the cross products e2 x e3, e3 x e1, e1 x e2: the determinant's derivatives
            c0 = (e[1, 1] * e[2, 2] - e[1, 2] * e[2, 1], e[1, 2] * e[2, 0] - e[1, 0] * e[2, 2],
                  e[1, 0] * e[2, 1] - e[1, 1] * e[2, 0])
            c1 = (e[2, 1] * e[0, 2] - e[2, 2] * e[0, 1], e[2, 2] * e[0, 0] - e[2, 0] * e[0, 2],
                  e[2, 0] * e[0, 1] - e[2, 1] * e[0, 0])
            c2 = (e[0, 1] * e[1, 2] - e[0, 2] * e[1, 1], e[0, 2] * e[1, 0] - e[0, 0] * e[1, 2],
                  e[0, 0] * e[1, 1] - e[0, 1] * e[1, 0])
            if min(length[0], length[1], length[2]) < 1e-12:
                continue                         # two corners at one point: no direction to move them
            scale = length[0] * length[1] * length[2]
            jac = (e[0, 0] * c0[0] + e[0, 1] * c0[1] + e[0, 2] * c0[2]) / scale
            short = target - jac
            if short <= 0.0:
                continue
            value += short ** power
            weight = -power * short ** (power - 1)
            for k in range(3):
                cr = c0 if k == 0 else (c1 if k == 1 else c2)
                p = cells[i, frames[c, k]]
                for d in range(3):
                    g = weight * (cr[d] / scale - jac * e[k, d] / (length[k] * length[k]))
                    grad[p, d] += g
                    grad[o, d] -= g
    return value, grad


def _penalty(points: np.ndarray, cells: np.ndarray, target: float, power: float) -> tuple[float, np.ndarray]:
    return _penalty_kernel(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(cells, dtype=np.int64),
                           _FRAMES, float(target), float(power))


_FRAMES = np.ascontiguousarray(_CORNER_FRAMES, dtype=np.int64)


def untangle_patches(columns: np.ndarray, quads: np.ndarray, snap, goal: float, *, fixed: np.ndarray | None = None,
                     overlaps=None, rounds: int = 3, target: float = 0.4, pull: float = 1e-4,
                     iterations: int = 200, power: float = 4.0) -> tuple[np.ndarray, int]:
    """Move the free nodes of each patch of cells under ``goal`` together to raise its cells.

    Parameters
    ----------
    columns : (L + 1, n, 3) float array
        Level ``0`` the outer nodes (they stay), level ``L`` the inner ones.
    quads : (m, 4) int array
        The outer quads; the cells are :func:`column_cells` of them.
    snap : callable or None
        ``snap(points)`` puts (k, 3) inner points back on the inner surface; with ``None``
        the inner nodes stay too.
    goal : float
        Columns of cells whose worst scaled Jacobian is under this are optimised.
    fixed : (n,) bool array, optional
        Columns whose nodes all stay (rims on a cut plane).
    overlaps : callable, optional
        ``overlaps(columns)`` (m,) bool, the quads whose inner side crosses another's or the
        outer surface; a patch whose count of them rises keeps its old nodes.
    rounds : int
        Optimise-and-snap rounds at most.
    target : float
        Corners under this are penalised (see the module's ``F``).
    pull : float
        Weight of the pull back to the start, per squared mean edge.
    iterations : int
        L-BFGS iterations at most, per round.
    power : float
        The penalty's exponent.

    Returns
    -------
    columns : (L + 1, n, 3) float array
    moved : int
        Columns whose nodes moved.
    """
    t0 = time.perf_counter()
    columns = np.array(columns, dtype=np.float64)
    quads = np.asarray(quads)
    count, n = columns.shape[0] - 1, columns.shape[1]
    if count < 1 or len(quads) == 0:
        return columns, 0
    cells = column_cells(quads, n, count)
    m = len(quads)
    worst = scaled_jacobians(columns.reshape(-1, 3), cells).reshape(count, m).min(axis=0)
    poor = worst < goal
    if not poor.any():
        return columns, 0
    free = np.zeros(n, bool)
    free[quads[poor].ravel()] = True
    if fixed is not None:
        free &= ~np.asarray(fixed, bool)
    if not free.any():
        return columns, 0
    # The patch: every quad with a free node; its free nodes joined through those quads.
    label, touched, quad_patch = masked_regions(quads, free)      # each touched quad's patch
    tq = quads[touched]
    nodes = np.flatnonzero(free)
    # Variables: the layer nodes of free columns in 3-D, their inner nodes in the tangent plane.
    inner_free = snap is not None
    layers = count - 1
    k = len(nodes)
    sizes = (layers * k * 3, 2 * k if inner_free else 0)
    # The optimisation works on the touched quads' columns only.
    sub = np.unique(tq)
    ns = len(sub)
    at = np.searchsorted(sub, nodes)
    local = column_cells(np.searchsorted(sub, tq), ns, count)
    # the edge scale of each free node: its mean outer quad edge
    edge = np.linalg.norm(columns[0, tq] - columns[0, np.roll(tq, 1, axis=1)], axis=2)
    scale2 = np.bincount(tq.ravel(), edge.ravel() ** 2, minlength=n)[nodes] \
        / np.maximum(np.bincount(tq.ravel(), minlength=n)[nodes], 1)
    original = columns
    start = columns[:, sub].copy()

    def frame(x):
        # The plane across each column's last segment (on the rectum's 2 mm wall it kept more
        # of the gains through the snap than the inner surface's own tangent plane).
        normal = x[-1, at] - x[-2, at]
        size = np.linalg.norm(normal, axis=1, keepdims=True)
        normal = np.where(size > 1e-12, normal, [[0.0, 0.0, 1.0]]) / np.where(size > 1e-12, size, 1.0)
        helper = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        t1 = np.cross(normal, helper)
        t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
        return t1, np.cross(normal, t1)

    def place(z):
        x = start.copy()
        if layers:
            x[1:-1, at] += z[:sizes[0]].reshape(layers, k, 3)
        if inner_free:
            ab = z[sizes[0]:].reshape(k, 2)
            x[-1, at] += ab[:, :1] * t1 + ab[:, 1:] * t2
        return x

    def objective(z):
        x = place(z)
        value, grad = _penalty(x.reshape(-1, 3), local, target, power)
        grad = grad.reshape(count + 1, ns, 3)
        dx = x[:, at] - start[:, at]
        value += pull * float(np.sum(dx[1:] ** 2 / scale2[None, :, None]))
        grad[:, at] += 2 * pull * dx / scale2[None, :, None]
        parts = [grad[1:-1, at].ravel()]
        if inner_free:
            g = grad[-1, at]
            parts.append(np.stack([np.einsum("kd,kd->k", g, t1), np.einsum("kd,kd->k", g, t2)], axis=1).ravel())
        return value, np.concatenate(parts)

    from scipy.optimize import minimize  # here: its import (0.1 s) is spent only where cells are untangled

    z0 = np.zeros(sum(sizes))
    nit = 0
    for _ in range(rounds):
        # In the tangent planes, then back onto the inner surface; again from there.
        t1, t2 = frame(start)
        result = minimize(objective, z0, jac=True, method="L-BFGS-B", options={"maxiter": iterations})
        nit += result.nit
        trial = place(result.x)
        if inner_free:
            trial[-1, at] = snap(trial[-1, at])
        start = trial
        if result.nit <= 1:
            break
    full = original.copy()
    full[:, sub] = trial
    t1 = time.perf_counter()
    # Keep each patch's new nodes only where it is then better.
    before = scaled_jacobians(original[:, sub].reshape(-1, 3), local)
    after = scaled_jacobians(trial.reshape(-1, 3), local)
    patch_of_cell = np.tile(quad_patch, count)
    patches = np.unique(quad_patch)
    index = np.searchsorted(patches, patch_of_cell)
    worst0 = np.full(len(patches), np.inf)
    worst1 = np.full(len(patches), np.inf)
    np.minimum.at(worst0, index, before)
    np.minimum.at(worst1, index, after)
    bad0 = np.bincount(index, before <= 0, minlength=len(patches))
    bad1 = np.bincount(index, after <= 0, minlength=len(patches))
    better = (bad1 < bad0) | ((bad1 == bad0) & (worst1 > worst0 + 1e-9))
    if overlaps is not None and better.any():
        # ... and where its inner side meets no more of the wall than before.
        crossed0 = np.bincount(np.searchsorted(patches, quad_patch), overlaps(original)[touched],
                               minlength=len(patches))
        crossed1 = np.bincount(np.searchsorted(patches, quad_patch), overlaps(full)[touched], minlength=len(patches))
        better &= crossed1 <= crossed0
    won = np.isin(label[nodes], patches[better])
    columns = original                                 # our own copy (above): the result
    columns[:, nodes[won]] = full[:, nodes[won]]
    log.debug("untangle: %d patches, %d better (L-BFGS %d iterations, %.1f s, checks %.1f s); inverted cells %d -> %d, "
              "worst %.3f -> %.3f", len(patches), int(better.sum()), nit, t1 - t0, time.perf_counter() - t1,
              int(bad0.sum()), int(np.where(better, bad1, bad0).sum()), before.min(),
              min(worst0[~better].min(initial=1), worst1[better].min(initial=1)))
    return columns, int(won.sum())
