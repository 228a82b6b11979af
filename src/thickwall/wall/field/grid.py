"""A sparse narrow band of a regular voxel grid: its nodes, lookups and interpolation.

The fields solved in the wall (:mod:`~thickwall.wall.field.distance`,
:mod:`~thickwall.wall.field.harmonic`) live on the nodes of a regular grid of spacing
``h`` that lie within a few voxels of the wall; only those nodes are stored. A node is
named by its linear index ``(i * ny + j) * nz + k`` in the grid's bounding box; the
band keeps those indices sorted. A node's place in the band's arrays is looked up in a
two-level table (compiled, built on first use): a dense array over blocks of 4 x 4 x 4
nodes of the box (1/64 of its nodes) points to a slot table of each block the band
touches. The whole box is never made dense (the corpus's 1.1 m whole colon: 2.8 million
band nodes at 0.625 mm). The lookup gives exactly what a ``searchsorted`` on the sorted
indices gives (:meth:`BandGrid.find_sorted`, kept as its reference); on that colon the
searches took 7.9 s of its build, the lookups 2.9 s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

__all__ = ["BandGrid", "NEIGHBOURS", "node_at", "ijk_at"]

#: The six axis neighbours of a node, as (axis, step).
NEIGHBOURS = tuple((axis, step) for axis in range(3) for step in (-1, 1))

# The 8 corners of a voxel, offsets (di, dj, dk), in the order of trilinear weights.
_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)
#: Edge of the lookup table's blocks, in nodes.
_BLOCK = 4


@njit(cache=True, inline="always")
def ijk_at(linear, shape):
    """Integer grid coordinates (i, j, k) of one linear index in a box of ``shape`` (compiled code)."""
    rest = linear // shape[2]
    return rest // shape[1], rest % shape[1], linear % shape[2]


@njit(cache=True, inline="always")
def _block_slot(i, j, k, shape):
    """The block of the lookup table that holds node (i, j, k) of the box, and its slot in it."""
    nb1 = (shape[1] + _BLOCK - 1) // _BLOCK
    nb2 = (shape[2] + _BLOCK - 1) // _BLOCK
    return (((i // _BLOCK) * nb1 + j // _BLOCK) * nb2 + k // _BLOCK,
            ((i % _BLOCK) * _BLOCK + j % _BLOCK) * _BLOCK + k % _BLOCK)


@njit(cache=True)
def _block_table(index, shape):
    """The lookup table of sorted linear ``index`` in a box of ``shape``: ``(blocks, slots)``.

    ``blocks`` (one per block of ``_BLOCK``^3 nodes of the box) holds the block's row of
    ``slots`` or -1; ``slots`` (rows, _BLOCK^3) the band position of each node of a block, or -1
    (int32 both: a band has fewer than 2^31 nodes, and the table is half the size).
    """
    total = 1
    for axis in range(3):
        total *= (shape[axis] + _BLOCK - 1) // _BLOCK
    blocks = np.full(total, -1, np.int32)
    rows = 0
    for pos in range(len(index)):
        i, j, k = ijk_at(index[pos], shape)
        b = _block_slot(i, j, k, shape)[0]
        if blocks[b] < 0:
            blocks[b] = rows
            rows += 1
    slots = np.full((rows, _BLOCK ** 3), -1, np.int32)
    for pos in range(len(index)):
        i, j, k = ijk_at(index[pos], shape)
        b, slot = _block_slot(i, j, k, shape)
        slots[blocks[b], slot] = pos
    return blocks, slots


@njit(cache=True, inline="always")
def node_at(i, j, k, shape, blocks, slots):
    """Band position of grid node (i, j, k), -1 if it is outside the box or not in the band.

    For compiled code: ``shape, blocks, slots`` is :attr:`BandGrid.table`.
    """
    if i < 0 or j < 0 or k < 0 or i >= shape[0] or j >= shape[1] or k >= shape[2]:
        return -1
    b, slot = _block_slot(i, j, k, shape)
    row = blocks[b]
    return -1 if row < 0 else slots[row, slot]


@njit(cache=True)
def _find(linear, shape, blocks, slots):
    """:func:`node_at` of linear indices (n,), -1 for those outside the box."""
    out = np.empty(len(linear), np.int64)
    for n in range(len(linear)):
        value = linear[n]
        if value < 0 or value >= shape[0] * shape[1] * shape[2]:
            out[n] = -1
            continue
        i, j, k = ijk_at(value, shape)
        out[n] = node_at(i, j, k, shape, blocks, slots)
    return out


@njit(cache=True)
def _corners(points, origin, h, shape, blocks, slots):
    """The 8 band nodes of the voxel around each point (-1 where absent) and their trilinear
    weights, in the order of ``_CORNERS``: (n, 8) int and (n, 8) float arrays."""
    n = len(points)
    nodes = np.empty((n, 8), np.int64)
    weights = np.empty((n, 8))
    for p in range(n):
        lx, ly, lz = (points[p, 0] - origin[0]) / h, (points[p, 1] - origin[1]) / h, (points[p, 2] - origin[2]) / h
        bx, by, bz = np.floor(lx), np.floor(ly), np.floor(lz)
        fx, fy, fz = lx - bx, ly - by, lz - bz
        ix, iy, iz = int(bx), int(by), int(bz)
        c = 0
        for di in range(2):
            wx = fx if di == 1 else 1.0 - fx
            for dj in range(2):
                wy = fy if dj == 1 else 1.0 - fy
                for dk in range(2):
                    wz = fz if dk == 1 else 1.0 - fz
                    nodes[p, c] = node_at(ix + di, iy + dj, iz + dk, shape, blocks, slots)
                    weights[p, c] = wx * wy * wz
                    c += 1
    return nodes, weights


@dataclass(frozen=True)
class BandGrid:
    """The nodes of a regular grid kept in a band, sorted by linear index.

    Attributes
    ----------
    origin : (3,) float array
        World position of grid node (0, 0, 0) (mm).
    h : float
        Grid spacing (mm).
    shape : (3,) int array
        Nodes along x, y, z of the bounding box.
    index : (b,) int64 array
        Sorted linear indices of the band's nodes.
    """

    origin: np.ndarray
    h: float
    shape: np.ndarray
    index: np.ndarray

    @property
    def size(self) -> int:
        return int(len(self.index))

    def linear(self, ijk: np.ndarray) -> np.ndarray:
        """Linear indices of integer grid coordinates (..., 3); -1 outside the box."""
        ijk = np.asarray(ijk, dtype=np.int64)
        inside = np.all((ijk >= 0) & (ijk < self.shape), axis=-1)
        out = (ijk[..., 0] * self.shape[1] + ijk[..., 1]) * self.shape[2] + ijk[..., 2]
        return np.where(inside, out, -1)

    def ijk(self, linear: np.ndarray) -> np.ndarray:
        """Integer grid coordinates (n, 3) of linear indices (n,)."""
        linear = np.asarray(linear, dtype=np.int64)
        k = linear % self.shape[2]
        rest = linear // self.shape[2]
        return np.stack([rest // self.shape[1], rest % self.shape[1], k], axis=-1)

    def positions(self, nodes: np.ndarray | None = None) -> np.ndarray:
        """World positions (n, 3) of band nodes (all of them by default)."""
        linear = self.index if nodes is None else self.index[nodes]
        return self.origin + self.h * self.ijk(linear)

    @cached_property
    def table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The lookup table, built on first use: ``(shape, blocks, slots)`` as :func:`node_at` takes them."""
        shape = np.ascontiguousarray(self.shape, dtype=np.int64)
        return (shape, *_block_table(np.ascontiguousarray(self.index, dtype=np.int64), shape))

    def find(self, linear: np.ndarray) -> np.ndarray:
        """Band positions of linear indices (any shape); -1 where a node is not in the band."""
        linear = np.asarray(linear, dtype=np.int64)
        flat = np.ascontiguousarray(linear).reshape(-1)
        return _find(flat, *self.table).reshape(linear.shape)

    def find_sorted(self, linear: np.ndarray) -> np.ndarray:
        """:meth:`find` by a binary search of the sorted indices (its reference; slower)."""
        linear = np.asarray(linear, dtype=np.int64)
        if self.size == 0:
            return np.full(linear.shape, -1, np.int64)
        at = np.searchsorted(self.index, linear)
        at = np.minimum(at, max(self.size - 1, 0))
        found = (linear >= 0) & (self.size > 0) & (self.index[at] == linear)
        return np.where(found, at, -1)

    def neighbour(self, nodes: np.ndarray, axis: int, step: int) -> np.ndarray:
        """Band position of each node's neighbour along ``axis`` by ``step`` (-1 where absent)."""
        ijk = self.ijk(self.index[nodes])
        ijk[:, axis] += step
        return self.find(self.linear(ijk))

    def corners(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The 8 band nodes of the voxel around each point and their trilinear weights.

        Returns
        -------
        nodes : (n, 8) int array
            -1 for a corner that is not in the band.
        weights : (n, 8) float array
        """
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        return _corners(points, np.ascontiguousarray(self.origin, dtype=np.float64), float(self.h), *self.table)

    def interpolate(self, values: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trilinear interpolation of node ``values`` (b,) or (b, k) at ``points`` (n, 3).

        Corners missing from the band are left out and the others' weights renormalised.

        Returns
        -------
        interpolated : (n,) or (n, k) float array
        complete : (n,) bool array
            Whether all 8 corners were in the band.
        """
        (out,), complete = self.interpolate_all((values,), points)
        return out, complete

    def interpolate_all(self, arrays, points: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """:meth:`interpolate` of several node arrays at the same ``points``, the corners found once."""
        nodes, w = self.corners(points)
        present = nodes >= 0
        w = np.where(present, w, 0.0)
        total = w.sum(axis=1)
        w = w / np.maximum(total, 1e-300)[:, None]
        at = np.maximum(nodes, 0)
        out = []
        for values in arrays:
            picked = np.asarray(values)[at]
            out.append(np.einsum("nc,nc->n", w, picked) if picked.ndim == 2 else np.einsum("nc,nck->nk", w, picked))
        return out, present.all(axis=1)

    @staticmethod
    def covering(points: np.ndarray, h: float, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Origin and shape of a grid of spacing ``h`` covering ``points`` with ``margin`` (mm) around.

        The origin is a whole number of spacings from the coordinates' zero, so the grid's
        nodes do not move with the margin (a deeper band only adds nodes).
        """
        low = np.floor((np.asarray(points).min(axis=0) - margin) / h) * h
        high = np.asarray(points).max(axis=0) + margin
        shape = np.ceil((high - low) / h).astype(np.int64) + 2
        return low, shape
