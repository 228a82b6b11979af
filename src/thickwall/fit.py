"""Fit a closed B-spline surface to a noisy organ point cloud.

The energy is the paper's bidirectional one: the squared distance of every data
point to the surface (at its foot point) plus, with a small weight, the squared
distance of uniform surface samples to their nearest data point (which keeps the
surface from bulging where the data have holes). Instead of steepest descent we
alternate two exact steps, each of which lowers the energy:

1. with the parameters fixed, a sparse *linear* least-squares solve for the
   control net (the pole conditions of :mod:`thickwall.bspline` are linear, so they
   are built into the unknowns), with Tukey biweights that drop the erroneous
   points and a light second-difference fairing term;
2. with the surface fixed, foot-point re-projection of every data point
   (nearest dense sample, then damped Gauss-Newton steps).

The knot count follows from the data: about ``POINTS_PER_CONTROL`` points per
control point, capped by the organ's size.

Cost (a 40K-point organ in about 0.4 s): the normal equations are summed from
per-patch moments of the points (:class:`_NormalEquations`, no design matrix); from
the third alternation on they are solved by conjugate gradients preconditioned with
the previous factorization; the projection evaluates the surface from its patches'
power form and takes further Gauss-Newton steps only for feet that still move.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from .bspline import BSplineSurface, greville_periodic, locate, pole_constraint_matrix, span_polynomials
from .errors import FitError, GeometryError
from .parameterise import parameterise

log = logging.getLogger(__name__)

__all__ = ["FitResult", "fit_surface", "fit_parameters", "project", "dense_grid", "surface_volume", "distance_stats"]

POINTS_PER_CONTROL = 30
POLE_SMOOTHING = 10.0  # weight of the C2 pole condition, relative to the data term
NOISE_REFERENCE = 0.1  # noise (times the control spacing) that gets the full fairing weight
CROWD_SHARE = 0.1  # least share of the fairing kept where control points crowd
FIRST_NOISE_SHARE = 0.05  # fairing share of the first solve, before the noise is known
TUKEY_FLOOR = 0.25  # times the control spacing
MIN_POINTS = 500
TWO_SIDED_GRID = 2  # surface samples per control spacing of the surface-to-data term


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit_surface`.

    Attributes
    ----------
    surface : BSplineSurface
    uv : (n, 2) float array
        Foot-point parameters of the data points.
    residuals : (n,) float array
        Signed distance of each data point to the surface along the normal (mm).
    weights : (n,) float array
        Final robust weights; 0 marks a point treated as erroneous.
    report : dict
        Errors both ways (RMS, 95th percentile, max, mean squared) and timings.
    """

    surface: BSplineSurface
    uv: np.ndarray
    residuals: np.ndarray
    weights: np.ndarray
    report: dict = field(default_factory=dict)


def dense_grid(surface: BSplineSurface, n_u: int, n_v: int) -> np.ndarray:
    """Parameters of a regular ``n_u x n_v`` grid: (n_u * n_v, 2) float array (v includes 0 and 1)."""
    u = np.arange(n_u) / n_u
    v = np.linspace(0.0, 1.0, n_v)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def surface_volume(surface: BSplineSurface, order: int = 4) -> float:
    """Enclosed volume (mm^3) of a sphere-topology surface.

    ``V = 1/3 \u222b\u222b S . (S_u x S_v) du dv`` by Gauss-Legendre quadrature on every knot span.
    """
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = (x + 1) / 2, w / 2
    spans_u, spans_v = surface.n_u, surface.n_v - 3
    u = ((np.arange(spans_u)[:, None] + x[None, :]) / spans_u).ravel()
    v = ((np.arange(spans_v)[:, None] + x[None, :]) / spans_v).ravel()
    wu = np.tile(w, spans_u) / spans_u
    wv = np.tile(w, spans_v) / spans_v
    uu, vv = np.meshgrid(u, v, indexing="ij")
    d = surface.derivatives(uu.ravel(), vv.ravel(), order=1)
    integrand = np.einsum("nk,nk->n", d["S"], np.cross(d["Su"], d["Sv"]))
    return float(np.sum(integrand * np.outer(wu, wv).ravel()) / 3.0)


def project(surface: BSplineSurface, points: np.ndarray, uv_start: np.ndarray | None = None,
            iterations: int = 3, grid_factor: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Foot points of ``points`` on ``surface``.

    Parameters
    ----------
    points : (n, 3) float array
    uv_start : (n, 2) float array, optional
        Guesses (the previous foot points); the nearest sample of a dense grid is
        used where it is closer.
    iterations : int
        Most damped Gauss-Newton steps; a point stops earlier once its next step would
        move its foot by less than 1e-5 of the control net's extent.
    grid_factor : int
        Dense grid samples per knot span in each direction.

    Returns
    -------
    uv : (n, 2) float array
    closest : (n, 3) float array
        ``surface.evaluate(*uv.T)``.
    """
    uv, jet = _project(surface, points, uv_start, iterations, grid_factor)
    return uv, np.ascontiguousarray(jet[:, 0])


def _project(surface, points, uv_start=None, iterations=3, grid_factor=3):
    """:func:`project`, returning ``surface.derivative_array(*uv.T, 1)`` (S, S_v, S_u) at the foot points."""
    n = len(points)
    grid = dense_grid(surface, grid_factor * surface.n_u, grid_factor * surface.n_v)
    grid_dist, nearest = cKDTree(surface.evaluate(grid[:, 0], grid[:, 1])).query(points)
    if uv_start is None:
        uv = grid[nearest]
        jet = surface.derivative_array(uv[:, 0], uv[:, 1], order=1)
        distance = grid_dist
    else:
        uv = np.array(uv_start, dtype=np.float64)
        jet = surface.derivative_array(uv[:, 0], uv[:, 1], order=1)
        distance = np.linalg.norm(jet[:, 0] - points, axis=1)
        cold = np.flatnonzero(distance >= grid_dist)
        if cold.size:
            uv[cold] = grid[nearest[cold]]
            jet[cold] = surface.derivative_array(uv[cold, 0], uv[cold, 1], order=1)
            distance[cold] = grid_dist[cold]
    err = distance * distance
    # A point whose next step would move its foot by less than this has converged.
    tol2 = (1e-5 * float(np.ptp(surface.control.reshape(-1, 3), axis=0).max())) ** 2
    damping = np.full(n, 1e-3)
    active = np.arange(n)
    for _ in range(iterations):
        every = active.size == n
        du, dv, step2 = _gauss_newton_step(jet if every else jet[active], points if every else points[active],
                                           damping if every else damping[active])
        moving = step2 > tol2
        active, du, dv = active[moving], du[moving], dv[moving]
        if not active.size:
            break
        trial = np.stack([np.mod(uv[active, 0] + du, 1.0), np.clip(uv[active, 1] + dv, 0.0, 1.0)], axis=1)
        jet_t = surface.derivative_array(trial[:, 0], trial[:, 1], order=1)
        err_t = np.einsum("nk,nk->n", jet_t[:, 0] - points[active], jet_t[:, 0] - points[active])
        better = err_t < err[active]
        won = active[better]
        uv[won] = trial[better]
        err[won] = err_t[better]
        jet[won] = jet_t[better]
        damping[active] = np.where(better, damping[active] * 0.3, damping[active] * 10.0)
    return uv, jet


def _gauss_newton_step(jet, points, damping):
    """Damped Gauss-Newton step ``(du, dv)`` towards the foot points, and ``|du S_u + dv S_v|^2``."""
    r, sv, su = jet[:, 0] - points, jet[:, 1], jet[:, 2]
    e11 = np.einsum("nk,nk->n", su, su)
    a12 = np.einsum("nk,nk->n", su, sv)
    e22 = np.einsum("nk,nk->n", sv, sv)
    g1, g2 = np.einsum("nk,nk->n", su, r), np.einsum("nk,nk->n", sv, r)
    mu = damping * (e11 + e22 + 1e-12)
    a11, a22 = e11 + mu, e22 + mu
    det = a11 * a22 - a12 * a12
    du = -(a22 * g1 - a12 * g2) / det
    dv = -(a11 * g2 - a12 * g1) / det
    return du, dv, du * du * e11 + 2 * du * dv * a12 + dv * dv * e22


def distance_stats(distances: np.ndarray) -> dict:
    """RMS, mean squared, 95th percentile and max of unsigned distances (mm)."""
    a = np.abs(np.asarray(distances, dtype=float))
    return {"rms": float(np.sqrt(np.mean(a * a))), "mean_squared": float(np.mean(a * a)),
            "p95": float(np.percentile(a, 95)), "max": float(a.max()), "n": int(a.size)}


def _fairing_matrix(n_u: int, n_v: int, row_weights: np.ndarray) -> sp.csr_matrix:
    """Second differences of the control net around (cyclic, weighted per row) and along.

    Near a pole the control points of a row crowd together, so the same data noise
    makes them jitter; ``row_weights`` (n_v,) restores a physical scale there.
    """
    d2u = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n_u, n_u)).tolil()
    d2u[0, n_u - 1] = 1
    d2u[n_u - 1, 0] = 1
    d2v = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n_v - 2, n_v))
    around = sp.kron(d2u.tocsr(), sp.diags(np.sqrt(row_weights)))
    return sp.vstack([around, sp.kron(sp.identity(n_u), d2v)]).tocsr()


def _pole_curvature_matrix(n_u: int, n_v: int) -> sp.csr_matrix:
    """Penalise second derivatives at the poles that a smooth (C2) pole cannot have.

    Near a pole a smooth surface reads ``P + a x + b y + q(x, y)`` in the polar chart
    ``(x, y) = v (cos 2 pi u, sin 2 pi u)``; its quadratic part ``q`` holds only the
    Fourier modes 0 and 2 in ``u``. Any other mode of ``C_i2 - 2 C_i1 + C_i0`` is a
    cone-like kink of unbounded curvature.
    """
    theta = 2 * np.pi * greville_periodic(n_u)
    modes = np.stack([np.ones(n_u), np.cos(2 * theta), np.sin(2 * theta)], axis=1)
    q, _ = np.linalg.qr(modes)
    keep_out = sp.csr_matrix(np.eye(n_u) - q @ q.T)
    blocks = []
    for rows in ((0, 1, 2), (n_v - 1, n_v - 2, n_v - 3)):
        second = sp.csr_matrix((np.tile([1.0, -2.0, 1.0], n_u),
                                (np.repeat(np.arange(n_u), 3), (np.arange(n_u)[:, None] * n_v + np.array(rows)).ravel())),
                               shape=(n_u, n_u * n_v))
        blocks.append(keep_out @ second)
    return sp.vstack(blocks).tocsr()


def _row_weights(param, n_u: int, n_v: int, spacing: float) -> np.ndarray:
    """(spacing / distance between neighbouring control points of each row)^2, in [1, 1e4]."""
    greville_v = np.clip((np.arange(n_v) - 1.0) / (n_v - 3), 0.0, 1.0)
    radius = np.interp(greville_v, param.centreline_v, param.radii)
    row_spacing = 2 * np.pi * np.maximum(radius, 1e-9) / n_u
    return np.clip((spacing / row_spacing) ** 2, 1.0, 1e4)  # 1 where the row is not crowded


def _tukey(residuals: np.ndarray, floor: float) -> np.ndarray:
    """Tukey biweights; ``floor`` (mm) keeps noise-free data from being trimmed by model error."""
    scale = 1.4826 * np.median(np.abs(residuals))
    c = max(4.685 * scale, floor)
    return np.where(np.abs(residuals) < c, (1 - (residuals / c) ** 2) ** 2, 0.0)


def _control_counts(param, n_points: int, control_spacing: float | None) -> tuple[int, int, float]:
    circumference = 2 * np.pi * float(np.max(param.radii))
    area = param.length * 2 * np.pi * float(np.mean(param.radii))
    if control_spacing is None:
        control_spacing = np.sqrt(area * POINTS_PER_CONTROL / n_points)
        control_spacing = min(control_spacing, param.length / 8, circumference / 16)
    n_u = int(np.clip(round(circumference / control_spacing), 8, 400))
    n_v = int(np.clip(round(param.length / control_spacing) + 3, 8, 400))
    return n_u, n_v, float(control_spacing)


def fit_surface(points: np.ndarray, topology: str = "sphere", rims=None, control_spacing: float | None = None,
                iterations: int = 12, fairing: float = 0.1, two_sided: float = 0.1,
                progress=None) -> FitResult:
    """Fit a closed bicubic B-spline to ``points``.

    Parameters
    ----------
    points : (n, 3) float array
        The organ's surface points (mm), noisy, with erroneous ones.
    topology : {"sphere", "cylinder"}
    rims : pair of (k, 3) float arrays, optional
        Cut rims of a cylinder-topology segment.
    control_spacing : float, optional
        Distance between control points (mm); chosen from the data when omitted.
    iterations : int
        Most alternations of solve and re-projection; stops earlier on convergence.
    fairing : float
        Weight of the second-difference fairing term, relative to the data term, for
        noisy data; it is scaled down with the estimated noise (to 0.1 % for clean data).
    two_sided : float
        Weight of the surface-to-data term relative to the data-to-surface one.
    progress : callable(step: int, total: int, message: str), optional

    Returns
    -------
    FitResult
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise GeometryError(f"points must have shape (n, 3), got {points.shape}")
    if len(points) < MIN_POINTS:
        raise GeometryError(f"only {len(points)} points; at least {MIN_POINTS} are needed for a surface fit")
    t0 = time.perf_counter()
    param = parameterise(points, topology, rims)
    t_param = time.perf_counter() - t0
    n_u, n_v, spacing = _control_counts(param, len(points), control_spacing)
    # The alternation runs on the points in the order of their starting patches: neighbours
    # on the surface are neighbours in memory (kd-tree queries, gathers); the results are
    # put back in the caller's order.
    order = np.argsort(_patch_index(param.uv, n_u, n_v), kind="stable")
    sorted_points, uv = points[order], param.uv[order]
    row_weights = _row_weights(param, n_u, n_v, spacing)
    tree = cKDTree(sorted_points)
    args = (sorted_points, tree, n_u, n_v, spacing, row_weights, topology, iterations, fairing, two_sided, progress)
    fitted = _alternate(uv, *args)
    inside_out, volume = _orientation(fitted.surface)
    if inside_out:
        log.info("parameterisation came out inside-out; mirroring u")
        uv[:, 0] = np.mod(-uv[:, 0], 1.0)
        fitted = _alternate(uv, *args)
        volume = _orientation(fitted.surface)[1]
    surface, n_iter = fitted.surface, fitted.iterations
    inlier = fitted.weights > 0
    grid = dense_grid(surface, TWO_SIDED_GRID * n_u, TWO_SIDED_GRID * n_v)
    back = _nearest_inliers(tree, sorted_points, inlier, surface.evaluate(grid[:, 0], grid[:, 1]))[0]
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    uv, weights, residuals = fitted.uv[rank], fitted.weights[rank], fitted.residuals[rank]
    inlier = inlier[rank]
    report = {
        "topology": topology,
        "control_net": [n_u, n_v],
        "control_spacing_mm": spacing,
        "iterations": n_iter,
        "points": int(len(points)),
        "erroneous_points": int(np.sum(~inlier)),
        "distance": "foot-point (orthogonal) distance, data point -> fitted surface; "
                    "and fitted-surface sample -> nearest data point",
        "data_to_surface_inliers": distance_stats(residuals[inlier]),
        "data_to_surface_all": distance_stats(residuals),
        "surface_to_data": distance_stats(back),
        "seconds_parameterise": t_param,
        "seconds_total": time.perf_counter() - t0,
    }
    if volume is not None:
        report["volume_mm3"] = volume
    log.info("fit %dx%d control net in %d iterations, rms %.3f mm (%.2f s)", n_u, n_v, n_iter,
             report["data_to_surface_inliers"]["rms"], report["seconds_total"])
    return FitResult(surface, uv, residuals, weights, report)


def _patch_index(uv: np.ndarray, n_u: int, n_v: int) -> np.ndarray:
    """Index of the knot-span patch that holds each parameter pair: (n,) int array."""
    return locate(uv[:, 0], n_u, True)[0] * (n_v - 3) + locate(uv[:, 1], n_v - 3, False)[0]


def _orientation(surface: BSplineSurface) -> tuple[bool, float | None]:
    """Whether ``S_u x S_v`` points into the organ (the normals must point out), and the
    enclosed volume it was judged by (sphere topology; None for a tube)."""
    if surface.topology == "sphere":
        volume = surface_volume(surface)
        return volume < 0, volume
    # An open tube: normals must point away from the centre of their own ring.
    uv = dense_grid(surface, 32, 17)
    points = surface.evaluate(uv[:, 0], uv[:, 1]).reshape(32, 17, 3)
    normals = surface.normals(uv[:, 0], uv[:, 1]).reshape(32, 17, 3)
    return float(np.sum((points - points.mean(axis=0)) * normals)) < 0, None


def _nearest_inliers(tree: cKDTree, points: np.ndarray, inlier: np.ndarray, queries: np.ndarray):
    """Distance to and index of the nearest inlier point of every query, from a tree of all the points."""
    dist, near = tree.query(queries)
    wrong = np.flatnonzero(~inlier[near])
    if wrong.size:
        k = min(8, len(points))
        dk, nk = tree.query(queries[wrong], k)
        dk, nk = dk.reshape(len(wrong), k), nk.reshape(len(wrong), k)
        good = inlier[nk]
        first = np.argmax(good, axis=1)
        found = good[np.arange(len(wrong)), first]
        dist[wrong[found]] = dk[found, first[found]]
        near[wrong[found]] = nk[found, first[found]]
        rest = wrong[~found]
        if rest.size:  # all k nearest are erroneous: search the inliers alone
            inliers = np.flatnonzero(inlier)
            dist[rest], nearest = cKDTree(points[inliers]).query(queries[rest])
            near[rest] = inliers[nearest]
    return dist, near


def fit_parameters(points: np.ndarray, uv: np.ndarray, n_u: int, n_v: int, topology: str,
                   fairing: float = 1e-4) -> BSplineSurface:
    """One linear least-squares fit of points whose parameters are known.

    Parameters
    ----------
    points : (n, 3) float array
    uv : (n, 2) float array
    n_u, n_v : int
        Size of the control net.

    Returns
    -------
    BSplineSurface
    """
    normal = _NormalEquations(n_u, n_v, topology)
    fair = _fairing_matrix(n_u, n_v, np.ones(n_v)) @ normal.T
    lhs, rhs = normal.system(*normal.assemble(np.asarray(uv, dtype=np.float64), np.ones(len(uv)), points))
    lhs = lhs + (fairing * lhs.diagonal().mean()) * (fair.T @ fair)
    return normal.surface(_solve_spd(lhs, rhs))


def _factor_spd(lhs: sp.spmatrix):
    """Sparse LU of a symmetric positive definite matrix (a SuperLU object).

    SuperLU in symmetric mode (an ordering of A + A^T, diagonal pivots): partial pivoting
    is not needed for an SPD matrix, and on a poorly scaled first system it let the fill
    grow 6x (a 7000-unknown solve took 7 s instead of 0.15 s).
    """
    return splu(lhs.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})


def _solve_spd(lhs: sp.spmatrix, rhs: np.ndarray) -> np.ndarray:
    """Solve a sparse symmetric positive definite system."""
    return _factor_spd(lhs).solve(np.ascontiguousarray(rhs))


class _WarmSolver:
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


class _NormalEquations:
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


class _Alternation(NamedTuple):
    """What :func:`_alternate` returns."""

    surface: BSplineSurface
    uv: np.ndarray
    weights: np.ndarray
    residuals: np.ndarray  # signed, along the normal, at the final foot points
    iterations: int


def _alternate(uv, points, tree, n_u, n_v, spacing, row_weights, topology, iterations, fairing, two_sided, progress):
    normal = _NormalEquations(n_u, n_v, topology)
    T = normal.T
    fair = _fairing_matrix(n_u, n_v, np.ones(n_v)) @ T
    fair_normal = (fair.T @ fair).tocsc()
    # Where a row's control points crowd (near a pole) data are scarce per control
    # point even without noise, so that part of the fairing does not fade with the noise.
    crowd = _fairing_matrix(n_u, n_v, row_weights - 1.0)[: n_u * n_v] @ T
    crowd_normal = (crowd.T @ crowd).tocsc()
    pole_normal = None
    if topology == "sphere":
        pole = _pole_curvature_matrix(n_u, n_v) @ T
        pole_normal = (pole.T @ pole).tocsc()
    noise_share = previous_share = FIRST_NOISE_SHARE
    weights = np.ones(len(points))
    solver = _WarmSolver()
    surface = None
    previous = np.inf
    grid = None
    for it in range(1, iterations + 1):
        gram, rhs = normal.assemble(uv, weights, points)
        if surface is not None and two_sided > 0:
            if grid is None:
                grid = dense_grid(surface, TWO_SIDED_GRID * n_u, TWO_SIDED_GRID * n_v)
            d = surface.derivatives(grid[:, 0], grid[:, 1], order=1)
            samples = d["S"]
            near = _nearest_inliers(tree, points, weights > 0, samples)[1]
            # Only the normal part of the pull: the tangential part would drag the parameterisation.
            normals = surface.normals(grid[:, 0], grid[:, 1], d)
            target = samples + np.einsum("nk,nk->n", points[near] - samples, normals)[:, None] * normals
            beta = two_sided * weights.sum() / len(grid)
            gram_b, rhs_b = normal.assemble(grid, np.ones(len(grid)), target)
            gram, rhs = gram + beta * gram_b, rhs + beta * rhs_b
        lhs, rhs = normal.system(gram, rhs)
        scale = lhs.diagonal().mean()
        lhs = lhs + (noise_share * fairing * scale) * fair_normal
        lhs = lhs + (max(noise_share, CROWD_SHARE) * fairing * scale) * crowd_normal
        if pole_normal is not None:
            lhs = lhs + (noise_share**2 * POLE_SMOOTHING * scale) * pole_normal
        try:
            free = solver.solve(lhs, rhs, warm=it > 2)
        except RuntimeError as err:
            raise FitError(f"the least-squares system is singular: {err}") from err
        if not np.all(np.isfinite(free)):
            raise FitError("the surface fit diverged (non-finite control points)")
        surface = normal.surface(free)
        uv, jet = _project(surface, points, uv if it > 1 else None)
        normals = surface.normals(uv[:, 0], uv[:, 1], {"Su": jet[:, 2], "Sv": jet[:, 1]})
        residual = np.einsum("nk,nk->n", points - jet[:, 0], normals)
        weights = _tukey(residual, TUKEY_FLOOR * spacing) if it > 1 else np.ones(len(points))
        # Fair as much as the noise asks: noise-free data are interpolated closely.
        noise = 1.4826 * np.median(np.abs(residual))
        noise_share = float(np.clip((noise / (NOISE_REFERENCE * spacing)) ** 2, 1e-2, 1.0))
        rms = float(np.sqrt(np.average(residual**2, weights=np.maximum(weights, 1e-12))))
        if progress is not None:
            progress(it, iterations, f"fit rms {rms:.3f} mm")
        log.debug("fit iteration %d: rms %.4f mm", it, rms)
        if it > 3 and abs(previous - rms) < 1e-3 * max(rms, 1e-9) and abs(previous_share - noise_share) < 0.1:
            break
        previous, previous_share = rms, noise_share
    return _Alternation(surface, uv, weights, residual, it)
