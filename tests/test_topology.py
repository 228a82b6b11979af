"""Tests of thickwall.topology (boundary loops, closed manifolds, components)."""

import numpy as np
import pytest

from thickwall.mesh import topology
from thickwall.errors import GeometryError

from meshes import icosphere, grid, box, cylinder, merge, torus, with_tiny_handle


# ------------------------------------------------------------------- topology


def test_boundary_loops():
    v, f = cylinder(24, 5)
    loops = topology.boundary_loops(f)
    assert len(loops) == 2 and [len(x) for x in loops] == [24, 24]
    edges = {tuple(e) for e in f[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2)}
    z = []
    for loop in loops:
        assert loop[0] == loop.min()
        for a, b in zip(loop, np.roll(loop, -1)):
            assert (a, b) in edges and (b, a) not in edges   # consecutive, boundary, oriented
        z.append(np.ptp(v[loop, 2]))
    assert max(z) == 0
    assert {v[loops[0][0], 2], v[loops[1][0], 2]} == {0.0, 2.0}
    assert topology.boundary_loops(icosphere(2)[1]) == []
    loops = topology.boundary_loops(grid(6)[1])
    assert len(loops) == 1 and len(loops[0]) == 20
    # two holes of different size, punched in a sphere
    v, f = icosphere(3)
    hole = np.any(f == 0, axis=1) | np.all(np.isin(f, np.flatnonzero(v[:, 2] < -0.9)), axis=1)
    loops = topology.boundary_loops(f[~hole])
    assert len(loops) == 2 and len(loops[0]) > len(loops[1]) == 5


def test_boundary_loops_non_manifold():
    f = np.array([[0, 1, 2], [0, 3, 4]])        # bow-tie: vertex 0 has two outgoing boundary edges
    with pytest.raises(GeometryError):
        topology.boundary_loops(f)


def test_is_closed_manifold():
    assert topology.is_closed_manifold(icosphere(2)[1])
    assert topology.is_closed_manifold(box(2)[1])
    assert not topology.is_closed_manifold(cylinder()[1])
    f = icosphere(2)[1].copy()
    f[3] = f[3, ::-1]
    assert not topology.is_closed_manifold(f)
    assert not topology.is_closed_manifold(np.concatenate([icosphere(1)[1], icosphere(1)[1][:1]]))
    assert not topology.is_closed_manifold(np.empty((0, 3), int))


def test_connected_components():
    v, f = merge(icosphere(1), box(1))
    labels = topology.connected_components(f, len(v) + 1)
    assert labels.shape == (len(v) + 1,)
    assert len(np.unique(labels)) == 3
    assert len(np.unique(labels[:42])) == 1 and labels[0] != labels[42] and labels[-1] not in labels[:-1]


# ------------------------------------------------------------------- fast np.unique(axis=0)

from hypothesis import given, settings, strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(arrays(np.int64, st.tuples(st.integers(0, 60), st.just(2)), elements=st.integers(0, 12)))
def test_unique_edges_is_numpys_unique_of_rows(edges):
    expected = np.unique(edges, axis=0) if len(edges) else edges
    assert np.array_equal(topology.unique_edges(edges), expected.reshape(-1, 2))


@settings(max_examples=60, deadline=None)
@given(arrays(np.int64, st.tuples(st.integers(1, 60), st.integers(1, 4)), elements=st.integers(-3, 9)))
def test_row_ids_are_numpys_inverse(rows):
    assert np.array_equal(topology.row_ids(rows), np.unique(rows, axis=0, return_inverse=True)[1].ravel())


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 80), st.just(3)), elements=st.floats(-20, 20)),
       st.floats(0.5, 8.0))
def test_one_point_per_cell_is_numpys_first_of_each_row(points, cell):
    """The MSS's collision sampling keeps the first point of each occupied cube, in the order of
    np.unique over the cubes' integer keys."""
    from thickwall.wall.offset.mss import _one_per_cell

    keys = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    assert np.array_equal(_one_per_cell(points, cell), np.unique(keys, axis=0, return_index=True)[1])


def test_quad_boundary_edges_of_an_open_strip():
    """Two quads side by side: the six edges used once, as each quad runs them; none on a closed cube."""
    quads = np.array([[0, 1, 4, 3], [1, 2, 5, 4]])
    edges = {tuple(e) for e in topology.quad_boundary_edges(quads)}
    assert edges == {(0, 1), (1, 2), (2, 5), (5, 4), (4, 3), (3, 0)}
    cube = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
    assert len(topology.quad_boundary_edges(cube)) == 0


@settings(max_examples=60, deadline=None)
@given(arrays(np.int64, st.tuples(st.integers(1, 60), st.integers(1, 4)), elements=st.integers(0, 9)))
def test_row_keys_order_rows_as_numpy_does(rows):
    """Equal keys for equal rows, and np.unique of the keys gives np.unique(axis=0)'s rows, first
    occurrences and inverse."""
    unique, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
    _, key_first, key_inverse = np.unique(topology.row_keys(rows), return_index=True, return_inverse=True)
    assert np.array_equal(rows[key_first], unique)
    assert np.array_equal(key_first, first) and np.array_equal(key_inverse.ravel(), inverse.ravel())


def test_row_keys_fall_back_to_row_ids_where_the_radix_overflows():
    rows = np.array([[2 ** 40, 5, 2 ** 30], [0, 0, 0], [2 ** 40, 5, 2 ** 30]])
    keys = topology.row_keys(rows)
    assert keys[0] == keys[2] != keys[1] and keys[1] < keys[0]


def test_masked_regions_join_masked_corners_of_a_face_diagonals_included():
    masked_regions = topology.masked_regions
    # A strip of 3 quads over nodes 0-7 (top 0-3, bottom 4-7): nodes 0 and 5 share quad 0 only
    # by its diagonal, node 3 is masked alone at the far end.
    quads = np.array([[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6]])
    mask = np.zeros(8, bool)
    mask[[0, 5, 3]] = True
    label, touched, piece = masked_regions(quads, mask)
    assert label[0] == label[5] != label[3]
    assert len(set(label[[1, 2, 4, 6, 7]]) | {label[0], label[3]}) == 7        # the others alone
    assert touched.tolist() == [0, 1, 2]
    assert piece.tolist() == [label[0], label[5], label[3]]
    # on triangles, the components of the masked vertices' own edges
    triangles = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6]])
    far = np.array([1, 1, 0, 1, 1, 0, 0], bool)
    label = masked_regions(triangles, far)[0]
    assert label[0] == label[1] and label[3] == label[4] and label[0] != label[3]
    assert len(masked_regions(quads, np.zeros(8, bool))[1]) == 0


def test_handles_count_the_genus():
    """0 for a sphere, a disc and an open tube (an organ's surfaces), 1 for a torus and for a
    sphere with a tunnel a triangle wide, summed over pieces."""
    assert topology.handles(icosphere(3)[1]) == 0
    assert topology.handles(grid(4)[1]) == 0
    assert topology.handles(cylinder()[1]) == 0
    assert topology.handles(torus()[1]) == 1
    assert topology.handles(with_tiny_handle(3)[1]) == 1
    assert topology.handles(merge(torus(), with_tiny_handle(3), icosphere(2))[1]) == 2
    assert topology.handles(np.empty((0, 3), int)) == 0
