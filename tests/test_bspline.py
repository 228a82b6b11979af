"""Tests of thickwall.bspline: basis functions, evaluation, seam, poles, JSON, curvatures."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline
from scipy.spatial.transform import Rotation

import shared_fits

from thickwall.surface import bspline as bs
from thickwall.surface import fit
from thickwall.surface.bspline import BSplineSurface
from thickwall.errors import InputError

TOL = 1e-12
RADIUS = 20.0


# ----------------------------------------------------------------------------- helpers

def dense_basis(values, indices, n_ctrl, order):
    """(n, n_ctrl) matrix of the ``order``-th derivative of every basis function from :func:`bs.basis`."""
    out = np.zeros((len(indices), n_ctrl))
    rows = np.repeat(np.arange(len(indices)), indices.shape[1])
    np.add.at(out, (rows, indices.ravel()), values[:, order, :].ravel())
    return out


def scipy_clamped(knots, x, order, degree=3):
    """Every basis function of a clamped knot vector (scipy), (n, n_ctrl)."""
    n_ctrl = len(knots) - degree - 1
    return BSpline(knots, np.eye(n_ctrl), degree, extrapolate=False)(x, nu=order)


def scipy_periodic(n_ctrl, x, order, degree=3):
    """Periodic basis by extending the coefficients: c_ext[i] = c[i mod n_ctrl], (n, n_ctrl)."""
    knots = bs.periodic_knots(n_ctrl, degree)
    n_ext = len(knots) - degree - 1  # n_ctrl + degree
    wrap = np.zeros((n_ext, n_ctrl))
    wrap[np.arange(n_ext), np.arange(n_ext) % n_ctrl] = 1.0
    return BSpline(knots, wrap, degree, extrapolate=False)(x, nu=order)


def assert_close(actual, expected, tol=TOL, what=""):
    """``tol`` relative to the size of the expected values (derivatives grow like n_ctrl^order)."""
    scale = max(1.0, float(np.abs(expected).max()))
    err = float(np.abs(np.asarray(actual) - np.asarray(expected)).max())
    assert err <= tol * scale, f"{what}: max error {err:.3g} > {tol:.0e} x {scale:.3g}"


def random_net(n_u, n_v, seed, topology="sphere"):
    """A random control net, through the pole constraints for the sphere topology."""
    rng = np.random.default_rng(seed)
    T = bs.pole_constraint_matrix(n_u, n_v, topology)
    free = rng.normal(size=(T.shape[1], 3))
    return np.asarray(T @ free).reshape(n_u, n_v, 3)


def sphere_like_net(n_u, n_v, seed, jitter=0.3):
    """Random free parameters around those of a sphere of radius 10 (so the net is not tangled)."""
    rng = np.random.default_rng(seed)
    T = bs.pole_constraint_matrix(n_u, n_v, "sphere")
    interior = n_v - 4
    theta = -2 * np.pi * bs.greville_periodic(n_u)           # minus: S_u x S_v outward
    phi = np.pi * (np.arange(2, n_v - 2) - 1.0) / (n_v - 3)  # Greville abscissae in v, times pi
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    rows = 10 * np.stack([np.sin(ph) * np.cos(th), np.sin(ph) * np.sin(th), np.cos(ph)], -1)
    free = np.zeros((T.shape[1], 3))
    free[: n_u * interior] = rows.reshape(-1, 3)
    r1 = 10 * np.pi / (n_v - 3) / 3
    free[n_u * interior:] = [[0, 0, 10], [r1, 0, 0], [0, -r1, 0], [0, 0, -10], [r1, 0, 0], [0, -r1, 0]]
    free += jitter * r1 * rng.normal(size=free.shape)
    return np.asarray(T @ free).reshape(n_u, n_v, 3)


def sphere_points(n, seed=0, radius=RADIUS):
    """``n`` exact points uniform on a sphere about the origin."""
    rng = np.random.default_rng(seed)
    p = rng.standard_normal((n, 3))
    return radius * p / np.linalg.norm(p, axis=1)[:, None]


def fitted_sphere():
    """fit_surface of 10K noise-free sphere points (the same cloud and fit as in test_fit: shared_fits)."""
    return shared_fits.exact_sphere_stage().fit.surface


@functools.lru_cache(maxsize=None)
def exact_parameter_sphere(n_u=32, n_v=19):
    """Least-squares spline of a sphere from points with their exact spherical parameters."""
    uu, vv = np.meshgrid(np.arange(200) / 200, np.linspace(0.0, 1.0, 101), indexing="ij")
    u, v = uu.ravel(), vv.ravel()
    theta, phi = -2 * np.pi * u, np.pi * v
    pts = RADIUS * np.stack([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)], 1)
    return fit.fit_parameters(pts, np.stack([u, v], 1), n_u, n_v, "sphere", fairing=1e-8)


# ----------------------------------------------------------------------------- basis vs scipy

X_CLAMPED = np.concatenate([np.linspace(0.0, 1.0, 1001), np.random.default_rng(3).random(500), [0.0, 1.0]])
X_PERIODIC = np.concatenate([np.linspace(0.0, 1.0, 1000, endpoint=False), np.random.default_rng(4).random(500)])


@pytest.mark.parametrize("n_ctrl", [4, 5, 6, 7, 8, 11, 19, 40])
@pytest.mark.parametrize("order", [0, 1, 2])
def test_clamped_basis_matches_scipy(n_ctrl, order):
    knots = bs.clamped_knots(n_ctrl)
    values, indices = bs.basis(knots, X_CLAMPED, 2)
    assert values.shape == (len(X_CLAMPED), 3, 4) and indices.shape == (len(X_CLAMPED), 4)
    assert indices.min() >= 0 and indices.max() < n_ctrl
    assert_close(dense_basis(values, indices, n_ctrl, order), scipy_clamped(knots, X_CLAMPED, order),
                 what=f"clamped n={n_ctrl} d{order}")


@pytest.mark.parametrize("n_ctrl", [4, 5, 8, 13, 32, 63])
@pytest.mark.parametrize("order", [0, 1, 2])
def test_periodic_basis_matches_scipy(n_ctrl, order):
    knots = bs.periodic_knots(n_ctrl)
    values, indices = bs.basis(knots, X_PERIODIC, 2, periodic_ctrl=n_ctrl)
    assert indices.min() >= 0 and indices.max() < n_ctrl
    assert_close(dense_basis(values, indices, n_ctrl, order), scipy_periodic(n_ctrl, X_PERIODIC, order),
                 what=f"periodic n={n_ctrl} d{order}")


@pytest.mark.parametrize("degree", [2, 3, 4])
@pytest.mark.parametrize("periodic", [False, True])
def test_general_recursion_matches_scipy(degree, periodic):
    """The Cox-de Boor path (other degrees, third derivatives, non-uniform knots)."""
    n_ctrl = 9
    orders = range(min(degree, 3) + 1)
    if periodic:
        knots = bs.periodic_knots(n_ctrl, degree)
        values, indices = bs.basis(knots, X_PERIODIC, max(orders), periodic_ctrl=n_ctrl, degree=degree)
        for order in orders:
            assert_close(dense_basis(values, indices, n_ctrl, order),
                         scipy_periodic(n_ctrl, X_PERIODIC, order, degree), what=f"p={degree} d{order}")
    else:
        rng = np.random.default_rng(degree)
        interior = np.sort(rng.uniform(0.05, 0.95, n_ctrl - degree - 1))
        knots = np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])
        values, indices = bs.basis(knots, X_CLAMPED, max(orders), degree=degree)
        for order in orders:
            assert_close(dense_basis(values, indices, n_ctrl, order),
                         scipy_clamped(knots, X_CLAMPED, order, degree), what=f"p={degree} d{order}")


def test_cubic_third_derivative_matches_scipy():
    """n_derivatives = 3 leaves the closed forms; the answer must not change."""
    for n_ctrl in (7, 12):
        knots = bs.clamped_knots(n_ctrl)
        values, indices = bs.basis(knots, X_CLAMPED, 3)
        for order in range(4):
            assert_close(dense_basis(values, indices, n_ctrl, order), scipy_clamped(knots, X_CLAMPED, order),
                         what=f"clamped n={n_ctrl} d{order}")
        values, indices = bs.basis(bs.periodic_knots(n_ctrl), X_PERIODIC, 3, periodic_ctrl=n_ctrl)
        # the general path is used for the periodic basis with 3 derivatives
        fast, _ = bs.basis(bs.periodic_knots(n_ctrl), X_PERIODIC, 2, periodic_ctrl=n_ctrl)
        assert_close(values[:, :3], fast, what="periodic closed form vs recursion")
        for order in range(4):
            assert_close(dense_basis(values, indices, n_ctrl, order), scipy_periodic(n_ctrl, X_PERIODIC, order),
                         what=f"periodic n={n_ctrl} d{order}")


@pytest.mark.parametrize("periodic", [False, True])
def test_partition_of_unity(periodic):
    for n_ctrl in (4, 7, 10, 33):
        if periodic:
            values, _ = bs.basis(bs.periodic_knots(n_ctrl), X_PERIODIC, 2, periodic_ctrl=n_ctrl)
        else:
            values, _ = bs.basis(bs.clamped_knots(n_ctrl), X_CLAMPED, 2)
        assert np.all(values[:, 0] >= -TOL)
        np.testing.assert_allclose(values[:, 0].sum(axis=1), 1.0, rtol=0, atol=TOL)
        scale = n_ctrl**2
        np.testing.assert_allclose(values[:, 1].sum(axis=1), 0.0, rtol=0, atol=TOL * scale)
        np.testing.assert_allclose(values[:, 2].sum(axis=1), 0.0, rtol=0, atol=TOL * scale)


def test_knot_vectors():
    np.testing.assert_allclose(bs.periodic_knots(5), (np.arange(12) - 3) / 5)
    k = bs.clamped_knots(7)
    assert len(k) == 11 and np.all(k[:4] == 0) and np.all(k[-4:] == 1) and np.all(np.diff(k) >= 0)
    with pytest.raises(InputError):
        bs.clamped_knots(3)
    g = bs.greville_periodic(8)
    assert np.all((g >= 0) & (g < 1))


# ----------------------------------------------------------------------------- surface evaluation

@pytest.mark.parametrize("topology", ["sphere", "cylinder"])
def test_derivatives_match_scipy_tensor_product(topology):
    n_u, n_v = 11, 9
    control = random_net(n_u, n_v, seed=1, topology=topology)
    surface = BSplineSurface(control, topology)
    rng = np.random.default_rng(2)
    u = np.concatenate([rng.random(400), [0.0, 0.5, 0.999]])
    v = np.concatenate([rng.random(400), [0.0, 1.0, 0.5]])
    d = surface.derivatives(u, v, order=2)
    for name, du, dv in [("S", 0, 0), ("Su", 1, 0), ("Sv", 0, 1), ("Suu", 2, 0), ("Suv", 1, 1), ("Svv", 0, 2)]:
        nu = scipy_periodic(n_u, u, du)
        mv = scipy_clamped(bs.clamped_knots(n_v), v, dv)
        expected = np.einsum("xi,xj,ijk->xk", nu, mv, control)
        assert_close(d[name], expected, what=name)
    assert_close(surface.evaluate(u, v), d["S"], what="evaluate")


@pytest.mark.parametrize("topology", ["sphere", "cylinder"])
def test_design_matrix_times_control_is_evaluate(topology):
    surface = BSplineSurface(random_net(14, 10, seed=5, topology=topology), topology)
    rng = np.random.default_rng(6)
    u = np.concatenate([rng.random(300), [0.0, 1 - 1e-12]])
    v = np.concatenate([rng.random(300), [0.0, 1.0]])
    net = surface.control.reshape(-1, 3)
    A = surface.design_matrix(u, v)
    assert A.shape == (len(u), surface.n_u * surface.n_v)
    assert_close(A @ net, surface.evaluate(u, v), what="design matrix")
    np.testing.assert_allclose(np.asarray(A.sum(axis=1)).ravel(), 1.0, atol=TOL)
    d = surface.derivatives(u, v, order=2)
    for name, du, dv in [("Su", 1, 0), ("Sv", 0, 1), ("Suu", 2, 0), ("Suv", 1, 1), ("Svv", 0, 2)]:
        assert_close(surface.design_matrix(u, v, du, dv) @ net, d[name], what=name)


def test_periodic_in_u_and_c2_across_seam():
    surface = BSplineSurface(random_net(9, 8, seed=7, topology="cylinder"), "cylinder")
    rng = np.random.default_rng(8)
    u, v = rng.random(200), rng.random(200)
    for shift in (1.0, -1.0, 3.0):
        a, b = surface.derivatives(u, v, 2), surface.derivatives(u + shift, v, 2)
        for key in a:
            assert_close(b[key], a[key], tol=1e-10, what=f"{key}(u + {shift})")
    # continuity across the seam: values just below u = 1 against u = 0
    v = np.linspace(0.0, 1.0, 41)
    below = surface.derivatives(np.full_like(v, 1 - 1e-9), v, 2)
    at = surface.derivatives(np.zeros_like(v), v, 2)
    third = 9**3 * np.abs(surface.control).max() * 8  # bound on |S_uuu| (sum of 4 terms of n^3 |dC|)
    for key in ("S", "Su", "Sv", "Suu", "Suv", "Svv"):
        gap = np.abs(below[key] - at[key]).max()
        assert gap <= 1e-9 * third + 1e-9, f"{key} jumps by {gap:.3g} across the seam"


def test_c2_at_interior_knots_in_u():
    """Away from the seam too: the uniform periodic basis is C2 at every knot."""
    n_u = 10
    surface = BSplineSurface(random_net(n_u, 8, seed=9, topology="cylinder"), "cylinder")
    knots = np.arange(n_u) / n_u
    v = np.full(n_u, 0.37)
    below = surface.derivatives(knots - 1e-9, v, 2)
    at = surface.derivatives(knots, v, 2)
    third = 8 * n_u**3 * np.abs(surface.control).max()
    for key in ("S", "Su", "Suu"):
        gap = np.abs(below[key] - at[key]).max()
        assert gap <= 1e-9 * third + 1e-9, f"{key} jumps by {gap:.3g} at a knot"


# ----------------------------------------------------------------------------- poles

@pytest.mark.parametrize("n_u,n_v,seed", [(8, 6, 0), (12, 9, 1), (31, 17, 2), (64, 40, 3)])
def test_pole_constraint_matrix_gives_g1_poles(n_u, n_v, seed):
    T = bs.pole_constraint_matrix(n_u, n_v, "sphere")
    assert T.shape == (n_u * n_v, n_u * (n_v - 4) + 6)
    surface = BSplineSurface(sphere_like_net(n_u, n_v, seed), "sphere")
    u = np.concatenate([np.linspace(0.0, 1.0, 97, endpoint=False), np.random.default_rng(seed).random(50)])
    for v_pole, v_near in ((0.0, 1e-6), (1.0, 1 - 1e-6)):
        v = np.full_like(u, v_pole)
        pole = surface.evaluate(u, v)
        np.testing.assert_allclose(pole, np.broadcast_to(pole[0], pole.shape), rtol=0, atol=1e-12)
        normals = surface.normals(u, v)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(normals, np.broadcast_to(normals[0], normals.shape), rtol=0, atol=1e-9)
        # the pole normal is the limit of the regular normals: O(distance) close at v = 1e-6 ...
        near = np.abs(surface.normals(u, np.full_like(u, v_near)) - normals).max()
        assert near <= 1e-3, f"normal at {v_near} differs from the pole normal by {near:.3g}"
        # ... and ten times closer at 1e-7 (linear convergence to the pole normal)
        nearer = np.abs(surface.normals(u, np.full_like(u, v_pole + (v_near - v_pole) / 10)) - normals).max()
        assert nearer <= 0.2 * near + 1e-6, (near, nearer)
        # every tangent at the pole lies in the tangent plane of the pole normal
        sv = surface.derivatives(u, v, 1)["Sv"]
        assert np.abs(sv @ normals[0]).max() <= 1e-10 * np.linalg.norm(sv, axis=1).max()
    # for this sphere-like net the pole normals point away from the centre
    north = surface.normals(np.zeros(1), np.zeros(1))[0]
    south = surface.normals(np.zeros(1), np.ones(1))[0]
    assert north[2] > 0.5 and south[2] < -0.5


@pytest.mark.parametrize("seed", range(4))
def test_pole_of_fully_random_free_parameters(seed):
    """Any free parameters give one pole point and one unit normal there."""
    n_u, n_v = 10, 8
    surface = BSplineSurface(random_net(n_u, n_v, seed), "sphere")
    u = np.linspace(0.0, 1.0, 60, endpoint=False)
    for v_pole, v_near in ((0.0, 1e-6), (1.0, 1 - 1e-6)):
        pole = surface.evaluate(u, np.full_like(u, v_pole))
        assert np.ptp(pole, axis=0).max() <= 1e-12
        normals = surface.normals(u, np.full_like(u, v_pole))
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(normals, np.broadcast_to(normals[0], normals.shape), atol=1e-9)
        np.testing.assert_allclose(surface.normals(u, np.full_like(u, v_near)), normals, atol=1e-4)


def test_cylinder_constraint_matrix_is_identity():
    T = bs.pole_constraint_matrix(9, 7, "cylinder")
    assert T.shape == (63, 63) and abs(T - np.eye(63)).max() == 0
    with pytest.raises(InputError):
        bs.pole_constraint_matrix(9, 5, "sphere")


# ----------------------------------------------------------------------------- JSON

@pytest.mark.parametrize("topology", ["sphere", "cylinder"])
def test_json_round_trip(tmp_path, topology):
    surface = BSplineSurface(random_net(13, 11, seed=4, topology=topology) * 1e3 + np.pi, topology)
    path = surface.save(tmp_path / "surface.json")
    assert path.exists() and not (tmp_path / "surface.json.tmp").exists()
    again = bs.load(path)
    assert again.topology == topology
    assert again.control.shape == surface.control.shape
    assert np.array_equal(again.control, surface.control)
    data = json.loads(path.read_text())
    assert data["format"] == "thickwall.bspline" and data["shape"] == [13, 11]
    assert np.array_equal(BSplineSurface.from_dict(surface.to_dict()).control, surface.control)


def _valid_dict():
    return BSplineSurface(random_net(8, 7, seed=0), "sphere").to_dict()


def _broken(key, value):
    data = _valid_dict()
    if value is _DELETE:
        del data[key]
    else:
        data[key] = value
    return json.dumps(data)


_DELETE = object()

MALFORMED = {
    "not json": "{ this is not json",
    "empty": "",
    "a list": "[1, 2, 3]",
    "a number": "3.5",
    "null": "null",
    "wrong format": _broken("format", "something.else"),
    "no format": _broken("format", _DELETE),
    "no control": _broken("control", _DELETE),
    "no shape": _broken("shape", _DELETE),
    "no topology": _broken("topology", _DELETE),
    "bad topology": _broken("topology", "torus"),
    "shape mismatch": _broken("shape", [9, 7]),
    "shape not ints": _broken("shape", ["a", "b"]),
    "shape null": _broken("shape", None),
    "control strings": _broken("control", "abc"),
    "control ragged": _broken("control", [[1, 2, 3], [4, 5]]),
    "control nan": _broken("control", [[float("nan")] * 3] * 56),
    "too small": _broken("shape", [2, 28]),
    "non-uniform knots": _broken("knots_u", (np.linspace(0, 1, 15) ** 2).tolist()),
    "knots wrong length": _broken("knots_v", [0, 0, 1, 1]),
    "no knots": _broken("knots_u", _DELETE),
}


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_load_malformed_raises_input_error(tmp_path, name):
    path = tmp_path / "bad.json"
    path.write_text(MALFORMED[name])
    with pytest.raises(InputError):
        bs.load(path)


def test_load_unreadable_raises_input_error(tmp_path):
    with pytest.raises(InputError):
        bs.load(tmp_path / "missing.json")
    with pytest.raises(InputError):
        bs.load(tmp_path)  # a directory
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(InputError):
        bs.load(binary)


# ----------------------------------------------------------------------------- validation

@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_rejects_non_finite_control(bad):
    control = random_net(8, 7, seed=0)
    control[3, 2, 1] = bad
    with pytest.raises(InputError):
        BSplineSurface(control, "sphere")


@pytest.mark.parametrize("topology", ["torus", "", "Sphere", None, 3])
def test_rejects_bad_topology(topology):
    with pytest.raises(InputError):
        BSplineSurface(random_net(8, 7, seed=0), topology)


@pytest.mark.parametrize("shape", [(8, 7), (8, 7, 2), (3, 7, 3), (8, 3, 3), (8, 7, 3, 1)])
def test_rejects_bad_shape(shape):
    with pytest.raises(InputError):
        BSplineSurface(np.zeros(shape), "cylinder")


def test_control_is_a_read_only_copy():
    control = random_net(8, 7, seed=0)
    surface = BSplineSurface(control, "sphere")
    control[0, 0, 0] += 1.0
    assert surface.control[0, 0, 0] != control[0, 0, 0]
    with pytest.raises(ValueError):
        surface.control[0, 0, 0] = 5.0


# ----------------------------------------------------------------------------- curvatures

def _curvature_error(surface, v_lo, seed=11, n=20_000):
    rng = np.random.default_rng(seed)
    u = rng.random(n)
    v = v_lo + (1 - 2 * v_lo) * rng.random(n)
    k = surface.principal_curvatures(u, v)
    assert k.shape == (n, 2) and np.all(k[:, 0] >= k[:, 1])
    return np.abs(k * RADIUS - 1.0).max()


def test_principal_curvatures_of_exact_parameter_sphere_fit():
    """principal_curvatures itself: a spline fitted to sphere points at their exact (u, v)."""
    surface = exact_parameter_sphere()
    r = np.linalg.norm(surface.evaluate(np.random.default_rng(0).random(5000),
                                        np.random.default_rng(1).random(5000)), axis=1)
    assert np.abs(r - RADIUS).max() < 1e-3
    err = _curvature_error(surface, 0.1)
    assert err <= 1e-2, f"max relative curvature error {err:.4f} away from the poles"
    # the sign convention: convex => positive, even at (clipped) poles
    k = surface.principal_curvatures(np.linspace(0, 1, 10), np.zeros(10))
    assert np.all(k > 0)


def test_principal_curvatures_of_fitted_sphere():
    """fit_surface of 10K exact points on a sphere of radius 20: k1 = k2 = 1/R within 10 % away from the poles.

    The fitted net carries ripples of ~1e-3 mm that second derivatives amplify (measured
    about 7 %); the exact-parameter test below checks the formula itself to 1 %.
    """
    err = _curvature_error(fitted_sphere(), 0.15)
    assert err <= 0.1, f"max relative curvature error {err:.4f} on v in [0.15, 0.85]"


def test_principal_curvatures_of_a_cylinder():
    """k1 = 1/r around, k2 = 0 along, for a spline fitted to a cylinder at exact parameters."""
    uu, vv = np.meshgrid(np.arange(180) / 180, np.linspace(0, 1, 60), indexing="ij")
    u, v = uu.ravel(), vv.ravel()
    pts = np.stack([10 * np.cos(2 * np.pi * u), 10 * np.sin(2 * np.pi * u), 50 * v], 1)
    surface = fit.fit_parameters(pts, np.stack([u, v], 1), 24, 10, "cylinder", fairing=1e-8)
    rng = np.random.default_rng(0)
    k = surface.principal_curvatures(rng.random(5000), rng.random(5000))
    np.testing.assert_allclose(k[:, 0], 0.1, rtol=1e-2)
    np.testing.assert_allclose(k[:, 1], 0.0, atol=1e-3)


# ----------------------------------------------------------------------------- rigid motions

@settings(max_examples=40, deadline=None)
@given(quat=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1),
       shift=st.lists(st.floats(-200, 200), min_size=3, max_size=3),
       seed=st.integers(0, 2**31 - 1),
       topology=st.sampled_from(["sphere", "cylinder"]),
       n_u=st.integers(4, 20), n_v=st.integers(6, 15))
def test_evaluation_commutes_with_rigid_motions(quat, shift, seed, topology, n_u, n_v):
    R = Rotation.from_quat(quat).as_matrix()
    t = np.asarray(shift)
    control = 30 * random_net(n_u, n_v, seed, topology)
    surface = BSplineSurface(control, topology)
    moved = BSplineSurface(control @ R.T + t, topology)
    rng = np.random.default_rng(seed)
    u = np.concatenate([rng.random(200), [0.0, 0.5]])
    v = np.concatenate([rng.random(200), [0.0, 1.0]])
    np.testing.assert_allclose(moved.evaluate(u, v), surface.evaluate(u, v) @ R.T + t, rtol=0, atol=1e-9)
    d0, d1 = surface.derivatives(u, v, 2), moved.derivatives(u, v, 2)
    for key in ("Su", "Sv", "Suu", "Suv", "Svv"):
        scale = max(1.0, np.abs(d0[key]).max())
        np.testing.assert_allclose(d1[key], d0[key] @ R.T, rtol=0, atol=1e-12 * scale * 100)
