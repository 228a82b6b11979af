"""A sparse narrow band of a regular voxel grid: its nodes, lookups and interpolation.

The fields solved in the wall (:mod:`~thickwall.wall.field.distance`,
:mod:`~thickwall.wall.field.harmonic`) live on the nodes of a regular grid of spacing
``h`` that lie within a few voxels of the wall; only those nodes are stored. A node is
named by its linear index ``(i * ny + j) * nz + k`` in the grid's bounding box; the
band keeps those indices sorted, so a node's place in the band's arrays is one
``searchsorted`` away and no dense array of the box is ever made.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BandGrid", "NEIGHBOURS"]

#: The six axis neighbours of a node, as (axis, step).
NEIGHBOURS = tuple((axis, step) for axis in range(3) for step in (-1, 1))

# The 8 corners of a voxel, offsets (di, dj, dk), in the order of trilinear weights.
_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)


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

    def find(self, linear: np.ndarray) -> np.ndarray:
        """Band positions of linear indices (any shape); -1 where a node is not in the band."""
        linear = np.asarray(linear, dtype=np.int64)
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
        local = (np.asarray(points, dtype=np.float64) - self.origin) / self.h
        base = np.floor(local).astype(np.int64)
        frac = local - base
        nodes = self.find(self.linear(base[:, None, :] + _CORNERS[None]))
        w = np.where(_CORNERS[None] == 1, frac[:, None, :], 1 - frac[:, None, :]).prod(axis=2)
        return nodes, w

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
