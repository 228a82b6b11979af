"""thickwall.wall.hexmesh.end_labels: cut ends of an open wall, numbered by a fixed rule.

Walls stacked on hand-made quad grids: a tube open at both ends (rims of different
sizes), a cup (one rim), a closed box (no rim), two tubes whose rims touch at one
vertex, and a 20-node version of the tube (mid-edge nodes labelled too).
"""

from __future__ import annotations

import numpy as np

from thickwall.mesh import HexMesh, QuadSurface
from thickwall.wall.hexmesh import build_hexmesh, end_labels


def tube_grid(n_around=12, n_rows=5, radius=10.0, length=20.0, taper=0.0, shift=(0.0, 0.0, 0.0)):
    """Outward quads of an open tube along z (rows 0..n_rows-1), radius growing by ``taper`` per row."""
    a = 2 * np.pi * np.arange(n_around) / n_around
    rows = []
    for r in range(n_rows):
        rad = radius + taper * r
        rows.append(np.stack([rad * np.cos(a), rad * np.sin(a), np.full(n_around, length * r / (n_rows - 1))], 1))
    points = np.concatenate(rows) + np.asarray(shift)
    i, j = np.meshgrid(np.arange(n_around), np.arange(n_rows - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    k = lambda ii, jj: jj * n_around + ii % n_around
    quads = np.stack([k(i, j), k(i + 1, j), k(i + 1, j + 1), k(i, j + 1)], 1)
    normals = points - points.mean(0) * [0, 0, 1]
    normals[:, 2] = 0
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return points, quads, normals


def wall_of(points, quads, normals, layers=2, depth=1.0):
    outer = QuadSurface(points, quads, normals)
    inner = outer.with_points(points - depth * normals, normals)
    return build_hexmesh(outer, inner, layers)


def test_tube_has_two_ends_through_all_layers():
    points, quads, normals = tube_grid(n_around=12, n_rows=5, taper=1.0)
    mesh = wall_of(points, quads, normals, layers=3)
    labels = end_labels(mesh)
    assert labels.shape == (len(mesh.points),)
    n = len(points)
    for end, row in ((1, 0), (2, 4)):      # same vertex count: the lower centroid (z = 0) is end 1
        column = np.concatenate([row * 12 + np.arange(12) + level * n for level in range(4)])
        assert np.all(labels[column] == end)
    assert np.sum(labels > 0) == 2 * 12 * 4


def test_more_vertices_comes_first():
    small = tube_grid(n_around=8, n_rows=3, radius=5.0)
    big = tube_grid(n_around=16, n_rows=3, radius=5.0, shift=(100.0, 0.0, 0.0))
    points = np.concatenate([small[0], big[0]])
    quads = np.concatenate([small[1], big[1] + len(small[0])])
    mesh = wall_of(points, quads, np.concatenate([small[2], big[2]]), layers=1, depth=0.5)
    labels = end_labels(mesh)
    s, b = 0, len(small[0])
    assert np.all(labels[b + np.arange(16)] == 1)               # big tube, bottom rim (z = 0)
    assert np.all(labels[b + 32 + np.arange(16)] == 2)          # big tube, top rim
    assert np.all(labels[s + np.arange(8)] == 3)                # small tube, bottom
    assert np.all(labels[s + 16 + np.arange(8)] == 4)
    assert np.all(labels[len(points) + b + np.arange(16)] == 1)  # inner level too


def test_cup_has_one_end_and_closed_box_none():
    points, quads, normals = tube_grid(n_around=8, n_rows=4)
    # Close the bottom with a fan of quads around a centre node: a cup.
    centre = len(points)
    p = np.concatenate([points, [[0.0, 0.0, -3.0]]])
    nrm = np.concatenate([normals, [[0.0, 0.0, -1.0]]])
    i = np.arange(0, 8, 2)
    bottom = np.stack([centre * np.ones(4, int), (i + 2) % 8, i + 1, i], 1)
    cup = wall_of(p, np.concatenate([quads, bottom]), nrm, layers=2, depth=0.5)
    labels = end_labels(cup)
    assert set(np.unique(labels)) == {0, 1}
    assert np.all(labels[3 * 8 + np.arange(8)] == 1)          # the top rim, outer level
    assert labels[centre] == 0
    box = wall_of(*closed_box(), layers=2, depth=0.1)
    assert not end_labels(box).any()


def closed_box():
    """The 6 faces of the unit cube as outward quads."""
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    quads = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
    normals = (points - 0.5) / np.linalg.norm(points - 0.5, axis=1, keepdims=True)
    return points, quads, normals


def test_rims_touching_at_a_vertex_stay_two_ends():
    a = tube_grid(n_around=8, n_rows=3, radius=5.0, length=10.0)
    b = tube_grid(n_around=8, n_rows=3, radius=5.0, length=10.0, shift=(10.0, 0.0, 0.0))
    # Make b's vertex 4 (angle pi, x = 5) at row 0 the same vertex as a's vertex 0 at row 0.
    shared_b = 4
    offset = len(a[0])
    index_b = np.arange(len(b[0])) + offset
    index_b[shared_b] = 0
    index_b[shared_b + 1:] -= 1
    points = np.concatenate([a[0], np.delete(b[0], shared_b, axis=0)])
    normals = np.concatenate([a[2], np.delete(b[2], shared_b, axis=0)])
    quads = np.concatenate([a[1], index_b[b[1]]])
    mesh = wall_of(points, quads, normals, layers=1, depth=0.5)
    labels = end_labels(mesh)
    # Four rims: a's and b's bottom (8 outer nodes each, sharing node 0) and tops.
    assert set(np.unique(labels)) == {0, 1, 2, 3, 4}
    assert labels[0] >= 1 and labels[len(points)] == labels[0]


def test_quadratic_cells_label_their_mid_edge_nodes():
    points, quads, normals = tube_grid(n_around=10, n_rows=3)
    mesh = wall_of(points, quads, normals, layers=1)
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                      [0, 4], [1, 5], [2, 6], [3, 7]])
    cells = mesh.hexahedra
    pairs = np.sort(cells[:, edges].reshape(-1, 2), axis=1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    mids = len(mesh.points) + inverse.reshape(len(cells), 12)
    quadratic = HexMesh(np.concatenate([mesh.points, mesh.points[unique].mean(axis=1)]),
                        np.concatenate([cells, mids], axis=1), mesh.layer, mesh.outer_nodes, mesh.inner_nodes,
                        mesh.surface_quads)
    labels = end_labels(quadratic)
    mid_points = quadratic.points[len(mesh.points):]
    on_rim = np.isclose(mid_points[:, 2], 0) | np.isclose(mid_points[:, 2], 20)
    assert np.all((labels[len(mesh.points):] > 0) == on_rim)
    assert np.all(labels[len(mesh.points):][np.isclose(mid_points[:, 2], 0)] == 1)
