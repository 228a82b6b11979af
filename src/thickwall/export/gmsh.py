"""Gmsh MSH 4.1 ASCII (``.msh``), written by hand.

Layout:

* ``$PhysicalNames``: 3D groups ``layer_1`` .. ``layer_L`` (tags 1..L, layer_1
  outermost) and 2D groups ``outer`` (tag L+1) and ``inner`` (tag L+2);
* ``$Entities``: surface 1 (outer), surface 2 (inner), volume l+1 per layer l;
* ``$Nodes``: outer-skin nodes classified on surface 1, inner-skin nodes on
  surface 2, the others on the volume of the outermost layer using them; node
  tag = index + 1;
* ``$Elements``: hexahedra (type 5; Gmsh's 8-node hexahedron order is VTK's),
  one block per layer, tags 1..m; then the boundary quads (type 3), outer
  facing out of the wall and inner facing into the lumen (also out of the wall).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..mesh import HexMesh
from . import atomic_path

__all__ = ["write_msh"]

log = logging.getLogger(__name__)


def _box(points: np.ndarray) -> str:
    if len(points) == 0:
        return "0 0 0 0 0 0"
    return " ".join(f"{v:.16g}" for v in np.concatenate([points.min(axis=0), points.max(axis=0)]))


def write_msh(path, mesh: HexMesh) -> Path:
    """Write the wall as a Gmsh 4.1 ASCII mesh with physical groups.

    Parameters
    ----------
    path : str or Path
    mesh : HexMesh

    Returns
    -------
    Path
    """
    path = Path(path)
    n_layers = mesh.n_layers
    n_points, n_hex = len(mesh.points), len(mesh.hexahedra)
    outer, inner = mesh.outer_faces(), mesh.inner_faces()

    # Classify nodes: (dim, tag) of the entity each node lies on.
    entity = np.full((n_points, 2), (3, 1), dtype=np.int64)
    first_layer = np.full(n_points, n_layers, dtype=np.int64)
    np.minimum.at(first_layer, mesh.hexahedra.ravel(), np.repeat(mesh.layer, 8))
    entity[:, 1] = np.where(first_layer < n_layers, first_layer + 1, 1)
    entity[mesh.inner_nodes] = (2, 2)
    entity[mesh.outer_nodes] = (2, 1)

    volumes = []
    for layer in range(n_layers):
        cells = mesh.hexahedra[mesh.layer == layer]
        bounding = ([1] if layer == 0 else []) + ([2] if layer == n_layers - 1 else [])
        volumes.append((layer + 1, cells, bounding))
    blocks = [(d, t) for d, t in ((2, 1), (2, 2)) + tuple((3, v[0]) for v in volumes)]

    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as f:
        f.write("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n")
        f.write(f"$PhysicalNames\n{n_layers + 2}\n")
        f.writelines(f'3 {layer + 1} "layer_{layer + 1}"\n' for layer in range(n_layers))
        f.write(f'2 {n_layers + 1} "outer"\n2 {n_layers + 2} "inner"\n$EndPhysicalNames\n')

        f.write(f"$Entities\n0 0 2 {n_layers}\n")
        for tag, faces, phys in ((1, outer, n_layers + 1), (2, inner, n_layers + 2)):
            f.write(f"{tag} {_box(mesh.points[np.unique(faces)])} 1 {phys} 0\n")
        for tag, cells, bounding in volumes:
            box = _box(mesh.points[np.unique(cells)])
            f.write(f"{tag} {box} 1 {tag} {len(bounding)}" + "".join(f" {b}" for b in bounding) + "\n")
        f.write("$EndEntities\n")

        f.write(f"$Nodes\n{len(blocks)} {n_points} {1 if n_points else 0} {n_points}\n")
        for dim, tag in blocks:
            nodes = np.flatnonzero((entity[:, 0] == dim) & (entity[:, 1] == tag))
            f.write(f"{dim} {tag} 0 {len(nodes)}\n")
            np.savetxt(f, nodes + 1, fmt="%d")
            np.savetxt(f, mesh.points[nodes], fmt="%.16g")
        f.write("$EndNodes\n")

        n_elements = n_hex + len(outer) + len(inner)
        f.write(f"$Elements\n{2 + n_layers} {n_elements} {1 if n_elements else 0} {n_elements}\n")
        order = np.argsort(mesh.layer, kind="stable")
        hex_tags = np.empty(n_hex, dtype=np.int64)
        hex_tags[order] = np.arange(1, n_hex + 1)
        for layer in range(n_layers):
            sel = np.flatnonzero(mesh.layer == layer)
            f.write(f"3 {layer + 1} 5 {len(sel)}\n")
            np.savetxt(f, np.column_stack([hex_tags[sel], mesh.hexahedra[sel] + 1]), fmt="%d")
        tag = n_hex + 1
        for entity_tag, faces in ((1, outer), (2, inner)):
            f.write(f"2 {entity_tag} 3 {len(faces)}\n")
            np.savetxt(f, np.column_stack([np.arange(tag, tag + len(faces)), faces + 1]), fmt="%d")
            tag += len(faces)
        f.write("$EndElements\n")
    log.info("wrote %d nodes, %d hexahedra, %d boundary quads to %s", n_points, n_hex,
             len(outer) + len(inner), path)
    return path
