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


def _centreline(s: np.ndarray) -> np.ndarray:
    """Centreline points (k, 3) at increasing arclengths ``s`` (k,), s[0] = 0 at the origin."""
    nodes, weights = np.polynomial.legendre.leggauss(8)
    mid, half = 0.5 * (s[1:] + s[:-1]), 0.5 * (s[1:] - s[:-1])
    steps = np.einsum("ijk,j->ik", _tube_tangent(mid[:, None] + half[:, None] * nodes), weights)
    return np.concatenate([np.zeros((1, 3)), np.cumsum(steps * half[:, None], axis=0)])


def _rotation_minimising_normals(points, tangents, normal0):
    """Normals (k, 3) of the rotation-minimising frame (double reflection, Wang et al. 2008)."""
    normals = np.empty_like(points)
    r = normal0 - np.dot(normal0, tangents[0]) * tangents[0]
    normals[0] = r = r / np.linalg.norm(r)
    for i in range(len(points) - 1):
        v1 = points[i + 1] - points[i]
        c1 = v1 @ v1
        r_l = r - (2.0 / c1) * (v1 @ r) * v1
        t_l = tangents[i] - (2.0 / c1) * (v1 @ tangents[i]) * v1
        v2 = tangents[i + 1] - t_l
        c2 = v2 @ v2
        r = r_l - (2.0 / c2) * (v2 @ r_l) * v2 if c2 > 1e-30 else r_l
        normals[i + 1] = r = r / np.linalg.norm(r)
    return normals


def tube_mesh(semi_axes, ds=0.3, n_theta=256):
    """Sweep the ellipse ``semi_axes(s) -> (a, b)`` (given on [R, L - R], round of radius R
    at both ends) along the centreline, with hemispherical caps over the last R mm.

    X(s, theta) = c(s) + a(s) cos(theta) N(s) + b(s) sin(theta) B(s), with (N, B) the
    rotation-minimising frame; in the caps a = b = R sqrt(1 - x^2), sampled uniformly in
    latitude; one vertex at each tip with a triangle fan.
    """
    length, radius = TUBE_LENGTH, TUBE_RADIUS
    n_body = math.ceil((length - 2.0 * radius) / ds)
    s_body = np.linspace(radius, length - radius, n_body + 1)
    n_cap = math.ceil(radius * math.pi / 2.0 / (s_body[1] - s_body[0]))
    lat = np.arange(1, n_cap) * (math.pi / 2.0 / n_cap)
    s_rings = np.concatenate([radius * (1.0 - np.sin(lat[::-1])), s_body,
                              length - radius * (1.0 - np.sin(lat))])
    a, b = (np.concatenate([radius * np.cos(lat[::-1]), x, radius * np.cos(lat)])
            for x in semi_axes(s_body))

    s_line = np.concatenate([[0.0], s_rings, [length]])
    line = _centreline(s_line)
    tangents = _tube_tangent(s_line)
    normals = _rotation_minimising_normals(line, tangents, np.array([1.0, 0.0, 0.0]))
    binormals = np.cross(tangents, normals)
    theta = np.linspace(0.0, 2.0 * np.pi, n_theta, endpoint=False)
    grid = (line[1:-1, None, :]
            + (a[:, None] * np.cos(theta))[..., None] * normals[1:-1, None, :]
            + (b[:, None] * np.sin(theta))[..., None] * binormals[1:-1, None, :])

    n_rings = len(s_rings)
    idx = np.arange(n_rings * n_theta).reshape(n_rings, n_theta)
    nxt = np.roll(idx, -1, axis=1)
    pole0, pole1 = n_rings * n_theta, n_rings * n_theta + 1
    tris = np.concatenate([
        np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3),
        np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3),
        np.stack([np.full(n_theta, pole0), idx[0], nxt[0]], -1),
        np.stack([idx[-1], np.full(n_theta, pole1), nxt[-1]], -1)])
    vertices = np.concatenate([grid.reshape(-1, 3), line[[0, -1]]])

    # Exact volume: sections are centrally symmetric, so V = integral of pi a b ds
    # (the frame's curvature term integrates to zero); the caps are hemispheres.
    nodes, weights = np.polynomial.legendre.leggauss(8)
    edges = np.arange(radius, length - radius + 0.25, 0.5)
    mid, half = 0.5 * (edges[1:] + edges[:-1]), 0.5 * (edges[1:] - edges[:-1])
    qa, qb = semi_axes((mid[:, None] + half[:, None] * nodes).ravel())
    volume = (float(np.pi * ((qa * qb).reshape(-1, 8) @ weights) @ half)
              + 4.0 / 3.0 * np.pi * radius**3)
    return vertices, tris, volume, grid, line


def rectum_axes(s):
    """Semi-axes (a, b) of the rectum's section at arclength ``s``: flattened on the middle third."""
    flat = _window(s, *_FLAT)
    return np.full_like(s, TUBE_RADIUS), TUBE_RADIUS - (TUBE_RADIUS - 8.0) * flat




def pinched_axes(s):
    """The rectum's semi-axes less a Gaussian pinch at s = 60 mm."""
    a, b = rectum_axes(s)
    pinch = np.exp(-(((s - 60.0) / 7.0) ** 2))
    return a - 2.0 * pinch, b - 4.0 * pinch
