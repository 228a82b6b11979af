"""A scene's files: each organ's as ``thickwall build`` writes them, ``scene.vtu``, the obstacles.

``scene.vtu`` holds every organ's hexahedra in one grid, with cell data ``organ`` (the
index of the organ in ``scene.json``'s ``organs`` list, from 0) and ``layer``, point data
``organ``; ``obstacles/<name>.vtu`` each obstacle's triangles, as the separation used them.
An organ of several pieces gets one ``<organ>/wall.vtu`` holding all of them
(:func:`write_pieces_vtu`: cell and point data ``piece``, 1 for the largest), each piece's
own files in ``<organ>/piece_<k>/``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["scene_meshio", "write_scene_vtu", "write_obstacles", "pieces_meshio", "write_pieces_vtu"]

log = logging.getLogger(__name__)


def scene_meshio(scene):
    """Every organ's wall in one :class:`meshio.Mesh` (cell data ``organ``, ``layer``; point data ``organ``)."""
    import meshio
    points, cells, organ, layer, point_organ = [], [], [], [], []
    offset = 0
    orders = {b.mesh.order for b in scene.organs.values()}
    if len(orders) > 1:
        raise InputError("a scene's walls must all have the same element order")
    kind = "hexahedron20" if orders == {2} else "hexahedron"
    for k, build in enumerate(scene.organs.values()):
        mesh = build.mesh
        points.append(np.asarray(mesh.points))
        cells.append(np.asarray(mesh.hexahedra) + offset)
        organ.append(np.full(len(mesh.hexahedra), k, np.int32))
        layer.append(np.asarray(mesh.layer, np.int32))
        point_organ.append(np.full(len(mesh.points), k, np.int32))
        offset += len(mesh.points)
    return meshio.Mesh(np.concatenate(points), [(kind, np.concatenate(cells))],
                       cell_data={"organ": [np.concatenate(organ)], "layer": [np.concatenate(layer)]},
                       point_data={"organ": np.concatenate(point_organ)})


def write_scene_vtu(path, scene) -> Path:
    import meshio
    path = Path(path)
    mesh = scene_meshio(scene)
    meshio.write(path, mesh, binary=True)
    log.info("wrote %d organs, %d hexahedra to %s", len(scene.organs), len(mesh.cells[0].data), path)
    return path


def write_obstacles(folder, scene) -> list[str]:
    """``<folder>/<name>.vtu`` per obstacle; returns the file names relative to ``folder``'s parent."""
    import meshio
    folder = Path(folder)
    names = []
    if not scene.obstacles:
        return names
    folder.mkdir(parents=True, exist_ok=True)
    for name, surface in scene.obstacles.items():
        meshio.write(folder / f"{name}.vtu", meshio.Mesh(surface.points, [("triangle", surface.triangles)]),
                     binary=True)
        names.append(f"{folder.name}/{name}.vtu")
    return names


def pieces_meshio(meshes):
    """The pieces of one organ (a list of :class:`~thickwall.mesh.HexMesh`, largest first) in one
    :class:`meshio.Mesh`: each piece's grid as :func:`thickwall.export.vtu.to_meshio` writes it
    (the arrays every piece has), plus cell and point data ``piece`` (1, 2, ...)."""
    import meshio
    from ..export.vtu import to_meshio
    grids = [to_meshio(mesh) for mesh in meshes]
    kinds = {grid.cells[0].type for grid in grids}
    if len(kinds) > 1:
        raise InputError("an organ's pieces must all have the same element order")
    cell_keys = set.intersection(*(set(grid.cell_data) for grid in grids))
    point_keys = set.intersection(*(set(grid.point_data) for grid in grids))
    offsets = np.cumsum([0] + [len(grid.points) for grid in grids])
    cells = np.concatenate([grid.cells[0].data + offset for grid, offset in zip(grids, offsets)])
    cell_data = {key: [np.concatenate([grid.cell_data[key][0] for grid in grids])] for key in sorted(cell_keys)}
    point_data = {key: np.concatenate([grid.point_data[key] for grid in grids]) for key in sorted(point_keys)}
    cell_data["piece"] = [np.concatenate([np.full(len(grid.cells[0].data), k, np.int32)
                                          for k, grid in enumerate(grids, start=1)])]
    point_data["piece"] = np.concatenate([np.full(len(grid.points), k, np.int32) for k, grid in enumerate(grids, start=1)])
    return meshio.Mesh(np.concatenate([grid.points for grid in grids]), [(kinds.pop(), cells)],
                       point_data=point_data, cell_data=cell_data)


def write_pieces_vtu(path, meshes) -> Path:
    """``path`` (``<organ>/wall.vtu``): every piece of one organ, see :func:`pieces_meshio`."""
    from ..export.sets import layer_names
    from ..export.vtu import write_grid
    grid = pieces_meshio(meshes)
    path = write_grid(path, grid, layer_names(meshes[0]))
    log.info("wrote %d pieces, %d hexahedra to %s", len(meshes), len(grid.cells[0].data), path)
    return path
