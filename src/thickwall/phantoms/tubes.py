"""The tube phantoms' geometry: a planar J-shaped centreline and sections swept along it.

:mod:`thickwall.phantoms` turns :func:`tube_mesh` into the ``rectum`` and
``pinched_rectum`` phantoms. All lengths are in millimetres.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["tube_mesh", "rectum_axes", "pinched_axes", "TUBE_LENGTH", "TUBE_RADIUS"]

TUBE_LENGTH = 120.0          # centreline length, tip to tip
TUBE_RADIUS = 15.0           # round section and cap radius
_TUBE_TURN = math.radians(100.0)
_BEND = (15.0, 105.0, 20.0)   # curvature window: start, stop, ramp (plateau 35..85)
_FLAT = (20.0, 100.0, 20.0)   # flattening window (fully flat on the middle third 40..80)


def _smoothstep(t, integral=False):
    """C2 step 6t^5 - 15t^4 + 10t^3 from 0 to 1 on [0, 1], or its integral from 0."""
    t = np.clip(t, 0.0, 1.0)
    return t**4 * (2.5 - 3.0 * t + t * t) if integral else t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


def _window(s, start, stop, ramp):
    """C2 plateau: 0 before ``start``, rises over ``ramp``, 1, falls to 0 at ``stop``."""
    return _smoothstep((s - start) / ramp) * _smoothstep((stop - s) / ramp)


def _window_integral(s, start, stop, ramp):
    """Integral of :func:`_window` from -inf to ``s``."""
    return (ramp * _smoothstep((s - start) / ramp, True) + np.maximum(s - start - ramp, 0.0)
            - ramp * _smoothstep((s - stop + ramp) / ramp, True) - np.maximum(s - stop, 0.0))


def _tube_tangent(s):
    """Unit tangent (..., 3) of the planar J-shaped centreline (x-z plane, starts along +z)."""
    start, stop, ramp = _BEND
    angle = _TUBE_TURN / (stop - start - ramp) * _window_integral(s, start, stop, ramp)
    return np.stack([np.sin(angle), np.zeros_like(angle), np.cos(angle)], axis=-1)


def _centreline(s: np.ndarray, tangent=_tube_tangent) -> np.ndarray:
    """Centreline points (k, 3) at increasing arclengths ``s`` (k,), s[0] = 0 at the origin."""
    nodes, weights = np.polynomial.legendre.leggauss(8)
    mid, half = 0.5 * (s[1:] + s[:-1]), 0.5 * (s[1:] - s[:-1])
    steps = np.einsum("ijk,j->ik", tangent(mid[:, None] + half[:, None] * nodes), weights)
    return np.concatenate([np.zeros((1, 3)), np.cumsum(steps * half[:, None], axis=0)])


def _rotation_minimising_normals(points, tangents, normal0):
    """Normals (k, 3) of the rotation-minimising frame (double reflection, Wang et al. 2008)."""
    normals = np.empty_like(points)
    r = normal0 - np.dot(normal0, tangents[0]) * tangents[0]
    normals[0] = r = r / np.linalg.norm(r)
    for i in range(len(points) - 1):
        v1 = points[i + 1] - points[i]
        c1 = v1 @ v1
        if c1 == 0.0:                 # an open end's ring at the tip itself
            normals[i + 1] = r
            continue
        r_l = r - (2.0 / c1) * (v1 @ r) * v1
        t_l = tangents[i] - (2.0 / c1) * (v1 @ tangents[i]) * v1
        v2 = tangents[i + 1] - t_l
        c2 = v2 @ v2
        r = r_l - (2.0 / c2) * (v2 @ r_l) * v2 if c2 > 1e-30 else r_l
        normals[i + 1] = r = r / np.linalg.norm(r)
    return normals


def _latitudes(n_cap):
    """Latitudes (n_cap - 1,) of a cap's rings, uniform, between the tip and the equator."""
    return np.arange(1, n_cap) * (math.pi / 2.0 / n_cap)


def tube_mesh(semi_axes, ds=0.3, n_theta=256, *, tangent=None, length=TUBE_LENGTH,
              radii=(TUBE_RADIUS, TUBE_RADIUS), open_ends=(False, False)):
    """Sweep the ellipse ``semi_axes(s) -> (a, b)`` along a centreline, with hemispherical caps.

    X(s, theta) = c(s) + a(s) cos(theta) N(s) + b(s) sin(theta) B(s), with (N, B) the
    rotation-minimising frame (N starts as the x axis made normal to the first tangent).
    A capped end of radius R takes the last R mm of centreline: there a = b = R sqrt(1 - x^2),
    sampled uniformly in latitude, with one vertex at the tip and a triangle fan; so
    ``semi_axes`` must be round of radius R where a cap meets it. An open end stops at the
    ring at s = 0 (or ``length``) and leaves a boundary loop there.

    Parameters
    ----------
    semi_axes : callable
        (k,) arclengths -> two (k,) arrays, on [R0, L - R1] (or up to an open end).
    ds : float
        Ring spacing along the body (mm); ``n_theta`` points per ring.
    tangent : callable, optional
        (...) arclengths -> (..., 3) unit tangents; the centreline starts at the origin.
        Default: the rectum phantoms' planar J.
    length : float
        Centreline length, tip to tip (mm).
    radii : (2,) floats
        Cap radii at s = 0 and at s = ``length``.
    open_ends : (2,) bools
        Leave the start / the end open (no cap) instead.

    Returns
    -------
    vertices (p, 3), triangles (m, 3) (outward for the J; orient with the volume's sign),
    volume (float, the swept volume; NaN if an end is open), grid (rings, n_theta, 3),
    line (rings + 2, 3: the centreline at the tips and at every ring)
    """
    tangent = _tube_tangent if tangent is None else tangent
    r0, r1 = (0.0 if o else float(r) for r, o in zip(radii, open_ends))
    n_body = math.ceil((length - r0 - r1) / ds)
    s_body = np.linspace(r0, length - r1, n_body + 1)
    step = s_body[1] - s_body[0]
    lat0, lat1 = (_latitudes(math.ceil(r * math.pi / 2.0 / step)) if r > 0 else np.zeros(0)
                  for r in (r0, r1))
    s_rings = np.concatenate([r0 * (1.0 - np.sin(lat0[::-1])), s_body,
                              length - r1 * (1.0 - np.sin(lat1))])
    a, b = (np.concatenate([r0 * np.cos(lat0[::-1]), x, r1 * np.cos(lat1)])
            for x in semi_axes(s_body))

    s_line = np.concatenate([[0.0], s_rings, [length]])
    line = _centreline(s_line, tangent)
    tangents = tangent(s_line)
    normals = _rotation_minimising_normals(line, tangents, np.array([1.0, 0.0, 0.0]))
    binormals = np.cross(tangents, normals)
    theta = np.linspace(0.0, 2.0 * np.pi, n_theta, endpoint=False)
    grid = (line[1:-1, None, :]
            + (a[:, None] * np.cos(theta))[..., None] * normals[1:-1, None, :]
            + (b[:, None] * np.sin(theta))[..., None] * binormals[1:-1, None, :])

    n_rings = len(s_rings)
    idx = np.arange(n_rings * n_theta).reshape(n_rings, n_theta)
    nxt = np.roll(idx, -1, axis=1)
    pole0, pole1 = n_rings * n_theta, n_rings * n_theta + (not open_ends[0])
    parts = [np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3),
             np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3)]
    tips = []
    if not open_ends[0]:
        parts.append(np.stack([np.full(n_theta, pole0), idx[0], nxt[0]], -1))
        tips.append(0)
    if not open_ends[1]:
        parts.append(np.stack([idx[-1], np.full(n_theta, pole1), nxt[-1]], -1))
        tips.append(-1)
    vertices = np.concatenate([grid.reshape(-1, 3), line[tips]])
    if any(open_ends):
        return vertices, np.concatenate(parts), float("nan"), grid, line

    # Exact volume: sections are centrally symmetric, so V = integral of pi a b ds
    # (the frame's curvature term integrates to zero); the caps are hemispheres.
    nodes, weights = np.polynomial.legendre.leggauss(8)
    edges = np.arange(r0, length - r1 + 0.25, 0.5)
    mid, half = 0.5 * (edges[1:] + edges[:-1]), 0.5 * (edges[1:] - edges[:-1])
    qa, qb = semi_axes((mid[:, None] + half[:, None] * nodes).ravel())
    volume = (float(np.pi * ((qa * qb).reshape(-1, 8) @ weights) @ half)
              + 2.0 / 3.0 * np.pi * (r0**3 + r1**3))
    return vertices, np.concatenate(parts), volume, grid, line


def rectum_axes(s):
    """Semi-axes (a, b) of the rectum's section at arclength ``s``: flattened on the middle third."""
    flat = _window(s, *_FLAT)
    return np.full_like(s, TUBE_RADIUS), TUBE_RADIUS - (TUBE_RADIUS - 8.0) * flat




def pinched_axes(s):
    """The rectum's semi-axes less a Gaussian pinch at s = 60 mm."""
    a, b = rectum_axes(s)
    pinch = np.exp(-(((s - 60.0) / 7.0) ** 2))
    return a - 2.0 * pinch, b - 4.0 * pinch
