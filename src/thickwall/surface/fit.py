"""Fit a closed B-spline surface to a noisy organ point cloud.

The energy is the paper's bidirectional one: the squared distance of every data
point to the surface (at its foot point) plus, with a small weight, the squared
distance of uniform surface samples to their nearest data point (which keeps the
surface from bulging where the data have holes). Instead of steepest descent we
alternate two exact steps, each of which lowers the energy:

1. with the parameters fixed, a sparse *linear* least-squares solve for the
   control net (the pole conditions of :mod:`thickwall.surface.bspline` are linear, so they
   are built into the unknowns), with Tukey biweights that drop the erroneous
   points and a light second-difference fairing term;
2. with the surface fixed, foot-point re-projection of every data point
   (nearest dense sample, then damped Gauss-Newton steps).

The knot count follows from the data: about ``POINTS_PER_CONTROL`` points per
control point, capped by the organ's size. Where that net is too coarse for the shape
(ring folds of 2 mm curvature radius under 3.6 mm control spacing) the residuals are
no longer noise: their mean over a knot-span patch stands far above the noise over the
square root of the patch's point count (:func:`structured_residuals`). The net is then
refined (control spacing / sqrt 2, at most ``REFINEMENTS`` times, while at least
``MIN_POINTS_PER_CONTROL`` points stay per control point) and the fit rerun from the
current foot points. The knots stay uniform (the power form of the patches needs it).

Cost (a 40K-point organ in about 0.4 s): the normal equations are summed from
per-patch moments of the points (:class:`NormalEquations`, no design matrix); from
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
from scipy.spatial import cKDTree

from .measures import distance_stats, patch_index, structured_residuals, surface_volume
from .bspline import BSplineSurface, greville_periodic
from ..errors import FitError, GeometryError
from .normal_equations import NormalEquations, solve_spd, WarmSolver
from .parameterise import parameterise
from .project import dense_grid, project, project_jet

log = logging.getLogger(__name__)

__all__ = ["FitResult", "fit_surface", "structured_residuals", "fit_parameters", "project", "dense_grid", "surface_volume", "distance_stats"]

POINTS_PER_CONTROL = 30
POLE_SMOOTHING = 10.0  # weight of the C2 pole condition, relative to the data term
NOISE_REFERENCE = 0.1  # noise (times the control spacing) that gets the fairing weight ``fairing``
MAX_NOISE_SHARE = 16.0  # the weight grows as the noise squared up to this many times that
CROWD_SHARE = 0.1  # least share of the fairing kept where control points crowd
FIRST_NOISE_SHARE = 0.05  # fairing share of the first solve, before the noise is known
TUKEY_FLOOR = 0.25  # times the control spacing
MIN_POINTS = 500
TWO_SIDED_GRID = 2  # surface samples per control spacing of the surface-to-data term
#: Residuals whose patch means exceed the noise this much (mean chi^2 per patch; pure noise
#: gives about 0.6-0.8 after the fit) are shape the net is too coarse for: refine it.
STRUCTURED_RESIDUALS = 1.5
REFINEMENTS = 2  # at most this many refinements, each with 1/sqrt(2) the control spacing
MIN_POINTS_PER_CONTROL = 8  # no refinement below this many points per control point
#: Least noise (times the control spacing) the structure test divides by: on noise-free
#: data, micrometre model error is no reason to refine.
STRUCTURE_FLOOR = 0.01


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
    automatic = control_spacing is None
    n_u, n_v, spacing = _control_counts(param, len(points), control_spacing)
    # The alternation runs on the points in the order of their starting patches: neighbours
    # on the surface are neighbours in memory (kd-tree queries, gathers); the results are
    # put back in the caller's order.
    order = np.argsort(patch_index(param.uv, n_u, n_v), kind="stable")
    sorted_points, uv = points[order], param.uv[order]
    tree = cKDTree(sorted_points)
    refinements = []
    while True:
        row_weights = _row_weights(param, n_u, n_v, spacing)
        args = (sorted_points, tree, n_u, n_v, spacing, row_weights, topology, iterations, fairing, two_sided, progress)
        fitted = _alternate(uv, *args)
        inside_out, volume = _orientation(fitted.surface)
        if inside_out:
            log.info("parameterisation came out inside-out; mirroring u")
            uv[:, 0] = np.mod(-uv[:, 0], 1.0)
            fitted = _alternate(uv, *args)
            volume = _orientation(fitted.surface)[1]
        chi = structured_residuals(fitted.uv, fitted.residuals, fitted.weights, n_u, n_v, STRUCTURE_FLOOR * spacing)
        finer = _control_counts(param, len(points), spacing / np.sqrt(2))
        if (not automatic or chi <= STRUCTURED_RESIDUALS or len(refinements) >= REFINEMENTS
                or finer[0] * finer[1] * MIN_POINTS_PER_CONTROL > len(points)):
            break
        refinements.append({"control_net": [n_u, n_v], "control_spacing_mm": spacing, "chi2": chi})
        log.info("residuals of the %dx%d net are structured (patch chi^2 %.2f): refining", n_u, n_v, chi)
        n_u, n_v, spacing = finer
        uv = fitted.uv.copy()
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
        "patch_chi2": chi,
        "refinements": refinements,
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
    dist, near = tree.query(queries, workers=-1)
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
    normal = NormalEquations(n_u, n_v, topology)
    fair = _fairing_matrix(n_u, n_v, np.ones(n_v)) @ normal.T
    lhs, rhs = normal.system(*normal.assemble(np.asarray(uv, dtype=np.float64), np.ones(len(uv)), points))
    lhs = lhs + (fairing * lhs.diagonal().mean()) * (fair.T @ fair)
    return normal.surface(solve_spd(lhs, rhs))


class _Alternation(NamedTuple):
    """What :func:`_alternate` returns."""

    surface: BSplineSurface
    uv: np.ndarray
    weights: np.ndarray
    residuals: np.ndarray  # signed, along the normal, at the final foot points
    iterations: int


def _alternate(uv, points, tree, n_u, n_v, spacing, row_weights, topology, iterations, fairing, two_sided, progress):
    normal = NormalEquations(n_u, n_v, topology)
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
    solver = WarmSolver()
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
        uv, jet = project_jet(surface, points, uv if it > 1 else None)
        normals = surface.normals(uv[:, 0], uv[:, 1], {"Su": jet[:, 2], "Sv": jet[:, 1]})
        residual = np.einsum("nk,nk->n", points - jet[:, 0], normals)
        weights = _tukey(residual, TUKEY_FLOOR * spacing) if it > 1 else np.ones(len(points))
        # Fair as much as the noise asks: noise-free data are interpolated closely, and
        # 1 mm noise under 2.5 mm control spacing is not fitted as wrinkles.
        noise = 1.4826 * np.median(np.abs(residual))
        noise_share = float(np.clip((noise / (NOISE_REFERENCE * spacing)) ** 2, 1e-2, MAX_NOISE_SHARE))
        rms = float(np.sqrt(np.average(residual**2, weights=np.maximum(weights, 1e-12))))
        if progress is not None:
            progress(it, iterations, f"fit rms {rms:.3f} mm")
        log.debug("fit iteration %d: rms %.4f mm", it, rms)
        if it > 3 and abs(previous - rms) < 1e-3 * max(rms, 1e-9) and abs(previous_share - noise_share) < 0.1:
            break
        previous, previous_share = rms, noise_share
    return _Alternation(surface, uv, weights, residual, it)
