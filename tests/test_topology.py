"""Tests of thickwall.topology (boundary loops, closed manifolds, components)."""

import numpy as np
import pytest

from thickwall.mesh import topology
from thickwall.errors import GeometryError

from meshes import icosphere, grid, box, cylinder, merge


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
