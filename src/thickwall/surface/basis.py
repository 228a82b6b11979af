"""Uniform cubic B-spline bases in one parameter: knot vectors, basis functions, span polynomials.

``u`` around an organ uses a uniform periodic knot vector, ``v`` along it a uniform
clamped one (:mod:`thickwall.surface.bspline`). :func:`basis` evaluates the non-zero basis
functions and their derivatives at any parameters (Cox-de Boor, or a closed form for
uniform knots); :func:`span_polynomials` gives their power form on every knot span,
from which :class:`thickwall.surface.bspline.BSplineSurface` evaluates whole patches.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError

__all__ = ["DEGREE", "periodic_knots", "clamped_knots", "greville_periodic", "basis", "span_polynomials",
           "locate", "powers"]

DEGREE = 3


def periodic_knots(n_ctrl: int, degree: int = DEGREE) -> np.ndarray:
    """Uniform periodic knot vector on [0, 1] for ``n_ctrl`` wrapped control points.

    Returns
    -------
    knots : (n_ctrl + 2 degree + 1,) float array
        ``t_k = (k - degree) / n_ctrl``.
    """
    return (np.arange(n_ctrl + 2 * degree + 1) - degree) / n_ctrl


def clamped_knots(n_ctrl: int, degree: int = DEGREE) -> np.ndarray:
    """Uniform clamped (open) knot vector on [0, 1] for ``n_ctrl`` control points."""
    if n_ctrl < degree + 1:
        raise InputError(f"a clamped spline of degree {degree} needs >= {degree + 1} control points")
    interior = np.linspace(0.0, 1.0, n_ctrl - degree + 1)
    return np.concatenate([np.zeros(degree), interior, np.ones(degree)])


def greville_periodic(n_ctrl: int, degree: int = DEGREE) -> np.ndarray:
    """Greville abscissae of the periodic basis: (n_ctrl,) floats in [0, 1)."""
    return ((np.arange(n_ctrl) - (degree - 1) / 2.0) / n_ctrl) % 1.0


def basis(knots: np.ndarray, x: np.ndarray, n_derivatives: int, periodic_ctrl: int | None = None,
          degree: int = DEGREE) -> tuple[np.ndarray, np.ndarray]:
    """Non-zero B-spline basis functions and their derivatives at ``x``.

    Parameters
    ----------
    knots : (k,) float array
    x : (n,) float array
        Parameters; wrapped into [0, 1) when ``periodic_ctrl`` is given, else clipped to [0, 1].
    n_derivatives : int
        Highest derivative order wanted.
    periodic_ctrl : int or None
        Number of distinct control points of a periodic basis (indices wrap).

    Returns
    -------
    values : (n, n_derivatives + 1, degree + 1) float array
        ``values[:, d, r]`` is the d-th derivative of the r-th non-zero basis function.
    indices : (n, degree + 1) int array
        Control point index of each non-zero basis function.
    """
    x = np.asarray(x, dtype=np.float64)
    if degree == 3 and n_derivatives <= 2:
        if periodic_ctrl is not None:
            return _cubic_from_table(x, n_derivatives, periodic_ctrl, True)
        if _is_uniform_clamped(knots):
            return _cubic_from_table(x, n_derivatives, len(knots) - 4, False)
    return _general(knots, x, n_derivatives, periodic_ctrl, degree)


def _general(knots, x, n_derivatives, periodic_ctrl, degree):
    """Cox-de Boor recursion with derivatives (The NURBS Book, A2.3), vectorised over ``x``."""
    p = degree
    if periodic_ctrl is not None:
        x = np.mod(x, 1.0)
        span = np.floor(x * periodic_ctrl).astype(np.int64) + p
        span = np.minimum(span, periodic_ctrl + p - 1)
    else:
        x = np.clip(x, 0.0, 1.0)
        n_ctrl = len(knots) - p - 1
        span = np.searchsorted(knots, x, side="right") - 1
        span = np.clip(span, p, n_ctrl - 1)
    n = len(x)
    left = np.empty((n, p + 1))
    right = np.empty((n, p + 1))
    ndu = np.empty((n, p + 1, p + 1))  # ndu[:, j, r]: basis (upper) and knot differences (lower)
    ndu[:, 0, 0] = 1.0
    for j in range(1, p + 1):
        left[:, j] = x - knots[span + 1 - j]
        right[:, j] = knots[span + j] - x
        saved = np.zeros(n)
        for r in range(j):
            ndu[:, j, r] = right[:, r + 1] + left[:, j - r]
            with np.errstate(divide="ignore", invalid="ignore"):
                temp = np.where(ndu[:, j, r] != 0, ndu[:, r, j - 1] / ndu[:, j, r], 0.0)
            ndu[:, r, j] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        ndu[:, j, j] = saved
    values = np.zeros((n, n_derivatives + 1, p + 1))
    values[:, 0, :] = ndu[:, :, p]
    for r in range(p + 1):
        a = np.zeros((2, n, p + 1))
        s1, s2 = 0, 1
        a[s1, :, 0] = 1.0
        for k in range(1, n_derivatives + 1):
            d = np.zeros(n)
            rk, pk = r - k, p - k
            if r >= k:
                with np.errstate(divide="ignore", invalid="ignore"):
                    a[s2, :, 0] = np.where(ndu[:, pk + 1, rk] != 0, a[s1, :, 0] / ndu[:, pk + 1, rk], 0.0)
                d = a[s2, :, 0] * ndu[:, rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                with np.errstate(divide="ignore", invalid="ignore"):
                    a[s2, :, j] = np.where(ndu[:, pk + 1, rk + j] != 0,
                                           (a[s1, :, j] - a[s1, :, j - 1]) / ndu[:, pk + 1, rk + j], 0.0)
                d = d + a[s2, :, j] * ndu[:, rk + j, pk]
            if r <= pk:
                with np.errstate(divide="ignore", invalid="ignore"):
                    a[s2, :, k] = np.where(ndu[:, pk + 1, r] != 0, -a[s1, :, k - 1] / ndu[:, pk + 1, r], 0.0)
                d = d + a[s2, :, k] * ndu[:, r, pk]
            values[:, k, r] = d
            s1, s2 = s2, s1
    factor = float(p)
    for k in range(1, n_derivatives + 1):
        values[:, k, :] *= factor
        factor *= p - k
    indices = span[:, None] - p + np.arange(p + 1)[None, :]
    if periodic_ctrl is not None:
        indices = np.mod(indices, periodic_ctrl)
    return values, indices


def _cubic_from_table(x: np.ndarray, n_derivatives: int, n_ctrl: int, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Closed form of :func:`basis` for the uniform cubic cases, from :func:`span_polynomials`."""
    coef, first = span_polynomials(n_ctrl, periodic)
    span, s = locate(x, len(first), periodic)
    values = np.matmul(powers(s, n_derivatives, len(first)), coef[span])
    indices = first[span, None] + np.arange(4)[None, :]
    return values, (np.mod(indices, n_ctrl) if periodic else indices)


def _is_uniform_clamped(knots: np.ndarray) -> bool:
    n_ctrl = len(knots) - 4
    return n_ctrl >= 4 and np.allclose(knots, clamped_knots(n_ctrl))


def span_polynomials(n_ctrl: int, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Power form of the uniform cubic basis on every knot span.

    On span ``k`` (of ``n_spans = n_ctrl`` periodic or ``n_ctrl - 3`` clamped ones) with
    local parameter ``s`` in [0, 1], the ``r``-th non-zero basis function is
    ``sum_a coef[k, a, r] s**a``; it belongs to control point ``first[k] + r``
    (modulo ``n_ctrl`` when periodic).

    Returns
    -------
    coef : (n_spans, 4, 4) float array, read-only
    first : (n_spans,) int array, read-only
    """
    n_spans = n_ctrl if periodic else n_ctrl - 3
    knots = periodic_knots(n_ctrl) if periodic else clamped_knots(n_ctrl)
    h = 1.0 / n_spans
    # Taylor coefficients about each span's midpoint (exact in the recursion), shifted to its start.
    values, indices = _general(knots, (np.arange(n_spans) + 0.5) * h, 3, n_ctrl if periodic else None, DEGREE)
    taylor = values * (h ** np.arange(4) / np.array([1.0, 1.0, 2.0, 6.0]))[None, :, None]
    shift = np.array([[math.comb(a, k) * (-0.5) ** (a - k) for a in range(4)] for k in range(4)])
    coef = np.einsum("ka,nar->nkr", shift, taylor)
    first = indices[:, 0].copy()
    coef.setflags(write=False)
    first.setflags(write=False)
    return coef, first


def locate(x: np.ndarray, n_spans: int, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Knot span (int array) and local parameter in [0, 1] of ``x`` on ``n_spans`` uniform spans of [0, 1].

    ``x`` is wrapped into [0, 1) when ``periodic``, else clipped to [0, 1] (1 is the end of the last span).
    """
    x = np.mod(x, 1.0) if periodic else np.clip(x, 0.0, 1.0)
    t = x * n_spans
    span = np.minimum(t.astype(np.int64), n_spans - 1)
    return span, t - span


def powers(s: np.ndarray, n_derivatives: int, n_spans: int) -> np.ndarray:
    """``d^k/dx^k`` of ``(1, s, s^2, s^3)`` with ``s = x n_spans - span``: (n, n_derivatives + 1, 4) float array."""
    out = np.empty((len(s), n_derivatives + 1, 4))
    out[:, 0, 0] = 1.0
    out[:, 0, 1] = s
    np.multiply(s, s, out=out[:, 0, 2])
    np.multiply(out[:, 0, 2], s, out=out[:, 0, 3])
    for k in range(1, n_derivatives + 1):  # d^k s^a = a! / (a - k)! s^(a - k) n^k
        out[:, k, :k] = 0.0
        for a in range(k, 4):
            np.multiply(out[:, 0, a - k], math.perm(a, k) * float(n_spans) ** k, out=out[:, k, a])
    return out
