"""Sample a B-spline into an all-quad outer surface, with O-grid patches at the poles.

A tensor grid in (u, v) degenerates at a pole: its last row of quads become
triangles, and the hexahedra built on them wedges. Each polar cap is therefore
meshed as an O-grid (butterfly) patch: a k x k block of quads in the middle, and a
few rings of quads joining its boundary (4k nodes) to the first row of the main grid
(n_u = 4k nodes). The patch is laid out in a polar chart of the cap
(``rho`` = mean arc length from the pole, ``theta = 2 pi u``), mapped back to (u, v)
and evaluated on the spline, so every node lies exactly on the surface.

::

    main grid rows  ->  o---o---o---o---o          ring (first main row)
                        |   |   |   |   |
                        o---o---o---o---o          transition rings
                         \\  |   |   |  /
                          o-o---o---o-o            k x k block around the pole
"""

from __future__ import annotations

import logging

import numpy as np

from .bspline import BSplineSurface
from ..errors import GeometryError
from ..mesh import QuadSurface

log = logging.getLogger(__name__)

__all__ = ["sample_quads", "dense_samples", "quad_angles", "check_sample_count", "DEFAULT_SPACING", "MAX_SAMPLES"]

DEFAULT_SPACING = 2.0
#: Most points one sampling of a surface may have (each costs about 100 bytes, more downstream).
MAX_SAMPLES = 4_000_000
CAP_CIRCUMFERENCE = 0.7  # a cap starts where a row's spacing would shrink below this share of the wanted one
#: ... or, nearer its pole, where its rim's circumference falls below this share of a flat
#: disc's (2 pi rho): past a hemisphere (0.64 at its equator) the end has become a tube.
DISC = 0.25
#: Rows never come closer than this share of the spacing (where the organ is narrow).
NARROW = 0.5
SQUARE = 0.55  # half-size of the middle block, as a share of the cap radius
ROUNDING = 0.5  # 0: a square middle block, 1: a disc


def _profiles(surface: BSplineSurface, n_u: int = 64, n_v: int = 801):
    """Mean meridian arc length s(v) and row circumference C(v) on a fine grid."""
    u = np.arange(n_u) / n_u
    v = np.linspace(0.0, 1.0, n_v)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    grid = surface.evaluate(uu.ravel(), vv.ravel()).reshape(n_u, n_v, 3)
    steps = np.linalg.norm(np.diff(grid, axis=1), axis=2).mean(axis=0)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    ring = np.linalg.norm(grid - np.roll(grid, -1, axis=0), axis=2).sum(axis=0)
    return v, arc, ring


def check_sample_count(surface: BSplineSurface, spacing: float, what: str | None = None,
                       advice: str = "choose a coarser spacing") -> None:
    """Raise GeometryError if sampling ``surface`` every ``spacing`` mm takes over ``MAX_SAMPLES`` points.

    ``what`` names the sampling in the message (default: ``"sampling every <spacing> mm"``).
    """
    _, arc, ring = _profiles(surface)
    _check_count(arc, ring, spacing, what, advice)


def _check_count(arc, ring, spacing, what=None, advice="choose a coarser spacing"):
    count = (ring.max() / spacing + 1) * (arc[-1] / spacing + 1)
    if not count <= MAX_SAMPLES:
        raise GeometryError(f"{what or f'sampling every {spacing:.3g} mm'} would take about {count:.2g} points on an "
                            f"organ {arc[-1]:.0f} mm long, more than {MAX_SAMPLES:.2g}; {advice}")


def _grid_rows(v_table, arc, v_start, v_end, step):
    """v values of rows between v_start and v_end, ``step`` (mm, a number or one per
    ``v_table`` entry) apart along the mean meridian."""
    step = np.broadcast_to(np.asarray(step, dtype=np.float64), np.shape(arc))
    if np.all(step == step[0]):
        w = arc / step[0]
    else:   # rows uniform in w = integral of ds / step
        w = np.concatenate([[0.0], np.cumsum(np.diff(arc) * 0.5 * (1.0 / step[1:] + 1.0 / step[:-1]))])
    w0, w1 = np.interp([v_start, v_end], v_table, w)
    count = max(1, int(round(w1 - w0)))
    return np.interp(np.linspace(w0, w1, count + 1), w, v_table)


def _row_steps(ring, n_u, spacing):
    """Row spacing (mm) along the organ: ``spacing`` where a row's quads are at least
    ``CAP_CIRCUMFERENCE`` of it wide, closer (down to ``NARROW`` of it) where they are
    narrower, so that a tube whose radius falls (27 -> 12 mm along a colon) keeps quads of
    an aspect near one on its narrow end."""
    return spacing * np.clip(ring / (CAP_CIRCUMFERENCE * n_u * spacing), NARROW, 1.0)


def _cap_rows(arc, ring, n_u, spacing):
    """Indices into the profile where the north and the south caps end.

    A cap ends at the first row (from its pole) whose quads are ``CAP_CIRCUMFERENCE`` of the
    spacing wide, or, at least two quads from the pole, where its rim's circumference is
    below ``DISC`` of a flat disc's: on an organ whose girth varies along it (a colon's
    12 mm rectum against its 27 mm caecum) the narrow end never reaches the first width,
    and a cap spread over hundreds of millimetres of tube folds the wall.
    """
    wide = ring >= CAP_CIRCUMFERENCE * n_u * spacing
    ends = []
    for rho in (arc, arc[-1] - arc):
        tube = (ring < DISC * 2.0 * np.pi * rho) & (rho >= 2.0 * spacing)
        ends.append(np.flatnonzero(wide | tube))
    north, south = ends
    if len(north) == 0 or len(south) == 0 or south[-1] <= north[0]:
        i = int(np.argmax(ring))
        return max(i - 1, 1), min(i + 1, len(arc) - 2)
    return int(north[0]), int(south[-1])


def _cap(k: int, n_layers: int, radius: float):
    """Chart coordinates and quads of an O-grid disc whose rim has 4k nodes.

    Returns
    -------
    inner : (m, 2) float array
        Chart points of the middle block and the transition rings (rim excluded).
    quads : (q, 4) int array
        Indices into ``inner`` and, offset by ``len(inner)``, into the rim nodes.
    """
    xi = np.linspace(-1.0, 1.0, k + 1)
    gx, gy = np.meshgrid(xi, xi, indexing="ij")
    disc = np.stack([gx * np.sqrt(1 - gy**2 / 2), gy * np.sqrt(1 - gx**2 / 2)], axis=-1)
    block = SQUARE * radius * ((1 - ROUNDING) * np.stack([gx, gy], axis=-1) + ROUNDING * disc)
    block_id = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
    # Boundary of the block, counter-clockwise from the corner (1, 1), at angle pi/4.
    t = np.arange(k)
    bi = np.concatenate([k - t, np.zeros(k, int), t, np.full(k, k)])
    bj = np.concatenate([np.full(k, k), k - t, np.zeros(k, int), t])
    boundary_id = block_id[bi, bj]
    angles = np.pi / 4 + 2 * np.pi * np.arange(4 * k) / (4 * k)
    rim = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    points = [block.reshape(-1, 2)]
    rings = [boundary_id]
    next_id = (k + 1) ** 2
    for layer in range(1, n_layers):
        f = layer / n_layers
        points.append((1 - f) * block[bi, bj] + f * rim)
        rings.append(next_id + np.arange(4 * k))
        next_id += 4 * k
    rings.append(next_id + np.arange(4 * k))  # the rim, numbered after the inner points
    quads = [np.stack([block_id[:-1, :-1], block_id[1:, :-1], block_id[1:, 1:], block_id[:-1, 1:]], -1).reshape(-1, 4)]
    for a, b in zip(rings[:-1], rings[1:]):
        quads.append(np.stack([a, np.roll(a, -1), np.roll(b, -1), b], axis=1))
    return np.concatenate(points), np.concatenate(quads)


def quad_angles(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Interior angle at each corner of each quad, in degrees: (m, 4) float array."""
    p = points[quads]
    prev = np.roll(p, 1, axis=1) - p
    nxt = np.roll(p, -1, axis=1) - p
    cos = np.einsum("mck,mck->mc", prev, nxt) / (np.linalg.norm(prev, axis=2) * np.linalg.norm(nxt, axis=2) + 1e-300)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def sample_quads(surface: BSplineSurface, spacing: float = DEFAULT_SPACING) -> QuadSurface:
    """All-quad mesh of ``surface`` with edges of about ``spacing`` mm.

    Parameters
    ----------
    surface : BSplineSurface
    spacing : float
        Wanted edge length (mm).

    Returns
    -------
    QuadSurface
        Outward-oriented quads; ``uv`` holds every node's parameters. For a
        sphere-topology surface it is closed (every edge shared by two quads).
    """
    if not np.isfinite(spacing) or spacing <= 0:
        raise GeometryError(f"spacing must be a positive length in mm, got {spacing}")
    v_table, arc, ring = _profiles(surface)
    if arc[-1] < 4 * spacing:
        raise GeometryError(f"spacing {spacing} mm is too coarse for an organ {arc[-1]:.1f} mm long")
    _check_count(arc, ring, spacing)
    closed = surface.topology == "sphere"
    n_u = int(round(ring.max() / spacing))
    n_u = max(8, 4 * int(round(n_u / 4))) if closed else max(8, n_u)
    uv_parts, quad_parts, offset = [], [], 0
    steps = _row_steps(ring, n_u, spacing)
    if closed:
        north, south = _cap_rows(arc, ring, n_u, spacing)
        rows = _grid_rows(v_table, arc, v_table[north], v_table[south], steps)
    else:
        rows = _grid_rows(v_table, arc, 0.0, 1.0, steps)
    uu, vv = np.meshgrid(np.arange(n_u) / n_u, rows, indexing="ij")
    main_uv = np.stack([uu.T.ravel(), vv.T.ravel()], axis=1)  # row-major: row r, column j
    main_id = np.arange(len(main_uv)).reshape(len(rows), n_u)
    uv_parts.append(main_uv)
    quad_parts.append(np.stack([main_id[:-1], np.roll(main_id[:-1], -1, 1), np.roll(main_id[1:], -1, 1),
                                main_id[1:]], -1).reshape(-1, 4))
    offset = len(main_uv)
    if closed:
        k = n_u // 4
        for pole_row, v_ring in ((0, rows[0]), (len(rows) - 1, rows[-1])):
            s_pole = 0.0 if pole_row == 0 else arc[-1]
            radius = abs(np.interp(v_ring, v_table, arc) - s_pole)
            n_layers = max(1, int(round((1 - SQUARE) * radius / spacing)))
            chart, quads = _cap(k, n_layers, radius)
            rho = np.linalg.norm(chart, axis=1)
            theta = np.arctan2(chart[:, 1], chart[:, 0])
            s_node = rho if pole_row == 0 else arc[-1] - rho
            u_node = np.mod((theta - np.pi / 4) / (2 * np.pi), 1.0)
            u_node[u_node >= 1.0] = 0.0  # np.mod(-tiny, 1) rounds to 1
            cap_uv = np.stack([u_node, np.interp(s_node, arc, v_table)], 1)
            ids = np.concatenate([offset + np.arange(len(chart)), main_id[pole_row]])
            uv_parts.append(cap_uv)
            quad_parts.append(ids[quads])
            offset += len(chart)
    uv = np.concatenate(uv_parts)
    quads = np.concatenate(quad_parts)
    points = surface.evaluate(uv[:, 0], uv[:, 1])
    normals = surface.normals(uv[:, 0], uv[:, 1])
    quads = _orient(points, normals, quads)
    log.info("sampled %d quads (%d around, %d rows) at %.2f mm", len(quads), n_u, len(rows), spacing)
    return QuadSurface(points, quads, normals, uv)


def _orient(points, normals, quads):
    """Reverse every quad whose right-hand normal points into the organ."""
    p = points[quads]
    face = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    inward = np.einsum("mk,mk->m", face, normals[quads].sum(axis=1)) < 0
    quads = quads.copy()
    quads[inward] = quads[inward][:, ::-1]
    return quads


def dense_samples(surface: BSplineSurface, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples of ``surface`` about ``spacing`` mm apart (closer near the poles).

    Returns
    -------
    points : (r, 3) float array
    normals : (r, 3) float array
        Outward unit normals.
    uv : (r, 2) float array
    """
    v_table, arc, ring = _profiles(surface)
    _check_count(arc, ring, spacing)
    n_u = max(16, int(np.ceil(ring.max() / spacing)))
    rows = _grid_rows(v_table, arc, 0.0, 1.0, spacing)
    uu, vv = np.meshgrid(np.arange(n_u) / n_u, rows, indexing="ij")
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
    return surface.evaluate(uv[:, 0], uv[:, 1]), surface.normals(uv[:, 0], uv[:, 1]), uv
