"""Hexahedra between the outer and the inner surface, layers by linear interpolation."""

from __future__ import annotations

import numpy as np

from ..errors import GeometryError
from ..mesh import HexMesh, QuadSurface
from .layers import MAX_LAYERS, LayerSpec

__all__ = ["build_hexmesh", "MAX_LAYERS"]


def build_hexmesh(outer: QuadSurface, inner: QuadSurface, layers: int | LayerSpec) -> HexMesh:
    """Stack layers of hexahedra between two surfaces of the same grid.

    Node ``l * n + k`` is node ``k`` of the surface at the cumulative fraction ``c_l``
    from ``outer`` to ``inner`` on the straight column between them (the paper's linear
    interpolation, Figure 6b; ``c_l = l / L`` for equal layers, else
    ``LayerSpec.levels``). Each outward quad ``(a, b, c, d)`` gives, per layer, the cell
    ``(a', b', c', d', a, b, c, d)`` with ``'`` one level deeper: VTK order with a
    positive Jacobian (see :class:`~thickwall.mesh.HexMesh`). Cell ``l * s + q`` is
    quad ``q`` of layer ``l``.

    Parameters
    ----------
    outer, inner : QuadSurface
        Same ``quads``; ``outer`` outward-oriented.
    layers : int or LayerSpec
        1 to ``MAX_LAYERS`` equal layers, or the layers' fractions and names.

    Returns
    -------
    HexMesh
        With ``layer_names`` from the spec.
    """
    if not isinstance(layers, LayerSpec):
        if isinstance(layers, bool) or not isinstance(layers, (int, np.integer)) or not 1 <= layers <= MAX_LAYERS:
            raise GeometryError(f"layers must be an integer from 1 to {MAX_LAYERS}, got {layers!r}")
        layers = LayerSpec.uniform(int(layers))
    if outer.points.shape != inner.points.shape or not np.array_equal(outer.quads, inner.quads):
        raise GeometryError("outer and inner surfaces must share their grid")
    n = len(outer.points)
    count = layers.count
    fractions = layers.levels
    points = (1 - fractions)[:, None, None] * outer.points[None] + fractions[:, None, None] * inner.points[None]
    quads = outer.quads
    cells = [np.concatenate([quads + (l + 1) * n, quads + l * n], axis=1) for l in range(count)]
    layer = np.repeat(np.arange(count), len(quads))
    return HexMesh(points.reshape(-1, 3), np.concatenate(cells), layer, np.arange(n), count * n + np.arange(n),
                   quads, layer_names=layers.names)
