"""Hexahedra between the outer and the inner surface, layers by linear interpolation."""

from __future__ import annotations

import numpy as np

from ..errors import GeometryError
from ..mesh import HexMesh, QuadSurface

__all__ = ["build_hexmesh", "MAX_LAYERS"]

MAX_LAYERS = 64


def build_hexmesh(outer: QuadSurface, inner: QuadSurface, layers: int) -> HexMesh:
    """Stack ``layers`` layers of hexahedra between two surfaces of the same grid.

    Node ``l * n + k`` is node ``k`` of the surface at fraction ``l / layers`` from
    ``outer`` to ``inner`` (the paper's linear interpolation, Figure 6b). Each
    outward quad ``(a, b, c, d)`` gives, per layer, the cell
    ``(a', b', c', d', a, b, c, d)`` with ``'`` one level deeper: VTK order with a
    positive Jacobian (see :class:`~thickwall.mesh.HexMesh`).

    Parameters
    ----------
    outer, inner : QuadSurface
        Same ``quads``; ``outer`` outward-oriented.
    layers : int
        1 to ``MAX_LAYERS``.

    Returns
    -------
    HexMesh
    """
    if isinstance(layers, bool) or not isinstance(layers, (int, np.integer)) or not 1 <= layers <= MAX_LAYERS:
        raise GeometryError(f"layers must be an integer from 1 to {MAX_LAYERS}, got {layers!r}")
    if outer.points.shape != inner.points.shape or not np.array_equal(outer.quads, inner.quads):
        raise GeometryError("outer and inner surfaces must share their grid")
    n = len(outer.points)
    fractions = np.arange(layers + 1) / layers
    points = (1 - fractions)[:, None, None] * outer.points[None] + fractions[:, None, None] * inner.points[None]
    quads = outer.quads
    cells = [np.concatenate([quads + (l + 1) * n, quads + l * n], axis=1) for l in range(layers)]
    layer = np.repeat(np.arange(layers), len(quads))
    return HexMesh(points.reshape(-1, 3), np.concatenate(cells), layer, np.arange(n), layers * n + np.arange(n),
                   quads)
