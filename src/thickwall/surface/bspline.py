"""Closed tensor-product B-spline surfaces: sphere and cylinder topology.

The surface is ``S(u, v) = sum_ij N_i(u) M_j(v) C_ij`` with cubic B-splines in both
directions. ``u`` in [0, 1) runs around the organ on a uniform *periodic* knot
vector, so the seam is C2 (Splipy's ``periodic=2``). ``v`` in [0, 1] runs along the
organ on a uniform *clamped* knot vector.

* ``topology="cylinder"``: the rows ``v = 0`` and ``v = 1`` are the two open rims
  of a gut segment cut at both ends.
* ``topology="sphere"``: the first and last control rows are collapsed onto one
  pole point each, and the second (and last but one) row lies on a planar ellipse
  about its pole, ``C_i1 = P + a cos(2 pi xi_i) + b sin(2 pi xi_i)`` at the Greville
  abscissae ``xi_i``. Then every tangent ``S_v(u, 0)`` lies in the plane spanned by
  ``a`` and ``b``: the surface has a tangent plane and a well-defined normal at the
  pole (G1), the condition FITPACK's sphere splines satisfy. :mod:`thickwall.surface.fit`
  keeps these constraints; :func:`pole_constraint_matrix` expresses them.

Orientation: ``S_u x S_v`` points out of the organ (the fit guarantees it).

Both knot vectors are uniform, so on every knot span each basis function is one cubic
polynomial (:func:`span_polynomials`). A surface converts its net once into the power
form of every patch and evaluates points and derivatives from it with small batched
matrix products (no sparse matrices, no recursion per point).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .basis import (DEGREE, basis, clamped_knots, greville_periodic, locate, periodic_knots, powers,
                    span_polynomials)
from ..errors import InputError

__all__ = [
    "BSplineSurface",
    "DERIVATIVE_NAMES",
    "basis",
    "periodic_knots",
    "clamped_knots",
    "greville_periodic",
    "pole_constraint_matrix",
    "load",
]

EVALUATION_BLOCK = 16384  # points per block of BSplineSurface.derivative_array

#: Order of the derivatives in :meth:`BSplineSurface.derivative_array`, per highest order.
DERIVATIVE_NAMES = (("S",), ("S", "Sv", "Su"), ("S", "Sv", "Svv", "Su", "Suv", "Suu"))


@dataclass(frozen=True)
class BSplineSurface:
    """A bicubic B-spline surface, periodic in ``u``, clamped in ``v``.

    Attributes
    ----------
    control : (n_u, n_v, 3) float array
        Control net; ``control[i, j]`` multiplies ``N_i(u) M_j(v)``.
    topology : {"sphere", "cylinder"}
        ``sphere``: rows ``j = 0`` and ``j = n_v - 1`` are poles (closed organ);
        ``cylinder``: they are open rims (a segment cut at both ends).
    patches : (n_u * (n_v - 3), 4, 12) float array
        Power form of every patch, derived from ``control`` on construction.
    """

    control: np.ndarray
    topology: str = "sphere"
    patches: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        control = np.array(self.control, dtype=np.float64, order="C", copy=True)
        if control.ndim != 3 or control.shape[2] != 3:
            raise InputError(f"control net must have shape (n_u, n_v, 3), got {control.shape}")
        if control.shape[0] < DEGREE + 1 or control.shape[1] < DEGREE + 1:
            raise InputError(f"control net {control.shape[:2]} is too small for cubic splines")
        if not np.all(np.isfinite(control)):
            raise InputError("control net contains NaN or infinite values")
        if self.topology not in ("sphere", "cylinder"):
            raise InputError(f"topology must be 'sphere' or 'cylinder', got {self.topology!r}")
        control.setflags(write=False)
        object.__setattr__(self, "control", control)
        patches = self._power_form()
        patches.setflags(write=False)
        object.__setattr__(self, "patches", patches)

    @property
    def n_u(self) -> int:
        return self.control.shape[0]

    @property
    def n_v(self) -> int:
        return self.control.shape[1]

    @property
    def knots_u(self) -> np.ndarray:
        return periodic_knots(self.n_u)

    @property
    def knots_v(self) -> np.ndarray:
        return clamped_knots(self.n_v)

    def _bases(self, u, v, n_derivatives):
        bu, iu = basis(self.knots_u, u, n_derivatives, periodic_ctrl=self.n_u)
        bv, iv = basis(self.knots_v, v, n_derivatives)
        return bu, iu, bv, iv

    def _power_form(self) -> np.ndarray:
        """Power form of every patch: (n_u * (n_v - 3), 4, 12) float array.

        On the patch of spans ``(i, j)`` (row ``i * (n_v - 3) + j``) with local parameters
        ``(s, t)`` in [0, 1]^2, ``S = sum_ab s^a t^b patches[row, a, 3 b + c]`` (coordinate ``c``).
        """
        cu, fu = span_polynomials(self.n_u, True)
        cv, fv = span_polynomials(self.n_v, False)
        iu = np.mod(fu[:, None] + np.arange(4), self.n_u)
        iv = fv[:, None] + np.arange(4)
        net = self.control[iu[:, None, :, None], iv[None, :, None, :]]  # (i, j, r, q, coordinate)
        # sum_rq cu[i, a, r] cv[j, b, q] net[i, j, r, q]: first over r, then over q
        along_u = np.matmul(cu[:, None], net.reshape(len(fu), len(fv), 4, 12)).reshape(len(fu), len(fv), 4, 4, 3)
        patches = np.matmul(cv[None, :, None], along_u)  # (i, j, a, b, coordinate)
        return patches.reshape(len(fu) * len(fv), 4, 12)

    def derivatives(self, u: np.ndarray, v: np.ndarray, order: int = 1) -> dict:
        """Point and partial derivatives up to ``order`` (0, 1 or 2).

        Parameters
        ----------
        u, v : (n,) float arrays

        Returns
        -------
        dict of str to (n, 3) float arrays
            Keys ``"S"``, and for order >= 1 ``"Su"``, ``"Sv"``, for order 2 also
            ``"Suu"``, ``"Suv"``, ``"Svv"``.
        """
        values = self.derivative_array(u, v, order)
        return {name: values[:, k] for k, name in enumerate(DERIVATIVE_NAMES[order])}

    def derivative_array(self, u: np.ndarray, v: np.ndarray, order: int = 1) -> np.ndarray:
        """:meth:`derivatives` as one (n, k, 3) float array, in the order of ``DERIVATIVE_NAMES[order]``."""
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        v = np.atleast_1d(np.asarray(v, dtype=np.float64))
        out = np.empty((len(u), len(DERIVATIVE_NAMES[order]), 3))
        # in blocks whose temporaries stay in cache (a 160K-point call in one piece is 1.6x slower per point)
        for start in range(0, len(u), EVALUATION_BLOCK):
            block = slice(start, start + EVALUATION_BLOCK)
            self._derivative_block(u[block], v[block], order, out[block])
        return out

    def _derivative_block(self, u: np.ndarray, v: np.ndarray, order: int, out: np.ndarray) -> None:
        spans_v = self.n_v - 3
        iu, s = locate(u, self.n_u, True)
        iv, t = locate(v, spans_v, False)
        patch = self.patches[iu * spans_v + iv]
        # Contract the powers of s first (to 4 coefficients in t per coordinate and u-derivative),
        # then those of t: small batched matrix products.
        along = np.matmul(powers(s, order, self.n_u), patch).reshape(len(u), order + 1, 4, 3)
        pt = powers(t, order, spans_v)
        start = 0
        for du in range(order + 1):
            count = order + 1 - du
            np.matmul(pt[:, :count], along[:, du], out=out[:, start:start + count])
            start += count

    def evaluate(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Surface points: (n, 3) float array at parameters ``u``, ``v`` of shape (n,)."""
        return self.derivatives(u, v, order=0)["S"]

    def normals(self, u: np.ndarray, v: np.ndarray, derivatives: dict | None = None) -> np.ndarray:
        """Outward unit normals: (n, 3) float array, well defined at the poles too.

        ``derivatives``: :meth:`derivatives` of order >= 1 at the same ``(u, v)``, if at hand.
        """
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        v = np.atleast_1d(np.asarray(v, dtype=np.float64))
        d = self.derivatives(u, v, order=1) if derivatives is None else derivatives
        n = np.cross(d["Su"], d["Sv"])
        norm = np.linalg.norm(n, axis=1)
        singular = norm <= 1e-9 * np.einsum("nk,nk->n", d["Sv"], d["Sv"])
        if np.any(singular):
            # At a pole S_u vanishes; S_u ~ (v - v_pole) S_uv, hence the limit below.
            d2 = self.derivatives(u[singular], v[singular], order=2)
            sign = np.where(v[singular] > 0.5, -1.0, 1.0)
            n[singular] = np.cross(d2["Suv"], d2["Sv"]) * sign[:, None]
            norm = np.linalg.norm(n, axis=1)
        return n / np.maximum(norm, 1e-300)[:, None]

    def principal_curvatures(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Principal curvatures (k1 >= k2), positive where the surface is convex.

        Returns
        -------
        (n, 2) float array, in 1/mm. At a pole the value just beside it is used.
        """
        v = np.clip(np.asarray(v, dtype=float), 1e-4, 1 - 1e-4) if self.topology == "sphere" else v
        d = self.derivatives(u, v, order=2)
        n = np.cross(d["Su"], d["Sv"])
        n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
        E = np.einsum("nk,nk->n", d["Su"], d["Su"])
        F = np.einsum("nk,nk->n", d["Su"], d["Sv"])
        G = np.einsum("nk,nk->n", d["Sv"], d["Sv"])
        # Outward normal: a convex surface curves away from it, so flip the sign of II.
        L = -np.einsum("nk,nk->n", d["Suu"], n)
        M = -np.einsum("nk,nk->n", d["Suv"], n)
        N = -np.einsum("nk,nk->n", d["Svv"], n)
        det = np.maximum(E * G - F * F, 1e-300)
        mean = (E * N - 2 * F * M + G * L) / (2 * det)
        gauss = (L * N - M * M) / det
        root = np.sqrt(np.maximum(mean * mean - gauss, 0.0))
        return np.stack([mean + root, mean - root], axis=1)

    def design_matrix(self, u: np.ndarray, v: np.ndarray, du: int = 0, dv: int = 0) -> sp.csr_matrix:
        """Sparse matrix A with ``A @ control.reshape(-1, 3)`` = the (du, dv) derivative at (u, v).

        Returns
        -------
        (n, n_u * n_v) scipy.sparse.csr_matrix
        """
        bu, iu, bv, iv = self._bases(u, v, max(du, dv))
        n = len(iu)
        values = (bu[:, du, :, None] * bv[:, dv, None, :]).ravel()
        cols = (iu[:, :, None] * self.n_v + iv[:, None, :]).ravel()
        # 16 distinct columns per row (n_u >= 4): the CSR arrays directly, no COO round trip.
        return sp.csr_matrix((values, cols, np.arange(0, 16 * n + 1, 16)), shape=(n, self.n_u * self.n_v))

    def to_dict(self) -> dict:
        """JSON-ready description: degree, knots, periodicity, control net, topology."""
        return {
            "format": "thickwall.bspline",
            "version": 1,
            "topology": self.topology,
            "degree": [DEGREE, DEGREE],
            "periodic": [DEGREE - 1, -1],
            "knots_u": self.knots_u.tolist(),
            "knots_v": self.knots_v.tolist(),
            "shape": [self.n_u, self.n_v],
            "control": self.control.reshape(-1, 3).tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> "BSplineSurface":
        """Inverse of :meth:`to_dict`; raises InputError on anything else."""
        try:
            if data.get("format") != "thickwall.bspline":
                raise InputError("not a thickwall B-spline (key 'format' is not 'thickwall.bspline')")
            n_u, n_v = (int(s) for s in data["shape"])
            control = np.asarray(data["control"], dtype=np.float64).reshape(n_u, n_v, 3)
            surface = cls(control, str(data["topology"]))
            if not np.allclose(data["knots_u"], surface.knots_u) or not np.allclose(data["knots_v"], surface.knots_v):
                raise InputError("only uniform knot vectors are supported")
            return surface
        except InputError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise InputError(f"malformed B-spline description: {err}") from err

    def save(self, path: str | Path) -> Path:
        """Write the surface as JSON (atomically: temporary file, then rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict()))
        tmp.replace(path)
        return path


def load(path: str | Path) -> BSplineSurface:
    """Read a surface written by :meth:`BSplineSurface.save`."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"cannot read B-spline surface {path}: {err}") from err
    return BSplineSurface.from_dict(data)


def pole_constraint_matrix(n_u: int, n_v: int, topology: str) -> sp.csr_matrix:
    """Map free parameters to the control net, imposing the pole conditions.

    For ``topology="sphere"`` the free parameters are the interior rows
    ``j = 2 .. n_v - 3`` followed by ``(P, a, b)`` of the first pole and then of the
    last pole; rows 0/1 and n_v-1/n_v-2 of the net follow from them
    (see the module docstring). For ``"cylinder"`` every control point is free.

    Returns
    -------
    T : (n_u * n_v, n_free) scipy.sparse.csr_matrix
        ``control.reshape(-1, 3) = T @ free`` with ``free`` of shape (n_free, 3).
    """
    if topology == "cylinder":
        return sp.identity(n_u * n_v, format="csr")
    if n_v < 6:
        raise InputError("a sphere-topology spline needs at least 6 control rows")
    interior = n_v - 4
    n_free = n_u * interior + 6
    angles = 2 * np.pi * greville_periodic(n_u)
    rows, cols, vals = [], [], []
    i = np.arange(n_u)
    for jj in range(interior):
        rows.append(i * n_v + jj + 2)
        cols.append(i * interior + jj)
        vals.append(np.ones(n_u))
    for pole, (j0, j1) in enumerate([(0, 1), (n_v - 1, n_v - 2)]):
        base = n_u * interior + 3 * pole
        rows += [i * n_v + j0, i * n_v + j1, i * n_v + j1, i * n_v + j1]
        cols += [np.full(n_u, base), np.full(n_u, base), np.full(n_u, base + 1), np.full(n_u, base + 2)]
        vals += [np.ones(n_u), np.ones(n_u), np.cos(angles), np.sin(angles)]
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n_u * n_v, n_free))
