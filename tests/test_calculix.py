"""CalculiX (ccx) solves the exported decks as written; skipped where ccx is not installed.

* Issue 10: an open segment (tube cut at both ends) with both END sets clamped and pressure on
  S_INNER, in the default deck (neo-Hookean placeholder layers), C3D8 and C3D20: exit 0, finite
  displacements, every lumen node between the clamps moves out.
* The material axes: one cube with E1 = 100 E2 stretches 100 times more along x when e1 is
  turned from x onto y.
* Issue 11: a straight thick tube (r = 20 mm, d = 3 mm, 100 mm long, both ends clamped,
  internal pressure) with an orthotropic material in the exported per-element frame (e1
  circumferential, e2 along the tube): the radial displacement of the lumen at mid-length
  against the plane-strain solution of a cylindrically orthotropic thick tube (Lekhnitskii:
  sigma_r = C1 r^(k-1) + C2 r^(-k-1), sigma_theta = k (C1 r^(k-1) - C2 r^(-k-1)),
  k = sqrt(beta_rr / beta_tt) from the compliances reduced by eps_z = 0), within 5 %, for
  E1 = 10 E2 and for E1 and E2 swapped (the same material turned 90 degrees about e3).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from test_export_fe import HEIGHT, quadratic, torus_wall, tube_wall
from thickwall.export import write
from thickwall.mesh import HexMesh
from thickwall.wall.hexmesh import end_labels

needs_ccx = pytest.mark.skipif(shutil.which("ccx") is None, reason="CalculiX ccx is not installed")


def _solve(tmp_path, name, text, n_points):
    """Run ccx on the deck ``text``; the displacement (n_points, 3) of every node, by node number."""
    (tmp_path / f"{name}.inp").write_text(text)
    env = dict(os.environ, OMP_NUM_THREADS="1", CCX_NPROC_STIFFNESS="1")
    run = subprocess.run(["ccx", "-i", name], cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    log = run.stdout + run.stderr
    assert run.returncode == 0 and "*ERROR" not in log, log[-2000:]
    dat = (tmp_path / f"{name}.dat").read_text()
    rows = np.array([[float(v) for v in line.split()] for line in dat.splitlines()
                     if re.match(r"^\s+\d+\s+[-+\d.E]+\s+[-+\d.E]+\s+[-+\d.E]+\s*$", line)])
    assert len(rows) == n_points
    return rows[np.argsort(rows[:, 0]), 1:]


def _ccx(tmp_path, name, mesh, step, **options):
    """Write ``mesh`` with ``step`` appended and solve it."""
    text = write(tmp_path / f"{name}.inp", mesh, extra=step, **options).read_text()
    return _solve(tmp_path, name, text, len(mesh.points))


def _uncomment_example(text):
    """The deck as written, with its commented example step (clamp END_1 and END_2, pressurise S_INNER) on."""
    head, example = text.split("** Example step", 1)
    lines = example.splitlines()[1:]
    assert lines and all(line.startswith("** ") for line in lines)
    return head + "\n".join(line[3:] for line in lines) + "\n"


@needs_ccx
@pytest.mark.parametrize("order", [1, 2])
def test_calculix_inflates_the_open_segment_clamped_at_both_ends(order, tmp_path):
    """Issue 10's acceptance: the deck as written (placeholder neo-Hookean layers, END sets), with its
    example step uncommented (END_1 and END_2 clamped, 0.5 kPa on S_INNER, NLGEOM), solves."""
    mesh = tube_wall(names=("mucosa", "muscularis"))
    mesh = quadratic(mesh) if order == 2 else mesh
    deck = _uncomment_example(write(tmp_path / "segment.inp", mesh).read_text())
    u = _solve(tmp_path, "segment", deck, len(mesh.points))
    assert np.all(np.isfinite(u))
    ends = end_labels(mesh) > 0
    assert np.abs(u[ends]).max() == 0.0
    inner = mesh.inner_nodes[~ends[mesh.inner_nodes]]
    x = mesh.points[inner]
    radial = np.einsum("ij,ij->i", u[inner, :2], x[:, :2]) / np.linalg.norm(x[:, :2], axis=1)
    assert np.all(radial > 0)  # the cavity grows everywhere between the clamps
    mid = np.isclose(x[:, 2], HEIGHT / 2) if order == 1 else np.abs(x[:, 2] - HEIGHT / 2) < 1.6
    assert radial[mid].min() > radial.mean() * 0.9  # and most at mid-length


@needs_ccx
def test_calculix_inflates_a_closed_wall_held_as_the_deck_says(tmp_path):
    """A closed wall (a torus) has no END sets: its example step holds it by three nodes instead."""
    mesh = torus_wall()
    text = write(tmp_path / "closed.inp", mesh).read_text()
    assert "END_" not in text
    u = _solve(tmp_path, "closed", _uncomment_example(text), len(mesh.points))
    assert np.all(np.isfinite(u))
    centre = mesh.points[mesh.inner_nodes] * [1, 1, 0]
    tube_axis = centre / np.linalg.norm(centre, axis=1, keepdims=True) * 30.0
    outward = mesh.points[mesh.inner_nodes] - tube_axis
    outward /= np.linalg.norm(outward, axis=1, keepdims=True)
    radial = np.einsum("ij,ij->i", u[mesh.inner_nodes], outward)
    assert radial.mean() > 0 and (radial > 0).mean() > 0.9  # the lumen widens


ORTHOTROPIC = "*ELASTIC, TYPE=ENGINEERING CONSTANTS\n100., 1., 1., 0., 0., 0., 0.5, 0.5,\n0.5, 0.\n"

PULL_X = """*NSET, NSET=X1
2, 3, 6, 7
*BOUNDARY
1, 1, 3
4, 1, 1
4, 3, 3
5, 1, 2
8, 1, 1
*STEP
*STATIC
*CLOAD
X1, 1, 0.25
*NODE PRINT, NSET=NALL
U
*END STEP
"""


@needs_ccx
def test_calculix_honours_the_material_axes(tmp_path):
    """One unit cube, E1 = 100 E2, pulled along x: turning e1 from x onto y makes it 100 times softer."""
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1.0]])
    cube = HexMesh(corners, [np.arange(8)], [0], [4, 5, 6, 7], [0, 1, 2, 3], [[0, 1, 2, 3]])
    stretch = {}
    for name, e1, e2 in (("along", [1, 0, 0], [0, 1, 0]), ("across", [0, 1, 0], [-1, 0, 0])):
        oriented = cube.replace(cell_data={"e1": [e1], "e2": [e2]})
        stretch[name] = _ccx(tmp_path, name, oriented, PULL_X, materials=ORTHOTROPIC)[1, 0]
    assert stretch["along"] == pytest.approx(4 * 0.25 / 100, rel=0.02)  # 1 N on 1 mm^2, E1 = 100 MPa
    assert stretch["across"] / stretch["along"] == pytest.approx(100, rel=0.05)


def lekhnitskii_radial(r, a, b, p, e, nu):
    """Radial displacement at r of a cylindrically orthotropic tube a..b under internal pressure p, eps_z = 0.

    ``e`` = (E_theta, E_z, E_r) and ``nu`` = (nu_theta_z, nu_theta_r, nu_z_r), as Abaqus'
    engineering constants with 1 = e1 (theta), 2 = e2 (z), 3 = e3 (r).
    """
    (e1, e2, e3), (n12, n13, n23) = e, nu
    s = np.array([[1 / e1, -n12 / e1, -n13 / e1], [-n12 / e1, 1 / e2, -n23 / e2], [-n13 / e1, -n23 / e2, 1 / e3]])
    beta = s - np.outer(s[:, 1], s[:, 1]) / s[1, 1]        # plane strain: sigma_z eliminated
    b_tt, b_rr, b_rt = beta[0, 0], beta[2, 2], beta[2, 0]
    k = np.sqrt(b_rr / b_tt)
    c1, c2 = np.linalg.solve([[a ** (k - 1), a ** (-k - 1)], [b ** (k - 1), b ** (-k - 1)]], [-p, 0.0])
    sigma_r, sigma_t = c1 * r ** (k - 1) + c2 * r ** (-k - 1), k * (c1 * r ** (k - 1) - c2 * r ** (-k - 1))
    return r * (b_rt * sigma_r + b_tt * sigma_t)


LINEAR_CLAMPED = """*BOUNDARY
END_1, 1, 3
END_2, 1, 3
*STEP
*STATIC
*DSLOAD
S_INNER, P, 0.01
*NODE PRINT, NSET=NALL
U
*END STEP
"""


@needs_ccx
@pytest.mark.slow
def test_calculix_orthotropic_tube_in_the_exported_frame_matches_theory(tmp_path):
    a, b, length = 17.0, 20.0, 100.0
    mesh = tube_wall(n_theta=24, n_z=27, layers=2, r_out=b, d=b - a, height=length)  # a ring at z = 50
    inner = mesh.inner_nodes[np.isclose(mesh.points[mesh.inner_nodes, 2], length / 2)]
    x = mesh.points[inner]
    measured, expected = {}, {}
    for name, e, nu in (("hoop", (10.0, 1.0, 1.0), (0.3, 0.3, 0.3)),       # E1 = 10 E2
                        ("axial", (1.0, 10.0, 1.0), (0.03, 0.3, 0.3))):    # the same turned: E2 = 10 E1
        material = (f"*ELASTIC, TYPE=ENGINEERING CONSTANTS\n{e[0]}, {e[1]}, {e[2]}, {nu[0]}, {nu[1]}, {nu[2]}, "
                    "0.4, 0.4,\n0.4, 0.\n")
        u = _ccx(tmp_path, name, mesh, LINEAR_CLAMPED, materials=material, element="C3D8I")[inner]
        radial = np.einsum("ij,ij->i", u[:, :2], x[:, :2]) / np.linalg.norm(x[:, :2], axis=1)
        assert radial.std() < 1e-3 * radial.mean()  # axisymmetric, although each cell has its own frame
        measured[name], expected[name] = radial.mean(), lekhnitskii_radial(a, a, b, 0.01, e, nu)
        assert measured[name] == pytest.approx(expected[name], rel=0.05), (name, measured[name], expected[name])
    ratio = measured["axial"] / measured["hoop"]
    assert ratio == pytest.approx(expected["axial"] / expected["hoop"], rel=0.05) and ratio > 5
