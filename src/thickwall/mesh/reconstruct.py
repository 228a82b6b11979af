"""A closed triangle surface through an oriented point cloud: screened Poisson reconstruction.

A point cloud normally takes the B-spline path. Where that fit cannot follow the organ
(a collapsed section whose edges are far sharper than any control net the points carry,
so the spline folds over), the remesh path can, but it needs triangles. Screened Poisson
reconstruction (Kazhdan & Hoppe 2013; pymeshlab's
``generate_surface_reconstruction_screened_poisson``) solves for the indicator function
whose gradient matches the points' oriented normals, screened towards the points
themselves, and gives its level set: a watertight surface that keeps sharp, thin
sections that the octree resolves (depth 9: cells of 1/512 of the cloud's extent, 0.3 mm
on a 150 mm organ). Noise within a cell is averaged out.

The normals come from the caller (the B-spline fit's, which orient them consistently;
estimating orientation from neighbours alone fails across a section thinner than the
neighbourhood). The reconstruction runs on one thread, so it is reproducible bit for bit.
"""

from __future__ import annotations

import logging

import numpy as np

from ..errors import GeometryError
from .geometry import enclosed_volume
from .nesting import surface_pieces
from .types import TriangleSurface

log = logging.getLogger(__name__)

__all__ = ["POISSON_DEPTH", "poisson_surface"]

#: Octree depth of the reconstruction.
POISSON_DEPTH = 9


def poisson_surface(points: np.ndarray, normals: np.ndarray, depth: int = POISSON_DEPTH) -> TriangleSurface:
    """The screened Poisson surface of oriented points, outward.

    Parameters
    ----------
    points : (n, 3) float array
    normals : (n, 3) float array
        Outward unit normals at the points.
    depth : int
        Octree depth.

    Returns
    -------
    TriangleSurface
        The largest connected piece of the reconstruction (small bubbles that noise can
        leave are dropped), counter-clockwise seen from outside.

    Raises
    ------
    GeometryError
        If the reconstruction is empty.
    """
    import pymeshlab  # here: only a cloud that the B-spline path cannot wall needs it

    points = np.ascontiguousarray(points, dtype=np.float64)
    normals = np.ascontiguousarray(normals, dtype=np.float64)
    if points.shape != normals.shape or points.ndim != 2 or points.shape[1] != 3:
        raise GeometryError(f"expected (n, 3) points and normals, got {points.shape} and {normals.shape}")
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=points, v_normals_matrix=normals))
    # Every parameter is given: pymeshlab takes a filter's last values in the process as the
    # defaults of its next call (the rest are pymeshlab's own defaults).
    meshes.generate_surface_reconstruction_screened_poisson(visiblelayer=False, depth=depth, fulldepth=5, cgdepth=0,
                                                            scale=1.1, samplespernode=1.5, pointweight=4.0, iters=8,
                                                            confidence=False, preclean=True, threads=1)
    mesh = meshes.current_mesh()
    vertices, triangles = np.asarray(mesh.vertex_matrix(), float), np.asarray(mesh.face_matrix(), np.int64)
    if len(triangles) == 0:
        raise GeometryError("the screened Poisson reconstruction of the points is empty")
    pieces = surface_pieces(TriangleSurface(vertices, triangles))
    if len(pieces) > 1:
        log.info("the reconstructed surface has %d pieces; kept the largest (%d of %d vertices)", len(pieces),
                 len(pieces[0].points), len(vertices))
    vertices, triangles = np.asarray(pieces[0].points), np.asarray(pieces[0].triangles)
    if enclosed_volume(vertices, triangles) < 0:
        triangles = triangles[:, ::-1]
    return TriangleSurface(vertices, np.ascontiguousarray(triangles))
