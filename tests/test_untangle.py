"""The patch untangler: exact corner gradients, folds undone by joint moves, never a worse patch."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from thickwall.wall.quality import scaled_jacobians
from thickwall.wall.untangle import _node_gradient, _penalty, column_cells, corner_jacobians, untangle_patches

CUBE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 32 - 1), st.floats(0.05, 0.45), st.floats(0.0, 1.0))
def test_corner_jacobians_and_their_gradient_are_exact(seed, noise, target):
    rng = np.random.default_rng(seed)
    points = CUBE + noise * rng.standard_normal((8, 3))
    cells = np.arange(8)[None]
    # the minimum over the corners is the scaled Jacobian the quality checks use
    assert corner_jacobians(points, cells).min() == pytest.approx(scaled_jacobians(points, cells)[0], abs=1e-12)
    value, grad = _node_gradient(points, cells, target, 4.0)
    step = 1e-6
    numeric = np.zeros_like(points)
    for i in range(8):
        for d in range(3):
            moved = points.copy()
            moved[i, d] += step
            back = points.copy()
            back[i, d] -= step
            numeric[i, d] = (_node_gradient(moved, cells, target, 4.0)[0]
                             - _node_gradient(back, cells, target, 4.0)[0]) / (2 * step)
    np.testing.assert_allclose(grad, numeric, atol=1e-6 * max(1.0, np.abs(numeric).max()))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2 ** 32 - 1), st.integers(1, 40), st.floats(0.0, 1.0), st.sampled_from([2.0, 4.0]))
def test_the_compiled_penalty_is_the_numpy_one(seed, m, target, power):
    # any cells, repeated corners (zero edges) included
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(12, 3))
    cells = rng.integers(0, 12, size=(m, 8))
    value, grad = _penalty(points, cells, target, power)
    ref_value, ref_grad = _node_gradient(points, cells, target, power)
    assert value == pytest.approx(ref_value, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(grad, ref_grad, rtol=1e-9, atol=1e-9)


def _plate_wall(k: int, layers: int = 2, depth: float = 2.0):
    i, j = np.meshgrid(np.arange(float(k)), np.arange(float(k)), indexing="ij")
    v = np.column_stack([i.ravel(), j.ravel(), np.zeros(k * k)])
    idx = np.arange(k * k).reshape(k, k)
    q = np.column_stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()])
    columns = np.stack([v - [0, 0, depth * l / layers] for l in range(layers + 1)])
    return columns, idx, q


def _on_floor(depth):
    def snap(points):
        out = np.array(points, float)
        out[:, 2] = -depth
        return out
    return snap


def _shuffled(seed):
    """A plate wall whose inner ends and layer nodes over a 4 x 4 block are shuffled."""
    rng = np.random.default_rng(seed)
    columns, idx, q = _plate_wall(8)
    inside = idx[2:6, 2:6].ravel()
    columns[-1, inside, :2] += rng.uniform(-0.9, 0.9, size=(len(inside), 2))
    columns[1, inside] = 0.5 * (columns[0, inside] + columns[-1, inside]) + rng.normal(0, 0.3, (len(inside), 3))
    return columns, idx, q


@pytest.mark.parametrize("seed", [8, 9])
def test_a_fold_the_one_node_optimisers_leave_is_undone_by_moving_the_patch_together(seed):
    from thickwall.mesh import QuadSurface
    from thickwall.wall.offset.geometric import _optimise, _optimise_layers
    columns, idx, q = _shuffled(seed)
    outer = QuadSurface(columns[0], q, np.tile([0, 0, 1.0], (len(columns[0]), 1)))
    levels, snap = np.array([0.0, 0.5, 1.0]), _on_floor(2.0)
    local, _ = _optimise(outer, columns, levels, snap, 0.3, 8)
    local, _ = _optimise_layers(outer, local, 0.3, 8)
    local, _ = _optimise(outer, local, levels, snap, 0.3, 8)
    cells = column_cells(q, columns.shape[1], 2)
    assert (scaled_jacobians(local.reshape(-1, 3), cells) <= 0).any()        # one node at a time: a fold stays
    done, moved = untangle_patches(local, q, snap, goal=0.3)
    after = scaled_jacobians(done.reshape(-1, 3), cells)
    assert moved >= 2 and after.min() > 0.3
    np.testing.assert_array_equal(done[0], columns[0])                 # the outer side stays
    np.testing.assert_allclose(done[-1, :, 2], -2.0)                    # the inner nodes on their surface


@pytest.mark.parametrize("seed", range(4))
def test_a_patch_is_never_left_worse(seed):
    # Whatever the optimiser finds, no patch ends with more inverted cells, or as many and
    # a lower worst one (here one patch: the shuffled block).
    columns, idx, q = _shuffled(seed)
    cells = column_cells(q, columns.shape[1], 2)
    before = scaled_jacobians(columns.reshape(-1, 3), cells)
    done, moved = untangle_patches(columns, q, _on_floor(2.0), goal=0.3)
    after = scaled_jacobians(done.reshape(-1, 3), cells)
    assert (after <= 0).sum() < (before <= 0).sum() or ((after <= 0).sum() == (before <= 0).sum()
                                                       and after.min() >= before.min())
    np.testing.assert_array_equal(done[0], columns[0])


def test_fixed_columns_and_a_held_inner_side_stay():
    columns, idx, q = _plate_wall(6)
    columns[1, idx[2, 2]] += [0.9, 0.4, 0.0]                            # a layer node pushed aside
    columns[-1, idx[1, 1]] += [0.6, 0.0, 0.0]
    rim = np.zeros(columns.shape[1], bool)
    rim[np.concatenate([idx[0], idx[-1], idx[:, 0], idx[:, -1]])] = True
    done, moved = untangle_patches(columns, q, None, goal=0.5, fixed=rim)
    assert moved >= 1
    np.testing.assert_array_equal(done[:, rim], columns[:, rim])
    np.testing.assert_array_equal(done[-1], columns[-1])                # no snap: the inner side stays
    cells = column_cells(q, columns.shape[1], 2)
    assert scaled_jacobians(done.reshape(-1, 3), cells).min() > scaled_jacobians(columns.reshape(-1, 3), cells).min()
    # nothing under the goal: nothing moves
    clean, _, _ = _plate_wall(6)
    same, none = untangle_patches(clean, q, _on_floor(2.0), goal=0.3)
    assert none == 0
    np.testing.assert_array_equal(same, clean)


def test_a_move_that_makes_the_inner_side_cross_itself_is_refused():
    columns, idx, q = _shuffled(3)
    start = columns.copy()
    assert untangle_patches(columns, q, _on_floor(2.0), goal=0.3)[1] > 0          # without the guard it moves

    def overlaps(c):                       # any change is called a crossing
        return np.full(len(q), not np.array_equal(c, start))

    done, moved = untangle_patches(columns, q, _on_floor(2.0), goal=0.3, overlaps=overlaps)
    assert moved == 0
    np.testing.assert_array_equal(done, start)


def test_the_wall_cells_are_layered_over_the_quads():
    columns, idx, q = _plate_wall(3, layers=3)
    cells = column_cells(q, columns.shape[1], 3)
    assert cells.shape == (3 * len(q), 8)
    assert scaled_jacobians(columns.reshape(-1, 3), cells).min() > 0.99          # flat plate: cubes of 1 x 1 x 2/3
