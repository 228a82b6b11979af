"""Compiled inner loops of the mass-spring offset (numba).

The mass-spring system moves a few thousand particles through a few hundred steps;
written as numpy array expressions, one step is some eighty small array operations
and the guard's hexahedron Jacobians, ten milliseconds on 3.5K particles. Here one step
is one pass over the nodes, the springs and the cells, which is what the profile asked
for. The physics is described in :mod:`thickwall.wall.offset.mss`; these functions only
evaluate it (with :func:`greedy_sets`, the geometric offset's split of the nodes it
optimises into sets that move together). They are compiled on first use and cached on disk by numba (a compile
cache, not a data cache: results never depend on it).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

#: Fused multiply-adds and reciprocal divisions (about 9 % off a step); no flag that
#: assumes finite values, so a NaN still fails every test of the guard.
FAST = {"contract", "arcp", "afn"}

__all__ = ["close_pairs", "Lattice", "Cells", "Constants", "mss_steps", "mss_step", "track_nearest",
           "follow_nearest", "cell_ok", "cells_ok", "greedy_sets"]


@njit(cache=True, inline="always")
def _sub(a, i, b, j):
    """``a[i] - b[j]`` for (n, 3) arrays, as three floats."""
    return a[i, 0] - b[j, 0], a[i, 1] - b[j, 1], a[i, 2] - b[j, 2]


@njit(cache=True, inline="always")
def _passes(det, scale2, jacobian2, min_jacobian):
    """``det >= min_jacobian * sqrt(scale2)`` without the root, for either sign of ``min_jacobian``."""
    if min_jacobian >= 0.0:
        return det >= 0.0 and det * det >= jacobian2 * scale2
    return det >= 0.0 or det * det <= -jacobian2 * scale2


@njit(cache=True, inline="always", fastmath=FAST)
def cell_ok(inner, outer, quad, reference_normal, min_sine, min_jacobian, s):
    """Is the full-wall hexahedron over ``quad`` unfolded?

    Its inner face (points of ``inner``) must turn the same way as ``reference_normal``
    at every corner, by at least ``asin(min_sine)`` (the paper's oriented angles), and
    the hexahedron (inner face = VTK nodes 0-3, outer face = 4-7) must have a scaled
    Jacobian of at least ``min_jacobian`` at all 8 corners. ``s`` is a (12, 4) scratch
    array (allocating it here would cost more than the test).
    """
    # The 12 edges, each with its squared length: inner e_c = P[c+1] - P[c] (rows 0-3),
    # outer f_c = Q[c+1] - Q[c] (rows 4-7), across g_c = Q[c] - P[c] (rows 8-11). Every
    # corner's three edge vectors are among them (VTK order: a cube gives +1).
    for c in range(4):
        a, b = quad[c], quad[(c + 1) % 4]
        for k in range(3):
            s[c, k] = inner[b, k] - inner[a, k]
            s[c + 4, k] = outer[b, k] - outer[a, k]
            s[c + 8, k] = outer[a, k] - inner[a, k]
    for r in range(12):
        s[r, 3] = s[r, 0] * s[r, 0] + s[r, 1] * s[r, 1] + s[r, 2] * s[r, 2]
    nx, ny, nz = reference_normal[0], reference_normal[1], reference_normal[2]
    sine2 = min_sine * min_sine * (nx * nx + ny * ny + nz * nz)
    jacobian2 = min_jacobian * abs(min_jacobian)
    # Both tests compare squares (signs first): no square root in the guard's inner loop.
    for c in range(4):
        p = (c + 3) % 4
        # inner corner c: edges e_c, -e_(c-1), g_c; w = e_c x (-e_(c-1))
        wx = s[p, 1] * s[c, 2] - s[p, 2] * s[c, 1]
        wy = s[p, 2] * s[c, 0] - s[p, 0] * s[c, 2]
        wz = s[p, 0] * s[c, 1] - s[p, 1] * s[c, 0]
        faces = s[c, 3] * s[p, 3]
        if min_sine > 0.0:
            turn = wx * nx + wy * ny + wz * nz
            if not (turn > 0.0 and turn * turn > sine2 * faces):
                return False
        det = wx * s[c + 8, 0] + wy * s[c + 8, 1] + wz * s[c + 8, 2]
        if not _passes(det, max(faces * s[c + 8, 3], 1e-300), jacobian2, min_jacobian):
            return False
        # outer corner c: edges -f_(c-1), f_c, -g_c; det = (f_(c-1) x f_c) . g_c
        wx = s[p + 4, 1] * s[c + 4, 2] - s[p + 4, 2] * s[c + 4, 1]
        wy = s[p + 4, 2] * s[c + 4, 0] - s[p + 4, 0] * s[c + 4, 2]
        wz = s[p + 4, 0] * s[c + 4, 1] - s[p + 4, 1] * s[c + 4, 0]
        det = wx * s[c + 8, 0] + wy * s[c + 8, 1] + wz * s[c + 8, 2]
        if not _passes(det, max(s[c + 4, 3] * s[p + 4, 3] * s[c + 8, 3], 1e-300), jacobian2, min_jacobian):
            return False
    return True


@njit(cache=True)
def cells_ok(inner, outer, quads, reference_normals, min_sine, min_jacobian):
    """:func:`cell_ok` for every quad: (m,) bool array."""
    out = np.empty(len(quads), np.bool_)
    p = np.empty((12, 4))
    for m in range(len(quads)):
        out[m] = cell_ok(inner, outer, quads[m], reference_normals[m], min_sine, min_jacobian, p)
    return out


@njit(cache=True, inline="always")
def _walk_gap(x, p, best, samples, neighbours):
    """From sample ``best``, walk downhill to a sample nearer ``x[p]`` than all its neighbours.

    Returns that sample, its squared distance, and the squared distance of the nearest of its
    neighbours (the walk's last pass over them, where none was nearer, measures them all).
    """
    dx, dy, dz = _sub(samples, best, x, p)
    best_d = dx * dx + dy * dy + dz * dz
    moved = True
    other = np.inf
    while moved:
        moved = False
        other = np.inf
        here = best
        for s in neighbours[here]:
            dx, dy, dz = _sub(samples, s, x, p)
            d = dx * dx + dy * dy + dz * dz
            if d < best_d:
                best, best_d, moved = s, d, True
            else:
                other = min(other, d)
    return best, best_d, other


@njit(cache=True)
def track_nearest(x, nearest, samples, neighbours):
    """Walk each particle's nearest sample downhill on the samples' neighbour graph.

    Parameters
    ----------
    x : (n, 3) float array
    nearest : (n,) int array
        Current nearest sample of each particle; updated in place.
    samples : (r, 3) float array
    neighbours : (r, k) int array
        The k nearest other samples of each sample.
    """
    for p in range(len(x)):
        nearest[p] = _walk_gap(x, p, nearest[p], samples, neighbours)[0]


@njit(cache=True)
def follow_nearest(x, nearest, samples, neighbours, anchor, slack):
    """:func:`track_nearest`, skipping the particles that cannot have left their sample.

    After a walk from ``anchor[p]`` (the position then) ends at sample ``b``, every
    neighbour of ``b`` is farther by at least ``slack[p]``; a move by less than half of
    that leaves ``b`` nearer than its neighbours, where a new walk would stop at once.
    ``anchor`` (n, 3) and ``slack`` (n,) are updated in place (slack 0 forces a walk).
    """
    for p in range(len(x)):
        dx, dy, dz = _sub(x, p, anchor, p)
        if 4.0 * (dx * dx + dy * dy + dz * dz) < slack[p] * slack[p]:
            continue
        best, best_d, other = _walk_gap(x, p, nearest[p], samples, neighbours)
        nearest[p] = best
        slack[p] = max(np.sqrt(other) - np.sqrt(best_d), 0.0)
        for k in range(3):
            anchor[p, k] = x[p, k]


@njit(cache=True)
def close_pairs(x, outer, radius, min_outer_distance):
    """Pairs of particles closer than ``radius`` whose outer points are farther apart
    than ``min_outer_distance``, by a cell list: (k, 2) int array, i < j in each row."""
    n = len(x)
    lo = np.empty(3)
    extent = np.empty(3)
    for k in range(3):
        lo[k] = x[:, k].min()
        extent[k] = x[:, k].max() - lo[k]
    # Cells at least ``radius`` wide, and not many more of them than particles.
    size = max(radius, (extent[0] * extent[1] * extent[2] / (4.0 * n + 64)) ** (1.0 / 3.0))
    dims = np.empty(3, np.int64)
    for k in range(3):
        dims[k] = int(extent[k] / size) + 1
    cell = np.empty((n, 3), np.int64)
    start = np.zeros(dims[0] * dims[1] * dims[2] + 1, np.int64)
    keys = np.empty(n, np.int64)
    for p in range(n):
        for k in range(3):
            cell[p, k] = min(int((x[p, k] - lo[k]) / size), dims[k] - 1)
        keys[p] = (cell[p, 0] * dims[1] + cell[p, 1]) * dims[2] + cell[p, 2]
        start[keys[p] + 1] += 1
    for c in range(1, len(start)):
        start[c] += start[c - 1]
    fill = start[:-1].copy()
    members = np.empty(n, np.int64)
    for p in range(n):
        members[fill[keys[p]]] = p
        fill[keys[p]] += 1
    out = np.empty((max(16, n), 2), np.int64)
    count = 0
    r2, m2 = radius * radius, min_outer_distance * min_outer_distance
    for p in range(n):
        own = keys[p]
        for ax in range(max(cell[p, 0] - 1, 0), min(cell[p, 0] + 2, dims[0])):
            for ay in range(max(cell[p, 1] - 1, 0), min(cell[p, 1] + 2, dims[1])):
                for az in range(max(cell[p, 2] - 1, 0), min(cell[p, 2] + 2, dims[2])):
                    key = (ax * dims[1] + ay) * dims[2] + az
                    if key < own:          # that pair of cells is met from the other one
                        continue
                    for s in range(start[key], start[key + 1]):
                        q = members[s]
                        if key == own and q <= p:
                            continue
                        dx, dy, dz = _sub(x, q, x, p)
                        if dx * dx + dy * dy + dz * dz >= r2:
                            continue
                        dx, dy, dz = _sub(outer, q, outer, p)
                        if dx * dx + dy * dy + dz * dz <= m2:
                            continue
                        if count == len(out):
                            grown = np.empty((2 * len(out), 2), np.int64)
                            grown[:count] = out
                            out = grown
                        out[count, 0], out[count, 1] = min(p, q), max(p, q)
                        count += 1
    return out[:count].copy()


#: What the springs and the guard need, as arrays of the lattice, fixed between stiffenings.
Lattice = namedtuple("Lattice", "springs k_e c_e rest_length edge_curvature")
#: ``min_sines`` and ``min_jacobians`` (m,) are each cell's guard thresholds (0 and -inf:
#: not guarded).
Cells = namedtuple("Cells", "quads reference_normals min_sines min_jacobians quad_start quad_index")
#: Scalars of one run: stiffnesses relative to the distance springs, which have 1.
Constants = namedtuple("Constants", "dt own_point external orthogonal drag damping contact contact_stiffness "
                                    "max_move min_ratio min_sine min_jacobian")


@njit(cache=True)
def mss_steps(count, x, v, outer, normals, samples, sample_normals, nearest, neighbours, thickness, mass,
              lattice, cells, pairs, constants, held, searched, margin, anchor, slack):
    """Up to ``count`` guarded steps of the mass-spring system, in place.

    Each step first walks every particle's ``nearest`` sample downhill (see
    :func:`follow_nearest`, with its ``anchor`` and ``slack``), then calls
    :func:`mss_step`. Stops early, before a step, once some particle is more than
    ``margin / 2`` away from where it was in ``searched`` (the contact candidates
    ``pairs`` must then be searched again). Returns the number of steps done and the
    depth of each particle before the last one.
    """
    depth = np.zeros(len(x))
    half2 = 0.25 * margin * margin
    for done in range(count):
        for p in range(len(x)):
            dx, dy, dz = _sub(x, p, searched, p)
            if dx * dx + dy * dy + dz * dz > half2:
                return done, depth
        follow_nearest(x, nearest, samples, neighbours, anchor, slack)
        depth = mss_step(x, v, outer, normals, samples, sample_normals, nearest, thickness, mass, lattice, cells,
                         pairs, constants, held)
    return count, depth


@njit(cache=True, fastmath=FAST)
def mss_step(x, v, outer, normals, samples, sample_normals, nearest, thickness, mass, lattice, cells, pairs,
             constants, held):
    """One guarded symplectic Euler step of the mass-spring system, in place.

    ``x`` and ``v`` (n, 3) are updated, ``held`` (n,) bool is set for particles that the
    guard held back. ``samples[nearest]`` and ``sample_normals[nearest]`` are each
    particle's nearest sample of the outer surface and its normal (the tangent plane is
    the orthogonal projection). ``lattice.rest_length`` is the rest length of each spring
    on the outer surface (pretension and slack applied), ``lattice.edge_curvature`` the
    curvature across it times the mean thickness. ``cells.quad_start`` and
    ``cells.quad_index`` list the quads of each node (CSR). Returns the depth of each
    particle below the outer surface, (n,) float array, measured before the step.
    """
    springs, k_e, c_e, rest_length, edge_curvature = lattice
    quads, reference_quad_normals, min_sines, min_jacobians, quad_start, quad_index = cells
    (dt, own_point, external, orthogonal, drag, damping, contact, contact_stiffness, max_move, min_ratio,
     min_sine, min_jacobian) = constants
    n = len(x)
    force = np.zeros((n, 3))
    depth = np.empty(n)
    progress = np.empty(n)            # depth over thickness, for the springs' rest lengths
    for p in range(n):
        f = nearest[p]
        fx, fy, fz = _sub(samples, f, x, p)
        nx, ny, nz = sample_normals[f, 0], sample_normals[f, 1], sample_normals[f, 2]
        dep = fx * nx + fy * ny + fz * nz
        depth[p] = dep
        t = thickness[p]
        progress[p] = dep / t
        vn = v[p, 0] * nx + v[p, 1] * ny + v[p, 2] * nz
        s = -(t - dep) - 0.5 * damping * vn  # distance spring to the tangent plane
        force[p, 0] += s * nx
        force[p, 1] += s * ny
        force[p, 2] += s * nz
        rx, ry, rz = _sub(x, p, outer, p)
        dist = np.sqrt(rx * rx + ry * ry + rz * rz)
        inv = 1.0 / max(dist, 1e-12)
        ex, ey, ez = rx * inv, ry * inv, rz * inv
        ve = v[p, 0] * ex + v[p, 1] * ey + v[p, 2] * ez
        s = own_point * (t - dist) - 0.5 * damping * own_point * ve  # spring to S(u, v)
        force[p, 0] += s * ex
        force[p, 1] += s * ey
        force[p, 2] += s * ez
        ox, oy, oz = normals[p, 0], normals[p, 1], normals[p, 2]
        push = external * max(t - dep, 0.0)
        rn = rx * ox + ry * oy + rz * oz
        force[p, 0] -= push * ox + orthogonal * (rx - rn * ox)
        force[p, 1] -= push * oy + orthogonal * (ry - rn * oy)
        force[p, 2] -= push * oz + orthogonal * (rz - rn * oz)
    for e in range(len(springs)):
        i, j = springs[e, 0], springs[e, 1]
        along = min(max(0.5 * (progress[i] + progress[j]), 0.0), 1.0)
        rest = rest_length[e] * max(1.0 - along * edge_curvature[e], min_ratio)
        dx, dy, dz = _sub(x, j, x, i)
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        inv = 1.0 / max(length, 1e-12)
        ex, ey, ez = dx * inv, dy * inv, dz * inv
        rel = (v[j, 0] - v[i, 0]) * ex + (v[j, 1] - v[i, 1]) * ey + (v[j, 2] - v[i, 2]) * ez
        g = k_e[e] * (length - rest) + c_e[e] * rel
        force[i, 0] += g * ex
        force[i, 1] += g * ey
        force[i, 2] += g * ez
        force[j, 0] -= g * ex
        force[j, 1] -= g * ey
        force[j, 2] -= g * ez
    for c in range(len(pairs)):
        i, j = pairs[c, 0], pairs[c, 1]
        dx, dy, dz = _sub(x, j, x, i)
        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
        if dist < contact:
            g = contact_stiffness * (contact - dist) / max(dist, 1e-12)
            force[i, 0] -= g * dx
            force[i, 1] -= g * dy
            force[i, 2] -= g * dz
            force[j, 0] += g * dx
            force[j, 1] += g * dy
            force[j, 2] += g * dz
    trial = np.empty_like(x)
    for p in range(n):
        m = mass[p]
        for k in range(3):
            v[p, k] += dt * (force[p, k] - drag * m * v[p, k]) / m
        # No particle moves more than a small share of the thickness per step: the
        # springs are non-linear, and this keeps a stiffened patch from blowing up.
        speed = dt * np.sqrt(v[p, 0] ** 2 + v[p, 1] ** 2 + v[p, 2] ** 2)
        limit = max_move * thickness[p]
        if speed > limit:
            for k in range(3):
                v[p, k] *= limit / speed
        for k in range(3):
            trial[p, k] = x[p, k] + dt * v[p, k]
    # The guard: particles of a cell that the move would fold first try half the move,
    # then stay where they are. Holding them back can fold a neighbouring cell, so the
    # cells around them are checked again, round after round until none folds. This
    # ends: every cell was unfolded at ``x``, so a folded one has a corner not yet put
    # back at ``x``, and each round from the second puts at least that one back.
    risky = np.arange(len(quads))
    n_risky = len(quads)
    stamp = np.full(n, -1)
    quad_stamp = np.full(len(quads), -1)
    stuck = np.empty(n, np.int64)
    scratch = np.empty((12, 4))
    round_ = 0
    while True:
        n_stuck = 0
        for r in range(n_risky):
            m = risky[r]
            if min_jacobians[m] > -np.inf and not cell_ok(trial, outer, quads[m], reference_quad_normals[m],
                                                          min_sines[m], min_jacobians[m], scratch):
                for c in range(4):
                    node = quads[m, c]
                    if stamp[node] != round_:
                        stamp[node] = round_
                        stuck[n_stuck] = node
                        n_stuck += 1
        # Two particles of distant parts of the wall may not come closer than half the
        # contact distance (where the contact springs push them apart), unless they are
        # moving apart.
        for c in range(len(pairs)):
            i, j = pairs[c, 0], pairs[c, 1]
            dx, dy, dz = _sub(trial, j, trial, i)
            near = dx * dx + dy * dy + dz * dz
            dx, dy, dz = _sub(x, j, x, i)
            if near < 0.25 * contact * contact and near < dx * dx + dy * dy + dz * dz:
                for node in (i, j):
                    if stamp[node] != round_:
                        stamp[node] = round_
                        stuck[n_stuck] = node
                        n_stuck += 1
        if n_stuck == 0:
            break
        n_risky = 0
        for s in range(n_stuck):
            node = stuck[s]
            share = 0.5 * dt if round_ == 0 else 0.0
            for k in range(3):
                trial[node, k] = x[node, k] + share * v[node, k]
                if round_ > 0:
                    v[node, k] = 0.0
            held[node] = True
            for a in range(quad_start[node], quad_start[node + 1]):
                m = quad_index[a]
                if quad_stamp[m] != round_:
                    quad_stamp[m] = round_
                    risky[n_risky] = m
                    n_risky += 1
        round_ += 1
    x[:] = trial
    return depth


@njit(cache=True)
def greedy_sets(quads, nodes, n, order, start):
    """Each of ``nodes`` (k,) labelled with a set, greedily: no two nodes of a set share a quad.

    Set after set, the nodes not yet labelled are taken in their order, each unless a node of
    one of its quads (``quads[order[start[k]:start[k + 1]] // 4]``, a node -> quads incidence)
    is already in the set. Returns (k,) int array, the sets numbered from 0.
    """
    label = np.full(len(nodes), -1, np.int64)
    taken = np.zeros(n, np.bool_)
    left = len(nodes)
    s = 0
    while left > 0:
        taken[:] = False
        for i in range(len(nodes)):
            k = nodes[i]
            if label[i] >= 0 or taken[k]:
                continue
            label[i] = s
            left -= 1
            for r in range(start[k], start[k + 1]):
                q = order[r] // 4
                for c in range(4):
                    taken[quads[q, c]] = True
        s += 1
    return label
