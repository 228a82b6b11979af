"""The FEM check of the project: thickwall's hexahedral walls solved in scikit-fem.

* Spherical shell (outer radius b = 20 mm from a fit of noise-free points, d = 3 mm so
  a = 17 mm, 3 layers, mss): linear elasticity under internal pressure p; the mean
  radial displacement of the inner nodes within 2 % of Lame's thick-walled sphere,
  ``u(a) = p a^3 / (E (b^3 - a^3)) ((1 - 2 nu) a + (1 + nu) b^3 / (2 a^2))``.
* The real bladder mask (shared/data/bladder_ct_mask.nii.gz): read, B-spline fit (on the
  default remesh path's unstructured wall SuperLU's factors reach 161 M nonzeros, 114-460 s),
  mss wall of 3.5 mm in 2 layers; the wall is valid, lies where the mask is in world
  coordinates, and its FE system under internal pressure solves (finite displacements,
  small residual).

Node order: skfem's MeshHex1 numbers the corners of its reference cube (0,0,0), (0,0,1),
(0,1,0), (1,0,0), (0,1,1), (1,0,1), (1,1,0), (1,1,1) (skfem/mesh/mesh_hex_1.py), VTK
(0,0,0), (1,0,0), (1,1,0), (0,1,0), (0,0,1), (1,0,1), (1,1,1), (0,1,1); so skfem corner i is
VTK corner ``VTK_TO_SKFEM[i]`` (the inverse of skfem.io.meshio's HEX_MAPPING[:8]).
skfem's own unit cube has det DF = -1 in its reference frame (its ``dx`` takes the
absolute value), so a correctly permuted wall must have det DF of that same sign at every
quadrature point, and element volumes equal to the exact hexahedron volumes.

Rigid-body motion: three nodes fixed in 6 DOFs (statically determinate: A in x, y, z;
B, across from A along x, in y and z; C, off the line AB, in z), so the self-equilibrated
pressure load gives zero reactions; the rigid motion this leaves is removed afterwards by
least squares.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

skfem = pytest.importorskip("skfem")
from scipy.sparse.linalg import splu  # noqa: E402
from skfem.helpers import dot, grad  # noqa: E402
from skfem.models.elasticity import lame_parameters, linear_elasticity  # noqa: E402

import shared_fits  # noqa: E402
from thickwall.wall.quality import hex_volumes

slow = pytest.mark.slow

VTK_TO_SKFEM = [0, 4, 3, 1, 7, 5, 2, 6]
E, NU, PRESSURE = 1.0, 0.3, 1e-3
A_IN, B_OUT = 17.0, 20.0
LAME_TOLERANCE = 0.02
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
MASK = DATA / "bladder_ct_mask.nii.gz"




def lame_radial(r, a=A_IN, b=B_OUT, p=PRESSURE, e=E, nu=NU):
    """Radial displacement at radius r of a thick sphere a..b under internal pressure p."""
    return p * a**3 / (e * (b**3 - a**3)) * ((1 - 2 * nu) * r + (1 + nu) * b**3 / (2 * r**2))


def rigid_modes(x):
    """(3n, 6): translations and infinitesimal rotations of the nodes ``x`` (n, 3), node-major."""
    n = len(x)
    g = np.zeros((n, 3, 6))
    for k in range(3):
        g[:, k, k] = 1.0
        g[:, :, 3 + k] = g[:, :, 3 + k] + np.cross(np.eye(3)[k], x)
    return g.reshape(3 * n, 6)


def elasticity(e=E, nu=NU):
    """skfem's ``linear_elasticity(*lame_parameters(e, nu))`` written out, as a skfem BilinearForm.

    2 mu eps(u) : eps(v) + lambda div u div v, with eps(u) : eps(v) = (grad u : grad v +
    grad u : grad v^T) / 2: the same matrix to round-off (test_elasticity_form_is_skfems),
    assembled about 3 times faster (skfem calls the form once for each of the 24 x 24 pairs
    of a hexahedron's basis functions, and the model's sym_grad, eye and ddot allocate on
    every call: 34 s of the bladder's 80 s).
    """
    lam, mu = lame_parameters(e, nu)

    @skfem.BilinearForm
    def form(u, v, w):
        gu, gv = grad(u), grad(v)
        return (mu * (np.einsum("ij...,ij...->...", gu, gv) + np.einsum("ij...,ji...->...", gu, gv))
                + lam * np.einsum("ii...->...", gu) * np.einsum("ii...->...", gv))

    return form


class Solution:
    """Linear elastic wall under internal pressure on its inner (lumen) faces."""

    def __init__(self, mesh, pressure=PRESSURE, e=E, nu=NU):
        self.skmesh = m = skfem.MeshHex(np.ascontiguousarray(mesh.points.T),
                                        np.ascontiguousarray(mesh.hexahedra[:, VTK_TO_SKFEM].T))
        element = skfem.ElementVector(skfem.ElementHex1())
        self.basis = basis = skfem.Basis(m, element, intorder=2)
        self.det = m.mapping().detDF(basis.X)
        reference = skfem.MeshHex()
        self.reference_sign = np.sign(reference.mapping().detDF(skfem.Basis(reference, skfem.ElementHex1()).X))
        self.element_volumes = basis.dx.sum(axis=1)

        K = elasticity(e, nu).assemble(basis)
        boundary = m.boundary_facets()
        on_inner = np.zeros(m.nvertices, bool)
        on_inner[mesh.inner_nodes] = True
        on_outer = np.zeros(m.nvertices, bool)
        on_outer[mesh.outer_nodes] = True
        self.n_boundary = len(boundary)
        self.inner_facets = boundary[np.all(on_inner[m.facets[:, boundary]], axis=0)]
        self.outer_facets = boundary[np.all(on_outer[m.facets[:, boundary]], axis=0)]
        facet_basis = skfem.FacetBasis(m, element, facets=self.inner_facets, intorder=2)

        @skfem.LinearForm
        def pressure_load(v, w):
            return -pressure * dot(w.n, v)  # w.n: outward normal of the wall, into the lumen

        f = pressure_load.assemble(facet_basis)
        x = m.p.T
        dofs = basis.nodal_dofs  # (3, n)
        a = int(np.argmin(x[:, 0]))
        b = int(np.argmax(x[:, 0]))
        # C: farthest from AB across it in the x-y plane, so that its z pins the rotation about AB
        across = np.cross([0.0, 0.0, 1.0], x[b] - x[a])
        c = int(np.argmax(np.abs((x - x[a]) @ (across / np.linalg.norm(across)))))
        fixed = np.array([dofs[0, a], dofs[1, a], dofs[2, a], dofs[1, b], dofs[2, b], dofs[2, c]])
        free = np.setdiff1d(np.arange(K.shape[0]), fixed)
        u = np.zeros(K.shape[0])
        u[free] = splu(K[free][:, free].tocsc(), permc_spec="MMD_AT_PLUS_A").solve(f[free])
        r = K @ u - f
        self.load = f
        self.residual = float(np.linalg.norm(r[free]) / np.linalg.norm(f))
        self.reactions = float(np.abs(r[fixed]).max() / np.abs(f).max())
        self.load_resultant = float(np.abs(rigid_modes(x).T @ f[dofs.T.ravel()]).max() / np.abs(f).sum())
        nodal = u[dofs].T  # (n, 3)
        modes = rigid_modes(x)
        coeff = np.linalg.lstsq(modes, nodal.ravel(), rcond=None)[0]
        self.raw = nodal
        self.u = (nodal.ravel() - modes @ coeff).reshape(-1, 3)


def trilinear_volumes(points, hexahedra):
    """Volume of each VTK hexahedron as a trilinear cell (its faces need not be flat): the
    integral of det J by 2-point Gauss in each direction, exact (det J has degree <= 2 in each
    reference coordinate). Written here in VTK's node order, apart from skfem's."""
    corners = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                        [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
    p = np.asarray(points)[np.asarray(hexahedra)]                       # (m, 8, 3)
    volume = np.zeros(len(p))
    g = 1.0 / np.sqrt(3.0)
    for xi in np.array(np.meshgrid([-g, g], [-g, g], [-g, g])).reshape(3, -1).T:
        # d N_a / d xi_k at the Gauss point, N_a = prod_k (1 + c_ak xi_k) / 8
        factors = 1.0 + corners * xi                                    # (8, 3)
        dn = np.stack([corners[:, k] * np.prod(np.delete(factors, k, axis=1), axis=1) / 8.0 for k in range(3)], 1)
        jac = np.einsum("mad,ak->mdk", p, dn)                           # (m, 3, 3)
        volume += np.linalg.det(jac)                                    # Gauss weights 1
    return volume


def assert_skfem_orientation(sol, mesh):
    assert np.all(sol.reference_sign == sol.reference_sign.flat[0])
    assert np.all(sol.det * sol.reference_sign.flat[0] > 0), "cells inverted in skfem's node order"
    exact = trilinear_volumes(mesh.points, mesh.hexahedra)
    assert np.all(exact > 0)
    np.testing.assert_allclose(sol.element_volumes, exact, rtol=1e-9)
    # the six-tetrahedra volumes of the validity checks differ per cell where faces are not
    # flat, but not in sum (the shared faces' bends cancel)
    assert sol.element_volumes.sum() == pytest.approx(hex_volumes(mesh.points, mesh.hexahedra).sum(), rel=1e-4)


def assert_lumen_and_skin(sol, mesh):
    quads = len(mesh.surface_quads)
    assert len(sol.inner_facets) == quads and len(sol.outer_facets) == quads
    assert sol.n_boundary == 2 * quads  # a closed wall: no other boundary


def outer_normals(wall):
    """Outward unit normals at the outer nodes, from the outer faces of the mesh."""
    mesh = wall.mesh
    p = mesh.points[mesh.outer_faces()]
    face = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    acc = np.zeros((len(mesh.points), 3))
    for k in range(4):
        np.add.at(acc, mesh.outer_faces()[:, k], face)
    n = acc[mesh.outer_nodes]
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_elasticity_form_is_skfems():
    """The written-out form assembles skfem's linear_elasticity matrix (on 64 distorted hexahedra)."""
    m = skfem.MeshHex().refined(2)
    p = m.p + np.random.default_rng(0).uniform(-0.05, 0.05, m.p.shape)
    basis = skfem.Basis(skfem.MeshHex(p, m.t), skfem.ElementVector(skfem.ElementHex1()), intorder=2)
    for e, nu in ((E, NU), (210.0, 0.45)):
        ours = elasticity(e, nu).assemble(basis)
        theirs = linear_elasticity(*lame_parameters(e, nu)).assemble(basis)
        assert abs(ours - theirs).max() <= 1e-12 * abs(theirs).max()


# ----------------------------------------------------------------------------- spherical shell

@pytest.fixture(scope="module")
def shell():
    # 10K noise-free points of the sphere of radius b (default_rng(0)), fitted at 2 mm, mss wall of
    # b - a = 3 mm in 3 layers: built once for this file and test_offset (shared_fits)
    assert shared_fits.SPHERE_RADIUS == B_OUT and B_OUT - A_IN == 3.0
    wall = shared_fits.exact_sphere_wall()
    return wall, Solution(wall.mesh)


@slow
def test_shell_wall_valid(shell):
    wall, _ = shell
    assert wall.report["valid"], wall.report
    r = np.linalg.norm(wall.inner.points, axis=1)
    assert np.abs(r - A_IN).max() < 0.05


@slow
def test_shell_skfem_node_order(shell):
    wall, sol = shell
    assert_skfem_orientation(sol, wall.mesh)
    assert_lumen_and_skin(sol, wall.mesh)


@slow
def test_shell_solves(shell):
    _, sol = shell
    assert np.all(np.isfinite(sol.raw))
    assert sol.residual < 1e-8
    assert sol.load_resultant < 1e-10  # pressure on a closed surface: no net force or moment
    assert sol.reactions < 1e-8        # so the determinate supports carry nothing


@slow
def test_shell_inner_displacement_matches_lame(shell):
    wall, sol = shell
    x = wall.mesh.points[wall.mesh.inner_nodes]
    radial = np.einsum("nk,nk->n", sol.u[wall.mesh.inner_nodes], x / np.linalg.norm(x, axis=1, keepdims=True))
    expected = lame_radial(A_IN)
    error = radial.mean() / expected - 1.0
    assert abs(error) <= LAME_TOLERANCE, f"u(a) = {radial.mean():.6g}, Lame {expected:.6g}, {100 * error:+.2f} %"
    assert radial.std() / expected < 0.02  # a uniform expansion


@slow
def test_shell_outer_displacement_matches_lame(shell):
    wall, sol = shell
    x = wall.mesh.points[wall.mesh.outer_nodes]
    radial = np.einsum("nk,nk->n", sol.u[wall.mesh.outer_nodes], x / np.linalg.norm(x, axis=1, keepdims=True))
    expected = lame_radial(B_OUT)
    assert radial.mean() == pytest.approx(expected, rel=LAME_TOLERANCE)


# ----------------------------------------------------------------------------- real bladder mask

@pytest.fixture(scope="module")
def bladder():
    if not MASK.is_file():
        pytest.skip(f"{MASK} not found")
    nib = pytest.importorskip("nibabel")
    image = nib.load(str(MASK))
    # io.read(MASK) (its only label, 1), pipeline.fit_stage(pipeline.prepare(data, route="bspline")) at the
    # default 2 mm and pipeline.build_wall(stage, 3.5, layers=2) (shared_fits.real_bladder_bspline: SuperLU
    # factors the B-spline grid's system in reasonable time, not the remeshed wall's)
    assert shared_fits.BLADDER_MASK == MASK
    _, _, wall = shared_fits.real_bladder_bspline()
    return image, wall


@pytest.fixture(scope="module")
def bladder_solution(bladder):
    _, wall = bladder
    return Solution(wall.mesh)


@slow
def test_bladder_wall_valid(bladder):
    _, wall = bladder
    r = wall.report
    assert r["inverted_cells"] == 0 and r["degenerate_cells"] == 0 and r["overlapping_cells"] == 0, r
    assert r["valid"]
    assert r["layers"] == 2


@slow
def test_bladder_wall_in_world_coordinates(bladder):
    image, wall = bladder
    mask = np.asanyarray(image.dataobj) > 0
    affine = image.affine
    idx = np.argwhere(mask)
    corners = np.concatenate([idx - 0.5, idx + 0.5])
    world = corners @ affine[:3, :3].T + affine[:3, 3]
    lo, hi = world.min(axis=0), world.max(axis=0)
    wlo, whi = wall.mesh.points.min(axis=0), wall.mesh.points.max(axis=0)
    overlap = np.minimum(hi, whi) - np.maximum(lo, wlo)
    assert np.all(overlap > 0.9 * (hi - lo)), (lo, hi, wlo, whi)
    voxel = np.abs(np.diag(affine[:3, :3]))
    assert np.all(wlo > lo - voxel) and np.all(whi < hi + voxel), (lo, hi, wlo, whi)

    # and it hugs the organ: inside the wall is in the mask, outside it is not
    inverse = np.linalg.inv(affine)

    def in_mask(points):
        ijk = np.rint(points @ inverse[:3, :3].T + inverse[:3, 3]).astype(int)
        ok = np.all((ijk >= 0) & (ijk < mask.shape), axis=1)
        out = np.zeros(len(points), bool)
        out[ok] = mask[tuple(ijk[ok].T)]
        return out

    outer = wall.mesh.points[wall.mesh.outer_nodes]
    normals = outer_normals(wall)
    assert in_mask(outer - 3.0 * normals).mean() > 0.9
    assert in_mask(outer + 3.0 * normals).mean() < 0.1


@slow
def test_bladder_fe_system_solves(bladder, bladder_solution):
    _, wall = bladder
    sol = bladder_solution
    assert_skfem_orientation(sol, wall.mesh)
    assert_lumen_and_skin(sol, wall.mesh)
    assert np.all(np.isfinite(sol.raw)) and np.all(np.isfinite(sol.u))
    assert sol.residual < 1e-8
    assert sol.load_resultant < 1e-8
    assert sol.reactions < 1e-6
    # the wall expands: the lumen moves outwards
    inner = wall.mesh.inner_nodes
    outward = np.einsum("nk,nk->n", sol.u[inner], wall.inner.normals)
    assert outward.mean() > 0
    assert np.abs(sol.u).max() < 1e3 * PRESSURE / E * np.ptp(wall.mesh.points)
