"""VTK XML unstructured grids (``.vtu``) through meshio, for ParaView.

:func:`write_vtu` writes the wall as VTK_HEXAHEDRON cells (VTK_QUADRATIC_HEXAHEDRON,
meshio's ``hexahedron20``, for 20-node cells: the node order of
:class:`~thickwall.mesh.HexMesh` is VTK's) with cell data ``layer`` (0 = outermost) plus every
array of ``mesh.cell_data`` (so the material axes ``e1``, ``e2``, ``e3`` and ``fibre``, which
ParaView shows as glyphs), point data ``surface`` (1 on the outer skin, 2 on the inner skin,
0 elsewhere), ``end`` (0 off the cut ends, k on the rim of end k; see :mod:`.sets`) and every
array of ``mesh.point_data``, and field data naming the layers: one entry per layer, its name
(``layer_names``, or ``layer_1`` ..) holding its ``layer`` number.
:func:`write_surface_vtu` writes a :class:`~thickwall.mesh.QuadSurface` as
VTK_QUAD cells with its ``normals`` (and ``uv``) as point data.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..mesh import HexMesh, QuadSurface
from . import atomic_path
from .sets import layer_names, mesh_ends

__all__ = ["write_vtu", "write_surface_vtu", "to_meshio", "write_grid"]

log = logging.getLogger(__name__)


def _vtk_array(values: np.ndarray) -> np.ndarray:
    """An array VTK XML stores well: bool -> uint8, other ints -> int32 when they fit."""
    values = np.asarray(values)
    if values.dtype.kind == "b":
        return values.astype(np.uint8)
    if values.dtype.kind in "iu" and values.size and np.abs(values).max() < 2**31:
        return values.astype(np.int32)
    if values.dtype.kind not in "iuf":
        raise InputError(f"cannot write an array of dtype {values.dtype} to VTK")
    return values


def to_meshio(mesh: HexMesh):
    """The wall as a :class:`meshio.Mesh`: hexahedra (20-node ones as ``hexahedron20``), cell data
    ``layer`` and ``mesh.cell_data``, point data ``mesh.point_data``, ``surface`` (1 outer skin,
    2 inner skin, 0 elsewhere) and ``end`` (cut-end rims)."""
    import meshio

    surface = np.zeros(len(mesh.points), dtype=np.int32)
    surface[mesh.inner_nodes] = 2
    surface[mesh.outer_nodes] = 1
    cell_data = {"layer": [_vtk_array(mesh.layer)]}
    for key, values in mesh.cell_data.items():
        cell_data[key] = [_vtk_array(values)]
    point_data = {key: _vtk_array(values) for key, values in mesh.point_data.items()}
    point_data.update(surface=surface, end=_vtk_array(mesh_ends(mesh)))
    kind = "hexahedron20" if mesh.order == 2 else "hexahedron"
    return meshio.Mesh(np.asarray(mesh.points), [(kind, np.asarray(mesh.hexahedra))],
                       point_data=point_data, cell_data=cell_data)


def _add_field_data(path: Path, names: list[str]) -> None:
    """Name the layers in the grid's FieldData (meshio writes none): one Int32 array per layer."""
    arrays = "".join(f'<DataArray type="Int32" Name="{name}" NumberOfTuples="1" format="ascii">{layer}</DataArray>\n'
                     for layer, name in enumerate(names))
    text = path.read_text(encoding="ascii")
    tag = text.index("<UnstructuredGrid>") + len("<UnstructuredGrid>")
    path.write_text(text[:tag] + "\n<FieldData>\n" + arrays + "</FieldData>" + text[tag:], encoding="ascii")


def write_vtu(path, mesh: HexMesh) -> Path:
    """Write the wall mesh as a ``.vtu`` of hexahedra.

    Parameters
    ----------
    path : str or Path
    mesh : HexMesh

    Returns
    -------
    Path
    """
    path = write_grid(path, to_meshio(mesh), layer_names(mesh))
    log.info("wrote %d nodes, %d hexahedra to %s", len(mesh.points), len(mesh.hexahedra), path)
    return path


def write_grid(path, grid, names: list[str]) -> Path:
    """Write a :class:`meshio.Mesh` of hexahedra (as :func:`to_meshio` makes them) to ``path``, atomically,
    with field data naming its layers (``names``, outermost first)."""
    import meshio

    path = Path(path)
    with atomic_path(path) as tmp:
        meshio.write(tmp, grid, file_format="vtu")
        _add_field_data(tmp, names)
    return path


def write_surface_vtu(path, surface: QuadSurface, point_data: dict | None = None) -> Path:
    """Write a quad surface as a ``.vtu`` of VTK_QUAD cells.

    Parameters
    ----------
    path : str or Path
    surface : QuadSurface
    point_data : dict of str to (n,) or (n, k) arrays, optional
        Extra per-node fields; ``normals`` and ``uv`` (if any) are always written.

    Returns
    -------
    Path
    """
    import meshio

    path = Path(path)
    data = {"normals": np.asarray(surface.normals)}
    if surface.uv is not None:
        data["uv"] = np.asarray(surface.uv)
    for key, values in (point_data or {}).items():
        values = np.asarray(values)
        if len(values) != len(surface.points):
            raise InputError(f"{path}: point_data[{key!r}] has {len(values)} entries, "
                             f"expected one per node ({len(surface.points)})")
        data[key] = _vtk_array(values)
    out = meshio.Mesh(np.asarray(surface.points), [("quad", np.asarray(surface.quads))], point_data=data)
    with atomic_path(path) as tmp:
        meshio.write(tmp, out, file_format="vtu")
    log.info("wrote %d nodes, %d quads to %s", len(surface.points), len(surface.quads), path)
    return path
