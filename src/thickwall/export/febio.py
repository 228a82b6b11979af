"""FEBio input (``.feb``, febio_spec 4.0), the ``<Mesh>`` section, through xml.etree.

Written::

    <febio_spec version="4.0">
      <Module type="solid"/>
      <Mesh>
        <Nodes name="all"> <node id="1">x,y,z</node> ... </Nodes>
        <Elements type="hex8" name="layer_1"> <elem id="1">n1,...,n8</elem> ... </Elements>
        ... one Elements block per layer (layer_1 outermost) ...
        <Surface name="inner"> <quad4 id="1">...</quad4> ... </Surface>
        <Surface name="outer"> ... </Surface>
        <NodeSet name="inner">1,2,...</NodeSet>
        <NodeSet name="outer">...</NodeSet>
      </Mesh>
    </febio_spec>

FEBio's hex8 node order is VTK's; ids are 1-based. Both surfaces are oriented
out of the wall (the inner one into the lumen), as FEBio's pressure loads
expect. Materials, ``<MeshDomains>`` (one ``<SolidDomain name="layer_l">`` per
block), boundary conditions and steps are left to the user (FEBio Studio can
import this file), or can be appended with ``extra`` XML elements.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..mesh import HexMesh
from . import atomic_path

__all__ = ["write_feb"]

log = logging.getLogger(__name__)


def _csv(values) -> str:
    return ",".join(str(v) for v in values)


def write_feb(path, mesh: HexMesh, extra: list | None = None) -> Path:
    """Write the wall as an FEBio 4.0 file with its mesh, surfaces and node sets.

    Parameters
    ----------
    path : str or Path
    mesh : HexMesh
    extra : list of xml.etree.ElementTree.Element, optional
        Sections appended after ``<Mesh>`` (e.g. ``<Material>``, ``<MeshDomains>``).

    Returns
    -------
    Path
    """
    path = Path(path)
    root = ET.Element("febio_spec", version="4.0")
    ET.SubElement(root, "Module", type="solid")
    xml_mesh = ET.SubElement(root, "Mesh")
    nodes = ET.SubElement(xml_mesh, "Nodes", name="all")
    for i, p in enumerate(mesh.points, start=1):
        ET.SubElement(nodes, "node", id=str(i)).text = ",".join(f"{v:.12g}" for v in p)
    for layer in range(mesh.n_layers):
        block = ET.SubElement(xml_mesh, "Elements", type="hex8", name=f"layer_{layer + 1}")
        for e in np.flatnonzero(mesh.layer == layer):
            ET.SubElement(block, "elem", id=str(e + 1)).text = _csv(mesh.hexahedra[e] + 1)
    for name, faces in (("inner", mesh.inner_faces()), ("outer", mesh.outer_faces())):
        surface = ET.SubElement(xml_mesh, "Surface", name=name)
        for i, face in enumerate(faces, start=1):
            ET.SubElement(surface, "quad4", id=str(i)).text = _csv(face + 1)
    for name, ids in (("inner", mesh.inner_nodes), ("outer", mesh.outer_nodes)):
        ET.SubElement(xml_mesh, "NodeSet", name=name).text = _csv(np.unique(ids) + 1)
    for element in extra or []:
        root.append(element)
    ET.indent(root, space="  ")
    with atomic_path(path) as tmp:
        ET.ElementTree(root).write(tmp, encoding="ISO-8859-1", xml_declaration=True)
    log.info("wrote %d nodes, %d hex8 elements to %s", len(mesh.points), len(mesh.hexahedra), path)
    return path
