"""The fit's linear step: normal equations summed per patch, and their SPD solvers.

With the parameters fixed, the control net minimising the weighted data term plus the
fairing is the solution of sparse normal equations. They are summed from per-patch
moments of the points (no design matrix), with the pole conditions of
:mod:`thickwall.surface.bspline` built into the unknowns; solved by a symmetric SuperLU, then,
as the alternation settles, by conjugate gradients preconditioned with the previous
factorization.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .bspline import BSplineSurface, locate, pole_constraint_matrix, span_polynomials

__all__ = ["NormalEquations", "WarmSolver", "solve_spd"]


def _factor_spd(lhs: sp.spmatrix):
    """Sparse LU of a symmetric positive definite matrix (a SuperLU object).

    SuperLU in symmetric mode (an ordering of A + A^T, diagonal pivots): partial pivoting
    is not needed for an SPD matrix, and on a poorly scaled first system it let the fill
    grow 6x (a 7000-unknown solve took 7 s instead of 0.15 s).
    """
    return splu(lhs.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})


def solve_spd(lhs: sp.spmatrix, rhs: np.ndarray) -> np.ndarray:
    """Solve a sparse symmetric positive definite system."""
    return _factor_spd(lhs).solve(np.ascontiguousarray(rhs))


class WarmSolver:
    """The alternation's systems: later ones by conjugate gradients, preconditioned with an earlier factorization.

    Once the weights and the surface-to-data term are in, the system changes little from one
    alternation to the next, so the last factorization is a near-exact preconditioner: 5-12
    iterations reach a relative residual of 1e-12 (the direct solve's level), 2-3x cheaper than
    a new factorization. Where they do not, the system is factored afresh.
    """

    TOLERANCE = 1e-12
    MOST_ITERATIONS = 25

    def __init__(self):
        self.lu = None
        self.x = None

    def solve(self, lhs: sp.spmatrix, rhs: np.ndarray, warm: bool) -> np.ndarray:
        rhs = np.ascontiguousarray(rhs)
        if warm and self.lu is not None:
            x = _pcg(lhs.tocsr(), rhs, self.lu, self.x, self.TOLERANCE, self.MOST_ITERATIONS)
            if x is not None:
                self.x = x
                return x
        self.lu = _factor_spd(lhs)
        self.x = self.lu.solve(rhs)
        return self.x


def _pcg(A, b, preconditioner, x, tolerance, most):
    """Preconditioned conjugate gradients, one column of ``b`` each; None if not converged in ``most`` steps."""
    x = np.array(x, dtype=np.float64)
    r = b - A @ x
    z = preconditioner.solve(r)
    p = z.copy()
    rz = np.einsum("ij,ij->j", r, z)
    goal = tolerance * np.linalg.norm(b, axis=0)
    for _ in range(most):
        if np.all(np.linalg.norm(r, axis=0) <= goal):
            return x
        q = A @ p
        alpha = rz / np.einsum("ij,ij->j", p, q)
        x += alpha * p
        r -= alpha * q
        z = preconditioner.solve(r)
        rz, previous = np.einsum("ij,ij->j", r, z), rz
        p = z + (rz / previous) * p
    return x if np.all(np.linalg.norm(r, axis=0) <= goal) else None


class NormalEquations:
    """``A^T W A`` and ``A^T W X`` of a spline least-squares fit, without forming ``A``.

    On the patch of a pair of knot spans the 16 non-zero basis functions are products of
    cubics in the local parameters (s, t). So the 16 x 16 block that the patch's points add
    to ``A^T W A`` is a fixed linear function of 49 moments ``sum w s^a t^b`` (a, b <= 6),
    and its part of ``A^T W X`` one of the 48 moments ``sum w x s^a t^b`` (a, b <= 3).
    The moments of all patches are one sparse-dense product over the points (O(n)); the
    blocks go onto the 7 x 7 stencil of each control point, a CSR pattern fixed per net.
    The pole conditions ``T`` then give the system in the free parameters.
    """

    def __init__(self, n_u: int, n_v: int, topology: str):
        self.n_u, self.n_v, self.topology = n_u, n_v, topology
        self.spans_v = n_v - 3
        self.T = pole_constraint_matrix(n_u, n_v, topology)
        self.Tt = self.T.T.tocsr()
        cu, fu = span_polynomials(n_u, True)
        cv, fv = span_polynomials(n_v, False)
        self.cu, self.cv = cu[0], cv  # uniform periodic knots: one polynomial basis for all u spans
        self.eu = _products(cu[0]).reshape(7, 16).T.copy()  # (16 = r r', 7)
        self.ev = _products(cv).reshape(self.spans_v, 7, 16)
        node = (np.mod(fu[:, None] + np.arange(4), n_u)[:, None, :, None] * n_v
                + (fv[:, None] + np.arange(4))[None, :, None, :])  # (n_u, spans_v, r, q)
        self.node = node.reshape(-1)
        offset = np.arange(4)[None, :] - np.arange(4)[:, None] + 3
        # stencil slot of block entry (r, r', q, q') of every patch: node (r, q), offset (r' - r, q' - q)
        self.slots = (node[:, :, :, None, :, None] * 49 + 7 * offset[:, :, None, None]
                      + offset[None, None, :, :]).reshape(-1)
        n_net = n_u * n_v
        i, j = np.divmod(np.arange(n_net), n_v)
        di, dj = np.divmod(np.arange(49), 7)
        col_j = j[:, None] + dj[None, :] - 3
        self.valid = ((col_j >= 0) & (col_j < n_v)).reshape(-1)
        cols = (np.mod(i[:, None] + di[None, :] - 3, n_u) * n_v + col_j).reshape(-1)
        self.indices = cols[self.valid]
        self.indptr = np.concatenate([[0], np.cumsum(self.valid.reshape(n_net, 49).sum(axis=1))])
        self.duplicates = n_u < 7  # offsets -3..3 around a ring of fewer nodes meet twice

    def assemble(self, uv: np.ndarray, weights: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stencil data of ``A^T W A`` ((n_u n_v 49,) floats) and ``A^T W values`` ((n_u n_v, 3)) at ``uv``."""
        n, n_u, spans_v = len(uv), self.n_u, self.spans_v
        iu, s = locate(uv[:, 0], n_u, True)
        iv, t = locate(uv[:, 1], spans_v, False)
        # Column k of `weighted` holds w_k s_k^a in the rows 7 patch_k + a; `right` row k is
        # (t_k^b for b <= 6, then t_k^b x_k for b <= 3), so the product sums per patch.
        ps = _power_columns(s, np.empty((n, 7)))
        ps *= weights[:, None]
        right = np.empty((n, 19))
        _power_columns(t, right[:, :7])
        np.multiply(right[:, :4, None], values[:, None, :], out=right[:, 7:].reshape(n, 4, 3))
        rows = ((iu * spans_v + iv) * 7)[:, None] + np.arange(7)
        weighted = sp.csc_matrix((ps.ravel(), rows.ravel(), np.arange(0, 7 * n + 1, 7)), shape=(7 * n_u * spans_v, n))
        moments = np.asarray(weighted @ right).reshape(n_u, spans_v, 7, 19)
        blocks = np.matmul(np.matmul(self.eu, moments[..., :7]), self.ev)  # (n_u, spans_v, r r', q q')
        gram = np.bincount(self.slots, blocks.reshape(-1), minlength=49 * n_u * self.n_v)
        first = moments[:, :, :4, 7:].reshape(n_u, spans_v, 4, 12)  # (.., a, (b, coordinate))
        # sum_ab cu[a, r] cv[j, b, q] first[i, j, a, b]: first over a, then over b
        along_u = np.matmul(self.cu.T, first).reshape(n_u, spans_v, 4, 4, 3)
        local = np.matmul(self.cv.transpose(0, 2, 1)[None, :, None], along_u).reshape(-1, 3)
        rhs = np.stack([np.bincount(self.node, local[:, c], minlength=n_u * self.n_v) for c in range(3)], axis=1)
        return gram, rhs

    def system(self, gram: np.ndarray, rhs: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
        """The normal equations in the free parameters, from :meth:`assemble`'s output (or sums of it)."""
        n_net = self.n_u * self.n_v
        lhs = sp.csr_matrix((gram[self.valid], self.indices, self.indptr), shape=(n_net, n_net))
        if self.duplicates:
            lhs.sum_duplicates()
        if self.topology == "cylinder":
            return lhs, rhs
        return (self.Tt @ lhs @ self.T).tocsr(), self.Tt @ rhs

    def surface(self, free: np.ndarray) -> BSplineSurface:
        return BSplineSurface((self.T @ free).reshape(self.n_u, self.n_v, 3), self.topology)


def _power_columns(s: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[:, a] = s**a`` for every column ``a`` of ``out`` (n, k)."""
    out[:, 0] = 1.0
    out[:, 1] = s
    for a in range(2, out.shape[1]):
        np.multiply(out[:, a - 1], s, out=out[:, a])
    return out


def _products(coef: np.ndarray) -> np.ndarray:
    """``E[..., a + a', r, r'] = sum coef[..., a, r] coef[..., a', r']`` of power-form bases: (..., 7, 4, 4)."""
    out = np.zeros(coef.shape[:-2] + (7, 4, 4))
    for a in range(4):
        for b in range(4):
            out[..., a + b, :, :] += coef[..., a, :, None] * coef[..., b, None, :]
    return out
