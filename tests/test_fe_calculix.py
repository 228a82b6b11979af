"""Issue 11's FE acceptance: an orthotropic thick tube in thickwall's material axes, solved by CalculiX.

A straight tube (outer radius 20 mm, wall d = 3 mm, 100 mm long, cut at both ends) is fitted
from a cloud and built by thickwall (4 mm quads); the deck is the Abaqus writer's, with the
material axes as ``*DISTRIBUTION`` + ``*ORIENTATION`` (local 1 = e1 circumferential,
2 = e2 longitudinal, 3 = e3 radial), both cut ends clamped (END_1, END_2) and a pressure p
on the lumen (S_INNER). The material is orthotropic in that frame, E1 = 10 E2.

Reference: far from the clamps (the end disturbance decays like exp(-x / l), l = (E_z /
E_theta)^(1/4) sqrt(R d) / (3 (1 - nu^2))^(1/4), at most about 10 mm here, so 50 mm from
the ends it is e^-5 of the membrane displacement: a tube 80 mm long put the axially
stiff case 3 % off, 100 mm long 0.6 %) the tube is in plane strain (clamped ends
keep its length), and a cylindrically orthotropic cylinder under internal pressure has
Lekhnitskii's solution. With the reduced compliances ``b_ij = S_ij - S_iz S_jz / S_zz``
(i, j in r, theta), equilibrium ``d(r s_r)/dr = s_t`` and compatibility
``e_r = d(r e_t)/dr`` give ``s_r = A r^(k-1) + B r^(-k-1)``, ``s_t = k (A r^(k-1) - B
r^(-k-1))`` with ``k = sqrt(b_rr / b_tt)``; ``s_r(a) = -p`` and ``s_r(b) = 0`` fix A and
B, and ``u(r) = r e_t = r (b_rt s_r + b_tt s_t)``. For k = 1 it is Lame's plane-strain
solution (checked below). a and b are the mesh's own mean radii at mid-length.

Checked: the mean radial displacement of the lumen nodes at mid-length within 5 % of the
reference with C3D8 and within 2 % with C3D20; swapping E1 and E2 (the same material turned
by 90 degrees about e3) makes the tube softer in hoop by the ratio the theory gives (within 5 %).
"""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from fe_tubes import tube_stage
from thickwall.export import write
from thickwall.pipeline import build_wall

RADIUS, LENGTH, SPACING, D, PRESSURE = 20.0, 100.0, 4.0, 3.0, 1e-3
#: Engineering constants in the local frame (1 = e1 hoop, 2 = e2 axial, 3 = e3 radial): E1 = 10 E2.
HOOP_STIFF = {"E": (10.0, 1.0, 1.0), "nu": (0.3, 0.3, 0.3), "G": (0.385, 0.385, 0.385)}
# The same material turned by 90 degrees about e3: E1 <-> E2, nu12 -> nu21 = nu12 E2 / E1, nu13 <-> nu23.
AXIAL_STIFF = {"E": (1.0, 10.0, 1.0), "nu": (0.03, 0.3, 0.3), "G": (0.385, 0.385, 0.385)}

needs_ccx = pytest.mark.skipif(shutil.which("ccx") is None, reason="CalculiX ccx is not installed")


def compliance(E, nu):
    """Normal compliances (3, 3) in the local axes 1, 2, 3 from E_i and nu_12, nu_13, nu_23 (Abaqus' convention)."""
    (e1, e2, e3), (n12, n13, n23) = E, nu
    return np.array([[1 / e1, -n12 / e1, -n13 / e1], [-n12 / e1, 1 / e2, -n23 / e2], [-n13 / e1, -n23 / e2, 1 / e3]])


def lekhnitskii_radial(r, a, b, p, local):
    """Radial displacement at r of a plane-strain orthotropic cylinder a..b under internal pressure p.

    ``local``: compliances in the axes (1 hoop, 2 axial, 3 radial).
    """
    order = [2, 0, 1]                                    # (r, theta, z)
    s = local[np.ix_(order, order)]
    beta = s[:2, :2] - np.outer(s[:2, 2], s[:2, 2]) / s[2, 2]
    k = np.sqrt(beta[0, 0] / beta[1, 1])
    coefficients = np.linalg.solve([[a ** (k - 1), a ** (-k - 1)], [b ** (k - 1), b ** (-k - 1)]], [-p, 0.0])
    power = np.array([r ** (k - 1), r ** (-k - 1)])
    sigma_r = coefficients @ power
    sigma_t = k * (coefficients * [1, -1]) @ power
    return r * (beta[0, 1] * sigma_r + beta[1, 1] * sigma_t)


def test_lekhnitskii_reduces_to_lame_for_an_isotropic_tube():
    a, b, e, nu, p = 17.0, 20.0, 2.0, 0.3, 0.01
    lame = p * a * (1 + nu) / (e * (b * b - a * a)) * ((1 - 2 * nu) * a * a + b * b)
    assert lekhnitskii_radial(a, a, b, p, compliance((e, e, e), (nu, nu, nu))) == pytest.approx(lame, rel=1e-12)


def _material(constants):
    values = [*constants["E"], *constants["nu"], *constants["G"]]
    return ("*ELASTIC, TYPE=ENGINEERING CONSTANTS\n" + ", ".join(f"{v:g}" for v in values[:8]) + ",\n"
            + f"{values[8]:g}, 0.\n")


STEP = f"""*BOUNDARY
END_1, 1, 3
END_2, 1, 3
*STEP
*STATIC
*DSLOAD
S_INNER, P, {PRESSURE:g}
*NODE PRINT, NSET=NALL
U
*END STEP
"""


def _solve(tmp_path, name, mesh, constants):
    """CalculiX's displacement of every node: (n, 3)."""
    write(tmp_path / f"{name}.inp", mesh, extra=STEP, materials=_material(constants))
    env = dict(os.environ, OMP_NUM_THREADS="1", CCX_NPROC_STIFFNESS="1")
    run = subprocess.run(["ccx", "-i", name], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    log = run.stdout + run.stderr
    assert run.returncode == 0 and "*ERROR" not in log, log[-2000:]
    rows = np.array([[float(v) for v in line.split()] for line in (tmp_path / f"{name}.dat").read_text().splitlines()
                     if re.match(r"^\s+\d+\s+[-+\d.E]+\s+[-+\d.E]+\s+[-+\d.E]+\s*$", line)])
    assert len(rows) == len(mesh.points)
    return rows[np.argsort(rows[:, 0]), 1:]


def _mid_length(mesh, u):
    """Mean radial displacement of the lumen's corner nodes at mid-length, and the radii a and b there."""
    inner, outer = mesh.points[mesh.inner_nodes], mesh.points[mesh.outer_nodes]
    mid = np.abs(inner[:, 2] - LENGTH / 2) < SPACING / 2
    radial = np.einsum("ij,ij->i", u[mesh.inner_nodes[mid], :2], inner[mid, :2]) / np.linalg.norm(inner[mid, :2], axis=1)
    return radial.mean(), np.linalg.norm(inner[mid, :2], axis=1).mean(), np.linalg.norm(outer[mid, :2], axis=1).mean()


def _reference(a, b, constants):
    return lekhnitskii_radial(a, a, b, PRESSURE, compliance(constants["E"], constants["nu"]))


@pytest.fixture(scope="module")
def stage():
    return tube_stage(RADIUS, LENGTH, SPACING)


@needs_ccx
@pytest.mark.slow
def test_orthotropic_tube_in_the_exported_frame_matches_lekhnitskii(stage, tmp_path):
    mesh = build_wall(stage, D, 3, "normal").mesh
    results = {}
    for name, constants in (("hoop_stiff", HOOP_STIFF), ("axial_stiff", AXIAL_STIFF)):
        u, a, b = _mid_length(mesh, _solve(tmp_path, name, mesh, constants))
        results[name] = u, _reference(a, b, constants)
    for name, (u, reference) in results.items():
        assert u == pytest.approx(reference, rel=0.05), name
    # Turning the stiff direction from hoop to axial: the hoop gets 10 times softer, the
    # displacement grows by the ratio the theory gives (about 9.3 here, not 10).
    fe_ratio = results["axial_stiff"][0] / results["hoop_stiff"][0]
    theory_ratio = results["axial_stiff"][1] / results["hoop_stiff"][1]
    assert theory_ratio > 8
    assert fe_ratio == pytest.approx(theory_ratio, rel=0.05)


@needs_ccx
@pytest.mark.slow
def test_20_node_tube_matches_lekhnitskii_within_2_percent(stage, tmp_path):
    mesh = build_wall(stage, D, 1, "normal", order=2).mesh          # one quadratic layer through the wall
    assert mesh.order == 2
    u, a, b = _mid_length(mesh, _solve(tmp_path, "quadratic", mesh, HOOP_STIFF))
    assert u == pytest.approx(_reference(a, b, HOOP_STIFF), rel=0.02)
