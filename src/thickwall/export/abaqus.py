"""Abaqus / CalculiX input deck (``.inp``), flat (no parts, assembly or instances).

Contents: ``*HEADING``, ``*NODE`` (NSET=NALL), ``*ELEMENT, TYPE=C3D8,
ELSET=WALL``, ``*ELSET`` LAYER1..LAYERL (LAYER1 outermost), ``*NSET`` OUTER and
INNER, and element-based ``*SURFACE`` S_OUTER and S_INNER, then the optional
``extra`` text (materials, sections, steps), so ``ccx -i job`` can run it.

Node order: Abaqus C3D8 numbers its nodes like VTK_HEXAHEDRON (face 1-2-3-4,
then 5-6-7-8 above it, with the right-hand normal of 1-2-3-4 pointing to
5-8), so the VTK connectivity of :class:`~thickwall.mesh.HexMesh` is written
unchanged and valid cells have positive Jacobians. C3D8 faces (1-based):
S1 = 1-2-3-4, S2 = 5-8-7-6, S3 = 1-5-6-2, S4 = 2-6-7-3, S5 = 3-7-8-4,
S6 = 4-8-5-1. The surfaces are found by matching each boundary face of the
mesh against the faces of its cells: for a HexMesh built as documented the
lumen faces are S1 of the innermost layer and the outer faces S2 of the
outermost layer.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..mesh import HexMesh
from . import atomic_path

__all__ = ["write_inp", "C3D8_FACES", "boundary_element_faces"]

log = logging.getLogger(__name__)

#: 0-based VTK node indices of the C3D8 faces S1..S6.
C3D8_FACES = np.array([[0, 1, 2, 3], [4, 7, 6, 5], [0, 4, 5, 1],
                       [1, 5, 6, 2], [2, 6, 7, 3], [3, 7, 4, 0]])

_PER_LINE = 16


def boundary_element_faces(mesh: HexMesh, faces: np.ndarray, name: str = "surface") -> tuple[np.ndarray, np.ndarray]:
    """Find the cell and the C3D8 face number (1..6) of each boundary face.

    Parameters
    ----------
    mesh : HexMesh
    faces : (s, 4) int array
        Node indices of boundary quads (any order, any orientation).

    Returns
    -------
    elements : (s,) int array, 0-based cell indices
    labels : (s,) int array, face numbers 1..6
    """
    all_faces = np.sort(mesh.hexahedra[:, C3D8_FACES].reshape(-1, 4), axis=1)
    wanted = np.sort(np.asarray(faces), axis=1)
    keys, inverse = np.unique(np.concatenate([all_faces, wanted]), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    owner = np.full(len(keys), -1, dtype=np.int64)
    owner[inverse[:len(all_faces)][::-1]] = np.arange(len(all_faces))[::-1]
    found = owner[inverse[len(all_faces):]]
    if np.any(found < 0):
        raise InputError(f"{name}: {int((found < 0).sum())} of its faces are not faces of any hexahedron")
    return found // 6, found % 6 + 1


def _rows(values, width: int = _PER_LINE) -> str:
    values = [str(v) for v in values]
    return "".join(", ".join(values[i:i + width]) + "\n" for i in range(0, len(values), width))


def write_inp(path, mesh: HexMesh, extra: str = "", heading: str | None = None) -> Path:
    """Write the wall as a flat Abaqus/CalculiX input deck.

    Parameters
    ----------
    path : str or Path
    mesh : HexMesh
    extra : str
        Text appended verbatim after the mesh and sets: ``*MATERIAL``,
        ``*SOLID SECTION, ELSET=WALL, MATERIAL=...``, ``*BOUNDARY``, ``*STEP`` ...
    heading : str, optional
        The ``*HEADING`` line (default: a summary of the mesh).

    Returns
    -------
    Path
    """
    path = Path(path)
    n_layers = mesh.n_layers
    inner_el, inner_face = boundary_element_faces(mesh, mesh.inner_faces(), f"{path}: inner surface")
    outer_el, outer_face = boundary_element_faces(mesh, mesh.outer_faces(), f"{path}: outer surface")
    if heading is None:
        heading = (f"thickwall wall mesh: {len(mesh.points)} nodes, {len(mesh.hexahedra)} C3D8 elements, "
                   f"{n_layers} layers")
    ids = np.arange(1, len(mesh.points) + 1)
    eids = np.arange(1, len(mesh.hexahedra) + 1)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as f:
        f.write("*HEADING\n" + heading.replace("\n", " ") + "\n")
        f.write("** Written by thickwall. Units: mm. LAYER1 is the outermost layer.\n")
        f.write("*NODE, NSET=NALL\n")
        np.savetxt(f, np.column_stack([ids, mesh.points]), fmt=["%d", "%.12g", "%.12g", "%.12g"], delimiter=", ")
        f.write("*ELEMENT, TYPE=C3D8, ELSET=WALL\n")
        np.savetxt(f, np.column_stack([eids, mesh.hexahedra + 1]), fmt="%d", delimiter=", ")
        for layer in range(n_layers):
            f.write(f"*ELSET, ELSET=LAYER{layer + 1}\n" + _rows(eids[mesh.layer == layer]))
        f.write("*NSET, NSET=OUTER\n" + _rows(np.unique(mesh.outer_nodes) + 1))
        f.write("*NSET, NSET=INNER\n" + _rows(np.unique(mesh.inner_nodes) + 1))
        for name, elements, labels in (("S_INNER", inner_el, inner_face), ("S_OUTER", outer_el, outer_face)):
            f.write(f"*SURFACE, TYPE=ELEMENT, NAME={name}\n")
            f.writelines(f"{e + 1}, S{s}\n" for e, s in zip(elements, labels, strict=True))
        if extra:
            f.write(extra if extra.endswith("\n") else extra + "\n")
    log.info("wrote %d nodes, %d C3D8 elements to %s", len(mesh.points), len(mesh.hexahedra), path)
    return path
