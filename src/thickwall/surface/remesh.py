"""The remeshing path: an unstructured all-quad outer surface on a triangle-surface organ.

One tensor-product B-spline cannot follow every real organ: cups (one cut end), tubes
whose radius goes from 5 to 40 mm, segments that wind through more than a full turn,
folds, collapsed sections. A triangle surface read from a file already *is* the organ,
so on this path nothing is fitted; its triangles are remeshed into good quads instead:

1. **isotropic remeshing** (Botsch and Kobbelt's split / collapse / flip / smooth
   iterations, as pymeshlab's ``meshing_isotropic_explicit_remeshing`` runs them) to
   triangles of an even edge ``h``; boundary edges are remeshed along the boundary, so
   a cut end stays a cut end. A remesh that ends with slivers (``SLIVER_SHARE``) is done
   again in passes whose edge at most doubles from the input's median edge;
2. **all quads** (:mod:`thickwall.surface.quadsplit`): triangles paired into good quads,
   then every face split once (quads in four, triangles left unpaired in three): an
   all-quad mesh of the same topology, open where the input is open, quads of about
   ``h / 2``;
3. **tangential relaxation**: each node moves towards the mean of its edge neighbours
   within its tangent plane, and is projected back onto the input surface (a rim node
   along its rim, onto the input's boundary polyline), which evens out the kites the
   split makes and removes valence-induced slivers;
4. **outward orientation and normals**: the quads are turned so that their right-hand
   normals point out of the volume the surface encloses once its cut ends are closed by
   fans; node normals are the angle-weighted normals of the quads' triangles;
5. **corner optimisation** (:func:`thickwall.surface.quadsmooth.optimise_quads`): each
   node moves where the worst corner of its quads is best, measured about its normal, or
   about the input's own normal where quads fold over the node (a triangle the isotropic
   remesh left folded over a rim of a collapsed section sharper than a quad, say: the
   quads' normals fold with it and would hide the fold); rim quads still folded, or with a
   corner under about 10 degrees, are cut off and the rest optimised again.

The result keeps every node on the input surface (rim nodes on the input rims), so the
outer wall is the organ, up to the chord error of quads of the asked spacing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import GeometryError
from ..mesh import QuadSurface, TriangleSurface
from ..mesh.geometry import closest_point_finder, enclosed_volume, triangle_normals, triangle_quality, vertex_normals
from ..mesh.topology import boundary_edges, edge_adjacency, quad_boundary_edges, unique_edges
from .quadsmooth import corner_sines, optimise_quads
from .quadsplit import pair_triangles, split_faces

log = logging.getLogger(__name__)

__all__ = ["Remeshed", "remesh_quads", "isotropic_remesh", "remesh_edges", "relax",
           "TRIANGLE_EDGE", "RELAX_ITERATIONS", "SLIVER_QUALITY", "SLIVER_SHARE", "REMESH_GROWTH"]

#: Edge of the remeshed triangles over the wanted quad spacing: two triangles of edge h
#: paired into a quad and split in four give quads of side h / 2.
TRIANGLE_EDGE = 2.0
#: Rounds of tangential relaxation after the split.
RELAX_ITERATIONS = 6
#: A triangle of :func:`~thickwall.mesh.geometry.triangle_quality` under this is a sliver.
SLIVER_QUALITY = 0.5
#: A remesh with more than this share of slivers did not converge (one pass leaves 0-3 % on the surfaces of
#: held-out sets 24-25 and the shared data at 2 and 4 mm, a cut ellipsoid 2.8 % at 6 mm, all at rims; set 24's
#: cut haustral tube 9-15 %, the corpus's 43 %): it is done again in passes, each to
#: an edge at most ``REMESH_GROWTH`` times the last (the first from the input's median edge). In one
#: pass from edges far finer than the target, the remesh can stop with slivers: rim vertices at the
#: input's spacing fanned to inner vertices a target edge away, or, on a finely triangulated tube,
#: slivers over the whole surface (the corpus's haustral tube cut at both ends, 0.35-1 mm edges:
#: 1569 of 3638 triangles at 4 mm, 1229 even after 20 iterations; none in passes of 1.7 and 4 mm);
#: their quads hold their cells under 0.2 (held-out set 24's cut haustral tube: 0.149, all at its
#: rims). Only then: on inputs the one pass meshes well, the passes' other quads move the walls'
#: worst cells both ways (held-out set 25, BENCHMARKS.md).
SLIVER_SHARE = 0.05
#: The most a pass of a remesh in passes multiplies the edge by.
REMESH_GROWTH = 2.0
#: A node moves onto the surface only where the surface faces its way (cosine above this).
SAME_SIDE = 0.3
#: Rim quads with a corner whose sine is below this after smoothing are cut off (a corner under
#: 11.5 or over 168.5 degrees) ... A hexahedron's scaled Jacobian at a corner is at most the sine
#: of its outer face's angle there, so such a quad alone holds its cell under 0.2, the least a wall
#: should have (``GeometricOptions.thin_below``): at 0.17 (10 degrees) the rim quads that the split
#: leaves with a rim node of one quad where the rim runs straight on (a corner of 169 degrees) were
#: kept, and the worst cell of held-out set 22's cut tapered cloud was one of them, 0.191 in every
#: wall and retry, the mass-spring wall's too.
TRIM_SINE = 0.2
#: ... in at most this many rounds.
TRIM_ROUNDS = 3


@dataclass(frozen=True)
class Remeshed:
    """An all-quad outer surface made from a triangle surface.

    Attributes
    ----------
    outer : QuadSurface
        All-quad, outward, ``uv`` None; open where the input is open.
    reference : TriangleSurface
        ``outer``'s quads split into triangles: the wall's outer skin, for thickness
        measures and the capping plan.
    source : TriangleSurface
        The input surface the nodes were projected onto.
    """

    outer: QuadSurface
    reference: TriangleSurface
    source: TriangleSurface


def isotropic_remesh(surface: TriangleSurface, edge: float, iterations: int = 8) -> TriangleSurface:
    """Triangles of about ``edge`` mm on ``surface`` (pymeshlab's isotropic explicit remeshing).

    One pass; if it leaves more than ``SLIVER_SHARE`` of slivers, passes from the input again
    (:func:`remesh_edges`), kept if they leave fewer.

    Parameters
    ----------
    surface : TriangleSurface
    edge : float
        Target edge length (mm).
    iterations : int
        Iterations of each pass.

    Returns
    -------
    TriangleSurface
    """
    result = _isotropic(surface, [float(edge)], iterations)
    slivers = _sliver_share(result)
    passes = remesh_edges(surface, edge) if slivers > SLIVER_SHARE else []
    if len(passes) > 1:
        again = _isotropic(surface, passes, iterations)
        fewer = _sliver_share(again)
        log.info("the remesh left %.1f %% of its triangles slivers; in passes of %s mm: %.1f %%", 100 * slivers,
                 ", ".join(f"{e:.2g}" for e in passes), 100 * fewer)
        if fewer < slivers:
            result = again
    return result


def _sliver_share(surface: TriangleSurface) -> float:
    return float(np.mean(triangle_quality(surface.points, surface.triangles) < SLIVER_QUALITY))


def _isotropic(surface: TriangleSurface, edges: list[float], iterations: int) -> TriangleSurface:
    """pymeshlab's isotropic remesh of ``surface``, one pass to each of ``edges`` (mm) in turn."""
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(np.asarray(surface.points, np.float64), np.asarray(surface.triangles, np.int32)))
    value = getattr(pymeshlab, "PureValue", None) or pymeshlab.AbsoluteValue
    for target in edges:
        # Every parameter is given: pymeshlab takes a filter's last values in the process as the
        # defaults of its next call.
        meshes.meshing_isotropic_explicit_remeshing(iterations=iterations, adaptive=False, selectedonly=False,
                                                    targetlen=value(target), featuredeg=180.0, checksurfdist=True,
                                                    maxsurfdist=value(0.25 * target), splitflag=True,
                                                    collapseflag=True, swapflag=True, smoothflag=True,
                                                    reprojectflag=True)
    meshes.meshing_remove_unreferenced_vertices()
    mesh = meshes.current_mesh()
    return TriangleSurface(mesh.vertex_matrix(), mesh.face_matrix())


def remesh_edges(surface: TriangleSurface, edge: float) -> list[float]:
    """The edge of each pass of a remesh in passes (mm): from the input's median edge, growing by
    ``REMESH_GROWTH`` at most, the last ``edge``.

    Parameters
    ----------
    surface : TriangleSurface
    edge : float
        Target edge length (mm).

    Returns
    -------
    list of float
        Increasing; one value, ``edge``, where the input's median edge is at least
        ``edge / REMESH_GROWTH`` (or the surface has no triangle).
    """
    points, triangles = np.asarray(surface.points, np.float64), np.asarray(surface.triangles)
    edge = float(edge)
    if len(triangles) == 0:
        return [edge]
    start = float(np.median(np.linalg.norm(points[triangles[:, [1, 2, 0]]] - points[triangles], axis=2)))
    edges = []
    while start > 0 and start * REMESH_GROWTH < edge:
        start *= REMESH_GROWTH
        edges.append(start)
    return edges + [edge]


def _quad_edges(quads: np.ndarray) -> np.ndarray:
    e = np.concatenate([quads[:, [0, 1]], quads[:, [1, 2]], quads[:, [2, 3]], quads[:, [3, 0]]])
    return e


def _closest_on_segments(queries: np.ndarray, a: np.ndarray, b: np.ndarray, k: int = 8) -> np.ndarray:
    """Closest points of ``queries`` (n, 3) on the segments ``a -> b`` (s, 3): (n, 3) float array."""
    k = min(k, len(a))
    _, near = cKDTree(0.5 * (a + b)).query(queries, k=k)
    near = near.reshape(len(queries), k)
    pa, pb = a[near], b[near]                                   # (n, k, 3)
    d = pb - pa
    s = np.clip(np.einsum("nkd,nkd->nk", queries[:, None] - pa, d) / np.maximum(np.einsum("nkd,nkd->nk", d, d),
                                                                                 1e-300), 0.0, 1.0)
    foot = pa + s[..., None] * d
    best = np.argmin(np.sum((foot - queries[:, None]) ** 2, axis=2), axis=1)
    return foot[np.arange(len(queries)), best]


def _rim_structure(quads: np.ndarray, n: int):
    """Boundary edges of the quads, and each node's role: 0 inside, 1 on a rim, 2 where rims touch."""
    rim = quad_boundary_edges(quads)
    degree = np.bincount(rim.ravel(), minlength=n)
    role = np.where(degree == 0, 0, np.where(degree == 2, 1, 2))
    return rim, role


def relax(points: np.ndarray, quads: np.ndarray, source: TriangleSurface, iterations: int = RELAX_ITERATIONS,
          step: float = 0.8, finder=None) -> np.ndarray:
    """Even out the quads: tangential Laplacian moves, each followed by a projection onto ``source``.

    Inner nodes move ``step`` of the way to the mean of their edge neighbours, within
    their tangent plane, then onto the nearest point of ``source``; rim nodes move to
    the mean of their two rim neighbours, then onto the nearest point of ``source``'s
    boundary polyline; nodes where two rims touch stay where they are.

    Parameters
    ----------
    points : (n, 3) float array
    quads : (m, 4) int array
    source : TriangleSurface
    iterations : int
    step : float
    finder : callable, optional
        :func:`thickwall.mesh.geometry.closest_point_finder` of ``source``.

    Returns
    -------
    (n, 3) float array
    """
    finder = finder or closest_point_finder(source.points, source.triangles)
    same_side = _same_side(finder, source, 1.0)
    x = np.array(points, np.float64)
    n = len(x)
    edges = unique_edges(np.sort(_quad_edges(quads), axis=1))
    adjacency = edge_adjacency(edges, n)
    valence = np.asarray(adjacency.sum(axis=1)).ravel()
    rim, role = _rim_structure(quads, n)
    rim_adj = edge_adjacency(rim, n)
    source_rim = boundary_edges(source.triangles)
    on_rim = role == 1
    inside = role == 0
    if on_rim.any() and len(source_rim) == 0:
        raise GeometryError("the remeshed surface is open but its source is closed")
    sp = np.asarray(source.points)
    for _ in range(iterations):
        normals = vertex_normals(x, np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))
        mean = adjacency @ x / np.maximum(valence, 1)[:, None]
        move = step * (mean - x)
        move -= np.einsum("nk,nk->n", move, normals)[:, None] * normals
        new = x.copy()
        foot = same_side(x[inside] + move[inside], normals[inside])
        new[inside] = np.where(np.isnan(foot), x[inside], foot)
        if on_rim.any():
            rim_mean = rim_adj[on_rim] @ x / 2.0
            target = x[on_rim] + step * (rim_mean - x[on_rim])
            new[on_rim] = _closest_on_segments(target, sp[source_rim[:, 0]], sp[source_rim[:, 1]])
        x = new
    return x


def _orient_outward(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """``quads`` reversed if their right-hand normals point into the enclosed volume.

    The volume of an open surface is taken with each rim closed by a fan to its centroid
    (the rims' own orientation closes them consistently).
    """
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    rim, _ = _rim_structure(quads, len(points))
    n = len(points)
    # Each rim is closed by a fan to its own centroid (rims are the connected pieces of the
    # boundary edges), which closes them all consistently with the quads' orientation.
    label = connected_components(coo_matrix((np.ones(len(rim)), (rim[:, 0], rim[:, 1])), shape=(n, n)),
                                 directed=False)[1]
    pieces, piece = np.unique(label[rim[:, 0]], return_inverse=True)
    centres = np.array([points[np.unique(rim[piece == k])].mean(axis=0) for k in range(len(pieces))]).reshape(-1, 3)
    p = np.concatenate([points, centres])
    fans = np.stack([rim[:, 1], rim[:, 0], n + piece.ravel()], axis=1)
    volume = enclosed_volume(p, np.concatenate([triangles, fans]))
    return quads if volume >= 0 else quads[:, ::-1].copy()


def quad_node_normals(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Angle-weighted unit normals of the nodes of an outward quad surface: (n, 3) float array."""
    return vertex_normals(points, np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))


def _corner_facing(points: np.ndarray, quads: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Cosine of each corner's normal with its quad's (the cross product of its diagonals): (m, 4).

    Negative where the quad folds over that corner; 0 for a quad with no area.
    """
    p = points[quads]
    face = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    face /= np.maximum(np.linalg.norm(face, axis=1, keepdims=True), 1e-300)
    return np.einsum("mcd,md->mc", normals[quads], face)


def _optimise(points: np.ndarray, quads: np.ndarray, source: TriangleSurface, finder) -> np.ndarray:
    """:func:`thickwall.surface.quadsmooth.optimise_quads` on the source surface, rims along the rims.

    ``finder`` is ``closest_point_finder(source.points, source.triangles, weights=True)``.
    """
    n = len(points)
    rim, role = _rim_structure(quads, n)
    tangent = np.zeros((n, 3))
    step = points[rim[:, 1]] - points[rim[:, 0]]
    np.add.at(tangent, rim[:, 0], step)
    np.add.at(tangent, rim[:, 1], step)
    length = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where((role[:, None] == 1) & (length > 0), tangent / np.maximum(length, 1e-300), 0.0)
    sp, st = np.asarray(source.points), np.asarray(source.triangles)
    source_rim = boundary_edges(st)

    def on_rim(p):
        return _closest_on_segments(p, sp[source_rim[:, 0]], sp[source_rim[:, 1]])

    _, _, tri, weights = finder(points)
    faces = triangle_normals(sp, st)[tri]
    normals = quad_node_normals(points, quads)
    sign = 1.0 if np.einsum("nk,nk->", normals, faces) >= 0 else -1.0
    # Where a quad folds over (it faces away from a corner's normal, or across it), the normals
    # of its corners fold with it and its folded corners would look good: its nodes are
    # measured about the source's own normal (its vertex normals interpolated; the face's where
    # even those cancel, on the edge of a knife-edge rim). Rim quads that fold are trimmed instead.
    folded = np.zeros(n, bool)
    folded[quads[(_corner_facing(points, quads, normals) <= 0).any(axis=1) & (role[quads] == 0).all(axis=1)]] = True
    if folded.any():
        surface = np.einsum("nk,nkd->nd", weights[folded], vertex_normals(sp, st)[st[tri[folded]]])
        size = np.linalg.norm(surface, axis=1, keepdims=True)
        normals[folded] = sign * np.where(size > 0.1, surface / np.maximum(size, 1e-300), faces[folded])
    return optimise_quads(points, quads, normals, _same_side(finder, source, sign), role == 2, tangent,
                          on_rim if len(source_rim) else None)


def _same_side(finder, source: TriangleSurface, sign: float):
    """Closest points on ``source`` whose triangle faces the way of the node's normal, else NaN.

    Where two walls of a collapsed organ lie closer than a quad, the closest point of a
    moved node may be on the other wall; such a move would tear the quads across the
    lumen, so it is refused (``sign``: -1 when the nodes' normals and the source's
    triangles are oriented opposite ways).
    """
    facing = triangle_normals(source.points, source.triangles)

    def project(points, normals):
        _, foot, tri, *_ = finder(points)
        ok = sign * np.einsum("nk,nk->n", facing[tri], normals) > SAME_SIDE
        return np.where(ok[:, None], foot, np.nan)

    return project


def _rim_quads_to_keep(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """(m,) bool: False for the quads on a rim that fold over or have a corner below ``TRIM_SINE``.

    A ragged cut end (flaps, spikes, a rim that doubles back) leaves quads there that no
    smoothing can make good; they are cut off, and the rim moves in by one quad there.
    """
    n = len(points)
    rim, role = _rim_structure(quads, n)
    on_rim = (role[quads] > 0).any(axis=1)
    normals = quad_node_normals(points, quads)
    agree = _corner_facing(points, quads, normals).min(axis=1)
    sines = corner_sines(points, quads, normals).min(axis=1)
    rim_keys = np.sort(rim, axis=1) @ np.array([n, 1])
    rim_edges_per_quad = sum(np.isin(np.sort(quads[:, [k, (k + 1) % 4]], axis=1) @ np.array([n, 1]), rim_keys)
                             for k in range(4))
    bad = on_rim & ((sines < TRIM_SINE) | (agree < 0.5) | (rim_edges_per_quad >= 3))
    return ~bad


def _compact(points: np.ndarray, quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop the points no quad uses; renumber the quads."""
    used = np.unique(quads)
    index = np.full(len(points), -1, np.int64)
    index[used] = np.arange(len(used))
    return points[used], index[quads]


def remesh_quads(surface: TriangleSurface, spacing: float, iterations: int = RELAX_ITERATIONS) -> Remeshed:
    """All-quad outer surface of about ``spacing`` mm on ``surface``, open where it is open.

    Parameters
    ----------
    surface : TriangleSurface
        The organ's surface: a manifold, consistently oriented (either way round).
    spacing : float
        Wanted quad edge (mm).
    iterations : int
        Rounds of tangential relaxation.

    Returns
    -------
    Remeshed

    Raises
    ------
    GeometryError
        If remeshing leaves a surface with a different number of open boundaries (the
        spacing is too coarse for the organ's openings).
    """
    from ..mesh.topology import boundary_components

    if not np.isfinite(spacing) or spacing <= 0:
        raise GeometryError(f"the quad spacing must be a positive length, got {spacing}")
    before = boundary_components(surface.triangles, len(surface.points))
    triangles = isotropic_remesh(surface, TRIANGLE_EDGE * spacing)
    after = boundary_components(triangles.triangles, len(triangles.points))
    if len(after) != len(before):
        raise GeometryError(f"remeshing at {spacing:g} mm turned {len(before)} open boundaries into {len(after)}; "
                            "choose a finer --spacing")
    paired, single = pair_triangles(triangles.points, triangles.triangles)
    points, quads = split_faces(triangles.points, [single, paired])
    finder = closest_point_finder(surface.points, surface.triangles, weights=True)
    points = relax(points, quads, surface, iterations, finder=finder)
    quads = _orient_outward(points, quads)
    points = _optimise(points, quads, surface, finder)
    for _ in range(TRIM_ROUNDS):
        kept = _rim_quads_to_keep(points, quads)
        if kept.all():
            break
        log.info("trimmed %d quads off a ragged cut end", int(np.sum(~kept)))
        points, quads = _compact(points, quads[kept])
        points = _optimise(points, quads, surface, finder)
    normals = quad_node_normals(points, quads)
    outer = QuadSurface(points, quads, normals)
    reference = TriangleSurface(points, np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))
    # (the stage says "remeshed N triangles into M quads"; this line only what it does not)
    log.debug("remesh: %d triangles of %.2g mm edges, %d pairs of them quads, %d left over and split",
              len(triangles.triangles), TRIANGLE_EDGE * spacing, len(paired), len(single))
    return Remeshed(outer, reference, surface)
