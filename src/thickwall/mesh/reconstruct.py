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

The indicator function closes every surface, also where the points stop: a cloud of an
organ cut at one end (a rectum segmented up to the sigmoid) gets a cap of invented surface
over its cut, which squeezes the wall there. :func:`trim_unsupported` takes such caps off,
as the Poisson reconstruction's authors trim by sample density: a vertex is supported when
a point lies within ``TRIM_FACTOR`` times the median vertex-to-point distance (that median
is about half the sampling spacing, or the noise where that is larger; on the corpus's
closed organs the farthest vertex lies within 4 of them), and a region of unsupported
vertices is a cut only where it reaches ``DEPTH_FACTOR`` times as far from the points (a
cap spans the organ's cross-section, a few millimetres at the least; a vertex that noise
leaves a little far does not). The surface keeps its rim there, open, as
a cut surface given as a file does. Cut at the support radius, that rim is still a lip of
invented surface beyond the last points (on a haustral tube cut at both ends, 40K points
with 0.3 mm noise: 1.8 mm at RMS around its rims, its wall's outer side 0.53 mm RMS from the
truth); the lip is eroded back to ``RIM_FACTOR`` median distances from the points, along a
level line of the distance averaged over a few rings (:func:`_eroded`), so the rim follows
the points smoothly (that tube's outer side 0.12 mm RMS from the truth). A trimmed surface
is then decimated (:func:`decimated`): its triangles, rims included, are the octree's cells,
and the remesh path would keep a rim's vertices that fine. An organ's surface has no handle
(:func:`~thickwall.mesh.topology.handles`), but the screened Poisson can bridge a fold with a
tunnel under a millimetre wide, which the topology-keeping decimation keeps and the remesh makes
a knot of folded quads (a warped colon segment's cloud: the same 18 inverted cells in every wall
on it); such a surface is decimated once more free to change its topology, which closes them.
Its rims are then smoothed
(:func:`smoothed_rims`), whose zigzag the remesh would keep too. The same rule,
:func:`unsupported_regions`, finds the cap a closed B-spline puts over a cloud's cut
(:func:`thickwall.pipeline.stages.spline_cap`).
"""

from __future__ import annotations

import logging

import numpy as np

from ..errors import GeometryError
from .geometry import enclosed_volume, triangle_areas
from .nesting import surface_pieces
from .topology import boundary_components, handles, masked_regions
from .validate import surface_defects
from .types import TriangleSurface

log = logging.getLogger(__name__)

__all__ = ["POISSON_DEPTH", "TRIM_FACTOR", "DEPTH_FACTOR", "RIM_FACTOR", "RECONSTRUCTION_EDGE", "poisson_surface",
           "trim_unsupported", "unsupported_regions", "decimated", "smoothed_rims", "RIM_ROUNDS"]

#: Octree depth of the reconstruction.
POISSON_DEPTH = 9
#: A vertex farther from the points than this many median vertex-to-point distances is unsupported.
TRIM_FACTOR = 6.0
#: ... and a region of them is a cut when it reaches this many support radii from the points.
DEPTH_FACTOR = 1.5
#: Past the trimmed rim the reconstruction still runs on as far as the support radius: its lip
#: is eroded back to where a point lies within this many median vertex-to-point distances.
RIM_FACTOR = 2.0
#: Rounds of neighbour averaging of the distance to the points before the lip is cut.
RIM_SMOOTHING = 5
#: Edge (mm) a trimmed reconstruction is decimated to before it is remeshed (:func:`decimated`).
RECONSTRUCTION_EDGE = 1.0
#: Holes of at most this many edges that closing a reconstruction's handles leaves are closed (a cut rim
#: of an organ has 100 and more edges of 1 mm; one as short would be closed too, and the result then
#: refused for having fewer rims).
HANDLE_HOLE = 12
#: Rounds of half-way moves of each rim vertex towards its two rim neighbours (:func:`smoothed_rims`).
RIM_ROUNDS = 3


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


def decimated(surface: TriangleSurface, edge: float = RECONSTRUCTION_EDGE) -> TriangleSurface:
    """``surface`` with triangles of about ``edge`` mm: quadric edge collapse (Garland & Heckbert
    1997; pymeshlab's ``meshing_decimation_quadric_edge_collapse``), its rims collapsed too.

    The reconstruction's triangles are the octree's cells (0.3 mm on a 150 mm organ), and a
    trimmed rim keeps that zigzag; the isotropic remesh of the remesh path splits a rim's
    edges but does not collapse them, so a rim of 0.3 mm edges would border the wall with
    quads a fraction of the asked spacing (on a warped real colon segment's cloud, 1 836
    rim nodes of 5 470 at 2 mm quads). Collapsed to ``edge``, the surface comes as the
    segmentations' surfaces the remesh path is made for (0.7 to 1.2 mm on the shared files).
    The collapse keeps the topology; where the result has handles it is collapsed again free to
    change it (:func:`_without_handles`).

    Parameters
    ----------
    surface : TriangleSurface
    edge : float
        Wanted edge length (mm); a surface already that coarse comes back itself.

    Returns
    -------
    TriangleSurface
    """
    vertices, triangles = np.asarray(surface.points, np.float64), np.asarray(surface.triangles, np.int32)
    wanted = int(float(triangle_areas(vertices, triangles).sum()) / (np.sqrt(3) / 4 * edge ** 2))
    if wanted >= len(triangles) or wanted < 4:
        return surface
    meshes = _quadric_collapse(vertices, triangles, wanted, keep_topology=True)
    log.info("decimated the reconstruction to edges of about %g mm: %d -> %d triangles", edge, len(triangles),
             meshes.current_mesh().face_number())
    result = _current(meshes)
    tunnels = handles(result.triangles)
    if tunnels:
        result = _without_handles(vertices, triangles, wanted, result, tunnels)
    return result


def _quadric_collapse(vertices: np.ndarray, triangles: np.ndarray, wanted: int, keep_topology: bool):
    """A pymeshlab MeshSet holding ``triangles`` collapsed to about ``wanted`` triangles by the quadric."""
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertices, triangles))
    # Every parameter is given (pymeshlab keeps a filter's last values as its next defaults).
    meshes.meshing_decimation_quadric_edge_collapse(targetfacenum=wanted, targetperc=0.0, qualitythr=0.3,
                                                    preserveboundary=False, boundaryweight=1.0, preservenormal=True,
                                                    preservetopology=keep_topology, optimalplacement=True,
                                                    planarquadric=True, planarweight=0.001, qualityweight=False,
                                                    autoclean=True, selected=False)
    return meshes


def _current(meshes) -> TriangleSurface:
    mesh = meshes.current_mesh()
    return TriangleSurface(np.asarray(mesh.vertex_matrix(), float), np.asarray(mesh.face_matrix(), np.int64))


def _without_handles(vertices: np.ndarray, triangles: np.ndarray, wanted: int, kept: TriangleSurface,
                     tunnels: int) -> TriangleSurface:
    """The decimation again, free to change the topology, so that its edge collapses close the
    handles (an organ's surface has none: a handle is the reconstruction's noise, a tunnel
    through a fold under a millimetre wide, which the remesh would turn into a knot of folded
    quads and every wall on it into inverted cells); the edges and vertices that leaves
    non-manifold lose their triangles and the holes of up to ``HANDLE_HOLE`` edges that makes
    are closed. Kept only if it has fewer handles, is a manifold and has as many open
    boundaries; ``kept`` otherwise."""
    import pymeshlab

    meshes = _quadric_collapse(vertices, triangles, wanted, keep_topology=False)
    meshes.meshing_repair_non_manifold_edges(method="Remove Faces")
    meshes.meshing_repair_non_manifold_vertices(vertdispratio=0.0)
    meshes.meshing_close_holes(maxholesize=HANDLE_HOLE, selected=False, newfaceselected=False, selfintersection=True,
                               refinehole=False, refineholeedgelen=pymeshlab.PercentageValue(3))
    meshes.meshing_remove_unreferenced_vertices()
    trial = _current(meshes)
    left = handles(trial.triangles)
    rims = len(boundary_components(kept.triangles, len(kept.points)))
    if (left < tunnels and surface_defects(trial.triangles, len(trial.points)).ok
            and len(boundary_components(trial.triangles, len(trial.points))) == rims):
        log.info("the reconstruction had %d handle%s (tunnels that no organ has): decimated "
                 "again free to change its topology, %d left", tunnels, "" if tunnels == 1 else "s", left)
        return trial
    log.warning("the reconstruction has %d handle%s (tunnels that no organ has), which could not be closed; the "
                "wall may fold there", tunnels, "" if tunnels == 1 else "s")
    return kept


def smoothed_rims(surface: TriangleSurface, rounds: int = RIM_ROUNDS, step: float = 0.5) -> TriangleSurface:
    """``surface`` with each rim's zigzag smoothed: ``rounds`` moves of every rim vertex
    ``step`` of the way to the midpoint of its two rim neighbours (a vertex where rims
    touch stays).

    A trimmed reconstruction's lip zigzags across the octree's cells, and even decimated
    it turns by tens of degrees from edge to edge; the isotropic remesh collapses a rim
    edge only where the rim runs on nearly straight, so it kept most of them (on a warped
    colon segment's cloud, 406 rim edges of median 0.72 mm at 4 mm triangles; after three
    rounds, 102 of 3.6 mm), and the wall's quads along the cut were a fifth of the spacing
    asked. The lip moves by a fraction of the zigzag (under a millimetre there): where the
    points stop is known no better than that.

    Parameters
    ----------
    surface : TriangleSurface
    rounds : int
    step : float

    Returns
    -------
    TriangleSurface
        ``surface`` itself when it has no rim.
    """
    from .topology import boundary_edges, edge_adjacency

    rim = boundary_edges(surface.triangles)
    if len(rim) == 0 or rounds <= 0:
        return surface
    n = len(surface.points)
    degree = np.bincount(rim.ravel(), minlength=n)
    moving = np.flatnonzero(degree == 2)
    neighbours = edge_adjacency(rim, n)[moving]
    points = np.array(surface.points)
    for _ in range(rounds):
        points[moving] += step * (neighbours @ points / 2.0 - points[moving])
    log.info("smoothed the reconstruction's rims (%d vertices, %d rounds): moved %.2f mm at most", len(moving),
             rounds, float(np.linalg.norm(points[moving] - surface.points[moving], axis=1).max()))
    return TriangleSurface(points, surface.triangles)


def unsupported_regions(surface: TriangleSurface, tree, factor: float = TRIM_FACTOR) -> tuple[np.ndarray, dict]:
    """The vertices of ``surface`` in regions that no point supports: :func:`trim_unsupported`'s rule.

    A vertex is unsupported farther than ``factor`` median vertex-to-point distances (the
    support radius) from every point; a connected region of them is a cut when one of its
    vertices is at least :data:`DEPTH_FACTOR` radii away (a cap over a cut end, not the gap
    between two points).

    Parameters
    ----------
    surface : TriangleSurface
    tree : scipy.spatial.cKDTree
        Of the points (n, 3).
    factor : float

    Returns
    -------
    cut : (p,) bool array
        The vertices of the cut regions.
    record : dict
        ``radius_mm``, ``regions`` (how many), ``share`` (of the surface's area the cut
        regions' triangles cover), ``farthest_mm`` (the farthest vertex from the points).
    """
    vertices, triangles = np.asarray(surface.points, float), np.asarray(surface.triangles, np.int64)
    distance = tree.query(vertices)[0]
    radius = factor * float(np.median(distance[np.unique(triangles)]))
    record = {"radius_mm": radius, "regions": 0, "share": 0.0, "farthest_mm": float(distance.max())}
    far = distance > radius
    if not far.any():
        return far, record
    label = masked_regions(triangles, far)[0]
    depth = np.zeros(label.max() + 1)
    np.maximum.at(depth, label[far], distance[far])
    cut = far & (depth[label] >= DEPTH_FACTOR * radius)
    if cut.any():
        areas = triangle_areas(vertices, triangles)
        record.update(regions=int(len(np.unique(label[cut]))),
                      share=float(areas[cut[triangles].any(axis=1)].sum() / max(areas.sum(), 1e-300)))
    return cut, record


def trim_unsupported(surface: TriangleSurface, points: np.ndarray,
                     factor: float = TRIM_FACTOR) -> tuple[TriangleSurface, dict]:
    """``surface`` without the regions that no point supports (caps over a cloud's cut ends).

    Parameters
    ----------
    surface : TriangleSurface
        A reconstruction through ``points`` (:func:`poisson_surface`).
    points : (n, 3) float array
        The points it was reconstructed from.
    factor : float
        The support radius in median vertex-to-point distances.

    Returns
    -------
    TriangleSurface
        ``surface`` itself where nothing is trimmed; else its largest piece once each
        unsupported region (connected vertices farther than the radius from every point,
        one of them at least ``DEPTH_FACTOR`` times as far) and every triangle touching it are removed,
        and the lip left past the last points eroded (:func:`_eroded`).
    dict
        ``radius_mm``, ``regions`` (trimmed), ``triangles`` (removed), ``farthest_mm``
        (the farthest vertex from the points before trimming), ``eroded`` (vertices of the
        rim's lip removed after).
    """
    from scipy.spatial import cKDTree

    vertices, triangles = np.asarray(surface.points, float), np.asarray(surface.triangles, np.int64)
    tree = cKDTree(np.asarray(points, float))
    cut, found = unsupported_regions(surface, tree, factor)
    radius = found["radius_mm"]
    record = {"radius_mm": radius, "regions": found["regions"], "triangles": 0, "farthest_mm": found["farthest_mm"],
              "eroded": 0}
    if not cut.any():
        return surface, record
    keep = ~cut[triangles].any(axis=1)
    trimmed = surface_pieces(TriangleSurface(vertices, triangles[keep]))[0]
    log.info("trimmed %d region%s of the reconstruction that no point supports (%d triangles farther than %.2g mm "
             "from the points, up to %.3g mm): the surface is left open there", record["regions"],
             "" if record["regions"] == 1 else "s", len(triangles) - len(trimmed.triangles), radius,
             record["farthest_mm"])
    eroded = _eroded(trimmed, tree, RIM_FACTOR * radius / factor)
    record.update(triangles=int(len(triangles) - len(eroded.triangles)),
                  eroded=int(len(trimmed.points) - len(eroded.points)))
    return eroded, record


def _eroded(surface: TriangleSurface, tree, reach: float) -> TriangleSurface:
    """``surface`` less its rim's lip: the vertices farther than ``reach`` from every point of
    ``tree`` (a k-d tree of the points) that are joined to the open rim through such vertices,
    and every triangle touching them; its largest piece. ``surface`` itself if none is."""
    from .topology import boundary_edges

    vertices, triangles = np.asarray(surface.points, float), np.asarray(surface.triangles, np.int64)
    n = len(vertices)
    edges = triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    # The distance to the nearest point rises and falls between the points; averaged over a few
    # rings of neighbours, its level line, where the lip is cut, runs smoothly along the rim.
    distance = tree.query(vertices)[0]
    degree = np.maximum(np.bincount(edges.ravel(), minlength=n), 1)
    for _ in range(RIM_SMOOTHING):
        distance = 0.5 * distance + 0.5 * (np.bincount(edges[:, 0], distance[edges[:, 1]], n)
                                           + np.bincount(edges[:, 1], distance[edges[:, 0]], n)) / degree
    far = distance > reach
    rim = np.unique(boundary_edges(triangles))
    if not far[rim].any():
        return surface
    label = masked_regions(triangles, far)[0]
    lip = far & np.isin(label, label[rim[far[rim]]])
    keep = ~lip[triangles].any(axis=1)
    if not keep.any():
        return surface
    eroded = surface_pieces(TriangleSurface(vertices, triangles[keep]))[0]
    log.info("eroded the trimmed rim back to the points: %d vertices farther than %.2g mm from them removed",
             int(lip.sum()), reach)
    return eroded
