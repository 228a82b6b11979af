"""Plain data of the pipeline: point clouds, triangle and quad surfaces, hex meshes.

All arrays are row-major numpy arrays, checked (and made read-only) at construction,
so a dataclass can be shared between pipeline steps without copies or surprises.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["Cloud", "TriangleSurface", "LabelSurface", "QuadSurface", "HexMesh", "HEX_VTK_ORDER"]


def _as_array(value, dtype, shape_tail: tuple, name: str) -> np.ndarray:
    """Return ``value`` as a read-only C-contiguous array of ``dtype`` and shape ``(n,) + shape_tail``."""
    array = np.array(value, dtype=dtype, order="C", copy=True)
    if array.ndim != 1 + len(shape_tail) or array.shape[1:] != shape_tail:
        expected = "(n" + "".join(f", {s}" for s in shape_tail) + ")"
        raise InputError(f"{name} must have shape {expected}, got {array.shape}")
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise InputError(f"{name} contains NaN or infinite values")
    array.setflags(write=False)
    return array


def _check_indices(cells: np.ndarray, n_points: int, name: str) -> None:
    if cells.size and (cells.min() < 0 or cells.max() >= n_points):
        raise InputError(f"{name} refer to points outside 0..{n_points - 1}")


@dataclass(frozen=True)
class Cloud:
    """A point cloud, as a segmentation gives it.

    Attributes
    ----------
    points : (n, 3) float array
        Coordinates in millimetres.
    normals : (n, 3) float array or None
        Optional unit normals, outward.
    """

    points: np.ndarray
    normals: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "points", _as_array(self.points, np.float64, (3,), "points"))
        if self.normals is not None:
            normals = _as_array(self.normals, np.float64, (3,), "normals")
            if len(normals) != len(self.points):
                raise InputError("normals and points differ in length")
            object.__setattr__(self, "normals", normals)


@dataclass(frozen=True)
class TriangleSurface:
    """A triangle mesh (the true surface of a phantom, or a surface read from a file).

    Attributes
    ----------
    points : (n, 3) float array
    triangles : (m, 3) int array
        Counter-clockwise seen from outside, for closed surfaces.
    """

    points: np.ndarray
    triangles: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "points", _as_array(self.points, np.float64, (3,), "points"))
        object.__setattr__(self, "triangles", _as_array(self.triangles, np.int64, (3,), "triangles"))
        _check_indices(self.triangles, len(self.points), "triangles")


@dataclass(frozen=True)
class LabelSurface(TriangleSurface):
    """A closed surface thickwall made from a label volume (marching cubes, then smoothing).

    Its points are the organ's, but its triangles need not be a clean manifold: where
    the mask is about a voxel thin, marching cubes may share an edge between four
    triangles and the smoothing may push two sheets through each other. So
    :func:`thickwall.pipeline.prepare`, which refuses such surfaces from files, takes
    this one as it is.
    """


@dataclass(frozen=True)
class QuadSurface:
    """An all-quad surface: the outer or the inner skin of the wall.

    Outer and inner surfaces of one wall share ``quads``, node for node.

    Attributes
    ----------
    points : (n, 3) float array
    quads : (m, 4) int array
        Corners counter-clockwise seen from outside (outward normal by the
        right-hand rule).
    normals : (n, 3) float array
        Outward unit normal at each node.
    uv : (n, 2) float array or None
        Parameters of each node on the B-spline it was sampled from, if any.
    """

    points: np.ndarray
    quads: np.ndarray
    normals: np.ndarray
    uv: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "points", _as_array(self.points, np.float64, (3,), "points"))
        object.__setattr__(self, "quads", _as_array(self.quads, np.int64, (4,), "quads"))
        object.__setattr__(self, "normals", _as_array(self.normals, np.float64, (3,), "normals"))
        _check_indices(self.quads, len(self.points), "quads")
        if len(self.normals) != len(self.points):
            raise InputError("normals and points differ in length")
        if self.uv is not None:
            uv = _as_array(self.uv, np.float64, (2,), "uv")
            if len(uv) != len(self.points):
                raise InputError("uv and points differ in length")
            object.__setattr__(self, "uv", uv)

    def triangles(self) -> np.ndarray:
        """Split each quad along its 0-2 diagonal: (2m, 3) int array, same orientation."""
        q = self.quads
        return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])

    def edges(self) -> np.ndarray:
        """Unique undirected edges: (e, 2) int array, sorted per row."""
        from .topology import unique_edges

        q = self.quads
        e = np.concatenate([q[:, [0, 1]], q[:, [1, 2]], q[:, [2, 3]], q[:, [3, 0]]])
        return unique_edges(np.sort(e, axis=1))

    def with_points(self, points: np.ndarray, normals: np.ndarray) -> "QuadSurface":
        """A surface with the same connectivity and parameters, moved to ``points``."""
        return QuadSurface(points, self.quads, normals, self.uv)


HEX_VTK_ORDER = r"""
        7 -------- 6        layer l   (outer side): nodes 4 5 6 7
       /|         /|        layer l+1 (inner side): nodes 0 1 2 3
      4 -------- 5 |
      | |        | |        0-1-2-3 is counter-clockwise seen from 4-5-6-7
      | 3 -------|-2        (right-hand normal of 0,1,2,3 points to 4,5,6,7),
      |/         |/         so every valid cell has a positive Jacobian.
      0 -------- 1
"""


@dataclass(frozen=True)
class HexMesh:
    r"""A hexahedral wall mesh in VTK node order (``HEX_VTK_ORDER``)::

            7 -------- 6        layer l   (outer side): nodes 4 5 6 7
           /|         /|        layer l+1 (inner side): nodes 0 1 2 3
          4 -------- 5 |
          | |        | |        0-1-2-3 is counter-clockwise seen from 4-5-6-7
          | 3 -------|-2        (right-hand normal of 0,1,2,3 points to 4,5,6,7),
          |/         |/         so every valid cell has a positive Jacobian.
          0 -------- 1

    Attributes
    ----------
    points : (n, 3) float array
    hexahedra : (m, 8) or (m, 20) int array
        VTK_HEXAHEDRON order (drawn above); 20-node cells (``order == 2``) list the 8
        corners so, then the 12 mid-edge nodes in VTK_QUADRATIC_HEXAHEDRON order: edges
        0-1, 1-2, 2-3, 3-0, 4-5, 5-6, 6-7, 7-4, 0-4, 1-5, 2-6, 3-7. Writers convert to
        their format's order.
    layer : (m,) int array
        0 for the outermost layer of cells, L-1 for the innermost.
    outer_nodes : (k,) int array
        Indices of the nodes on the outer surface.
    inner_nodes : (k,) int array
        Indices of the nodes on the inner (lumen) surface, matching ``outer_nodes``.
    surface_quads : (s, 4) int array
        The quads of one skin in the outer-surface indexing; the outer boundary
        faces are ``outer_nodes[surface_quads]`` and the inner ones
        ``inner_nodes[surface_quads]`` (the latter facing the outside).
    cell_data : dict of str to (m,) or (m, k) arrays
        Extra per-cell fields (quality, capped, material axes ``e1``/``e2``/``e3``
        and ``fibre`` as (m, 3) unit vectors, ...).
    point_data : dict of str to (n,) or (n, k) arrays
        Extra per-node fields (``end``: 0 for no cut end, k for a node on the rim of
        cut end k; target thickness, ...).
    layer_names : tuple of str
        A name per layer (``layer`` 0 first), or empty for unnamed layers.
    """

    points: np.ndarray
    hexahedra: np.ndarray
    layer: np.ndarray
    outer_nodes: np.ndarray
    inner_nodes: np.ndarray
    surface_quads: np.ndarray
    cell_data: dict = field(default_factory=dict)
    point_data: dict = field(default_factory=dict)
    layer_names: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "points", _as_array(self.points, np.float64, (3,), "points"))
        width = np.shape(self.hexahedra)[1] if np.ndim(self.hexahedra) == 2 else 8
        object.__setattr__(self, "hexahedra", _as_array(self.hexahedra, np.int64, (20 if width == 20 else 8,),
                                                        "hexahedra"))
        object.__setattr__(self, "layer", _as_array(self.layer, np.int64, (), "layer"))
        object.__setattr__(self, "outer_nodes", _as_array(self.outer_nodes, np.int64, (), "outer_nodes"))
        object.__setattr__(self, "inner_nodes", _as_array(self.inner_nodes, np.int64, (), "inner_nodes"))
        object.__setattr__(self, "surface_quads", _as_array(self.surface_quads, np.int64, (4,), "surface_quads"))
        n = len(self.points)
        _check_indices(self.hexahedra, n, "hexahedra")
        _check_indices(self.outer_nodes, n, "outer_nodes")
        _check_indices(self.inner_nodes, n, "inner_nodes")
        _check_indices(self.surface_quads, len(self.outer_nodes), "surface_quads")
        if len(self.layer) != len(self.hexahedra):
            raise InputError("layer must have one entry per hexahedron")
        if len(self.inner_nodes) != len(self.outer_nodes):
            raise InputError("inner_nodes and outer_nodes differ in length")
        for key, values in self.cell_data.items():
            if len(values) != len(self.hexahedra):
                raise InputError(f"cell_data[{key!r}] must have one entry per hexahedron")
        for key, values in self.point_data.items():
            if len(values) != n:
                raise InputError(f"point_data[{key!r}] must have one entry per node")
        names = tuple(str(name) for name in self.layer_names)
        if names and len(names) != self.n_layers:
            raise InputError(f"layer_names has {len(names)} names for {self.n_layers} layers")
        object.__setattr__(self, "layer_names", names)

    @property
    def order(self) -> int:
        """1 for 8-node hexahedra, 2 for 20-node ones."""
        return 2 if self.hexahedra.shape[1] == 20 else 1

    def replace(self, **changes) -> "HexMesh":
        """A copy with some fields changed (``dataclasses.replace``, validated again)."""
        import dataclasses
        return dataclasses.replace(self, **changes)

    @property
    def n_layers(self) -> int:
        return int(self.layer.max()) + 1 if len(self.layer) else 0

    def outer_faces(self) -> np.ndarray:
        """(s, 4) node indices of the outer boundary faces, facing outwards."""
        return self.outer_nodes[self.surface_quads]

    def inner_faces(self) -> np.ndarray:
        """(s, 4) node indices of the lumen boundary faces, facing into the lumen."""
        return self.inner_nodes[self.surface_quads][:, ::-1]
