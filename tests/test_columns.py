"""The MSS's column directions, and the wall they give where the organ is sharper than the wall.

On the S-bent flattened rectum of :mod:`thickwall.phantoms.corpus` (edges of curvature
radius 4.3 mm under a 5.5 mm wall) particles driven down the outer normals met at the
edges' centres of curvature, where the guard held them: 93.6 % of the inner nodes within
10 % of d. Columns that converge no faster than to a focus at depth 2 d reach the crease
of the inner level set.
"""

import numpy as np
import pytest

from thickwall import phantoms
from thickwall.phantoms import corpus
from thickwall.pipeline import Prepared, build_wall, fit_stage
from thickwall.wall.offset import MSSOptions
from thickwall.wall.offset.mss import column_directions, lattice_springs
from thickwall.errors import GeometryError


def ring_lattice(radius, n_theta=24, n_z=4, pitch=2.0):
    """A cylinder of quads: points (n, 3), outward normals (n, 3), quads."""
    theta = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    z = np.arange(n_z) * pitch
    th, zz = np.meshgrid(theta, z, indexing="ij")
    normals = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], -1).reshape(-1, 3)
    points = radius * normals + np.stack([0 * th, 0 * th, zz], -1).reshape(-1, 3)
    idx = np.arange(n_theta * n_z).reshape(n_theta, n_z)
    nxt = np.roll(idx, -1, axis=0)
    quads = np.stack([idx[:, :-1], nxt[:, :-1], nxt[:, 1:], idx[:, 1:]], -1).reshape(-1, 4)
    return points, normals, quads


def convergence(points, directions, springs, thickness):
    i, j = springs.T
    vec = points[j] - points[i]
    return np.einsum("ek,ek->e", directions[j] - directions[i], vec) / np.einsum("ek,ek->e", vec, vec) * thickness


def test_columns_are_the_normals_where_the_organ_is_blunt():
    points, normals, quads = ring_lattice(20.0)
    springs = lattice_springs(quads)
    columns = column_directions(points, normals, springs, np.full(len(points), 5.5), 0.5)
    assert np.array_equal(columns, normals)             # 5.5 / 20 = 0.275 < 0.5: untouched


def test_columns_over_a_sharp_edge_meet_below_the_wall():
    """An elliptic cylinder of semi-axes 30 x 6 mm (edges of curvature radius 1.2 mm, nodes
    0.3 mm apart there, 1.6 mm on the flats) under a 5.5 mm wall: the normals meet 1.2 mm
    deep; after the default 200 rounds the columns meet below the wall (measured: the
    fastest spring converges at 0.87 / t; 0.76 after 1000 rounds, short of the focus 0.5)."""
    points, normals, quads = ring_lattice(30.0, n_theta=120, n_z=3)
    # squash the circle into a rounded lens: sharp at theta = 0 and pi
    theta = np.arctan2(points[:, 1], points[:, 0])
    points = points * np.stack([np.ones(len(points)), 0.2 * np.ones(len(points)), np.ones(len(points))], 1)
    normals = np.stack([0.2 * np.cos(theta), np.sin(theta), np.zeros(len(theta))], 1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    springs = lattice_springs(quads)
    t = np.full(len(points), 5.5)
    before = convergence(points, normals, springs, 5.5)
    assert before.max() > 1.0                           # the normals meet above the wall
    columns = column_directions(points, normals, springs, t, 0.5)
    assert convergence(points, columns, springs, 5.5).max() < 1.0
    assert np.allclose(columns[np.abs(points[:, 1]) > 5.9], normals[np.abs(points[:, 1]) > 5.9], atol=0.2)
    assert np.allclose(np.linalg.norm(columns, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", columns, normals) > 0.3)    # still outward


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, float("nan")])
def test_focus_option_is_checked(bad):
    with pytest.raises(GeometryError, match="focus"):
        MSSOptions(focus=bad)


@pytest.mark.slow
def test_s_rectum_keeps_its_thickness_at_edges_sharper_than_the_wall():
    """d = 5.5 mm, 3 layers, 40K points (noise 0.3 mm, 1 % outliers): at least 95 % of the
    uncapped inner nodes within 10 % of d (measured 99.5 %; along the normals 93.6 %), and a
    valid wall (min scaled Jacobian >= 0.2)."""
    ph = corpus.s_rectum()
    stage = fit_stage(Prepared(phantoms.sample_cloud(ph, 40_000, 0.3, 0.01, 4.0, seed=1).points, "sphere"), 2.0)
    wall = build_wall(stage, 5.5, 3, "mss", truth=ph.truth)
    r = wall.report
    assert r["inverted_cells"] == r["degenerate_cells"] == r["overlapping_cells"] == 0 and r["valid"]
    assert r["scaled_jacobian"]["min"] >= 0.2
    free = wall.node_thickness >= 5.5 * 0.95
    assert free.mean() > 0.9
    assert np.mean(np.abs(wall.measured_thickness[free] / 5.5 - 1) <= 0.1) >= 0.95


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_column_directions_match_the_reference(seed):
    """The compiled rounds give the numpy reference's directions on a lens whose edges converge
    faster than the focus (nodes jittered, thickness varying), to rounding."""
    from thickwall.wall.offset.common import column_directions_reference

    rng = np.random.default_rng(seed)
    points, normals, quads = ring_lattice(30.0, n_theta=120, n_z=4)
    theta = np.arctan2(points[:, 1], points[:, 0])
    points = points * np.array([1.0, 0.2, 1.0]) + rng.normal(0, 0.05, points.shape)
    normals = np.stack([0.2 * np.cos(theta), np.sin(theta), np.zeros(len(theta))], 1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    springs = lattice_springs(quads)
    t = rng.uniform(3.0, 6.0, len(points))
    for rounds in (1, 7, 200):
        fast = column_directions(points, normals, springs, t, 0.5, rounds)
        slow = column_directions_reference(points, normals, springs, t, 0.5, rounds)
        assert not np.allclose(slow, normals)
        assert np.allclose(fast, slow, rtol=0, atol=1e-12)
