#!/usr/bin/env python
"""Issue 21's generalisation benchmark: ``thickwall build`` on inputs it was never tuned on, judged from outside.

What it measures. Each case is an input file and the build options a user would give; the
script writes the input itself (deterministically, under ``--work``), runs
``python -m thickwall build INPUT OPTIONS --method M --export vtu,inp --no-report -o OUT --overwrite``
as a process of its own (the thickwall of ``--src``, default this checkout's ``src``), and
judges the ``wall.vtu`` it writes with its own code, not thickwall's quality code:

* cells: scaled Jacobian of each hexahedron (min over its 8 corners of the triple product of
  the three unit edges at the corner, Verdict's corner frames), inverted (<= 0), degenerate
  (0 < SJ < 1e-3), the minimum, the share >= 0.5; overlapping cells are the tool's own count
  (``report.json`` ``wall.overlapping_cells``);
* outer side: RMS and 99th percentile of the distance of the wall's outer nodes to the *input*
  surface (the file's triangles; for a cloud or a label volume, the surface it was made from;
  for a real mask with no truth, the mask's own marching-cubes surface at level 0.5);
* thickness: each column's outer node k and inner node (followed down the columns of the
  cells, checked against thickwall's layer-major numbering: outer = first n nodes, inner =
  last n). The *allowed* thickness is min(d, (w - 0.2 d) / 2), w the length of the ray cast
  from the input point nearest the outer node along the input's inward normal there to where
  it leaves the organ (``thickwall.mesh.intersect.ray_hits``, exits only; a ray that leaves
  through a cut end has w = inf). The measured thickness is the inner node's distance to the
  input surface; a column passes when |measured / allowed - 1| <= 0.10;
* cost: wall seconds of the build process and its peak resident memory, the ``ru_maxrss`` that
  ``os.wait4`` returns for that one child (its own high-water mark, or that of the largest
  process it waited for): each build is waited for by its pid, so cases never mix, unlike
  ``getrusage(RUSAGE_CHILDREN)``, which keeps the largest child so far.

A refusal (exit 3: an invalid or too thin wall) is a result: the case is then built again with
``--allow-invalid`` so that its wall can still be judged, and both exit codes are kept. The
targets below (issue 21's) are fixed before any run; a case meets them or names what it misses.

Sets: ``--set heldout`` (default; 14 cases never used in development: a real CT rectum as a
surface, a cloud and two label volumes, the three colons and the rectum moved and warped with
seeds 11-13, the body atlas's two colons, a real TotalSegmentator folder, two corpus shapes
warped with seed 21), ``--set heldout2`` (8 cases, added after the first set's run: the three
colons, the rectum and four corpus shapes moved and warped with seeds 31-34, never built
before that set's run), ``--set heldout3`` (8 cases, added before the third run: the same
sources moved and warped with seeds 41-44, never built before that set's run), ``--set heldout4``
(8 cases, added before the fourth run, after the thinning where a wall folds: seeds 51-54),
``--set heldout5`` (5 clouds of cut organs, added with the trimmed reconstruction, before its
first run: two real colons and three corpus shapes cut at one or both ends, moved and warped
with seeds 61-64, 40K points with 0.3 mm noise), ``--set heldout6`` (8 cases, added before its first
run, after the thinning judged piece by piece: the fourth set's sources warped with seeds 71-74),
``--set heldout7`` (8 cases, added before its first run, to judge build's retries made cheapest
first: the same sources warped with seeds 81-84), ``--set heldout8`` (8 cases, added before its
first run, to judge finer quads for a valid geometric wall's low cell: seeds 91-94), ``--set heldout9``
(5 clouds of cut organs, added before its first run, to judge their normals oriented along the
sheet: the fifth set's sources warped with seeds 101-105), ``--set heldout10`` (the same five sources,
added before its first run, to judge the reconstruction decimated before it is remeshed: seeds
111-115), ``--set heldout11`` (the same five sources, added before its first run, to judge the
reconstruction's rims smoothed before it is remeshed: seeds 121-125), ``--set heldout12`` (the
same five sources, added before its first run, to judge a closed spline's cap over a cut as a
reason to remesh: seeds 131-135), ``--set heldout13`` (13 cases, added before its first run, to
judge the remesher's corner optimiser kept from shortening edges, since reverted on its evidence: the
cut clouds with seeds 141-145, the warped surfaces with seeds 151-154), ``--set heldout14`` (13 cases, added before its first run, to
judge the change since 647bcfc at its review: seeds 161-165 and 171-174), ``--set heldout15`` (13 cases, added before
its first run, to judge a cut cloud walled on the remesh path first and its closed spline's cap last: seeds 181-185 and
191-194), ``--set heldout16`` (13 cases, added before its first run, to judge the geometric offset's optimisers aimed
at a scaled Jacobian of 0.5 rather than 0.3: seeds 201-205 and 211-214), ``--set heldout17`` (13 cases, added before
its first run, to judge the one-node optimisers at 0.5 with the patch untangler kept at 0.3: seeds 221-225 and 231-234),
``--set heldout18`` (13 cases, added before its first run, to judge the change since 0fb29d2 at its review: seeds 241-245
and 251-254), ``--set heldout19`` (13 cases, added before its first run, to judge the optimisers run again after the
patch untangler: seeds 261-265 and 271-274), ``--set heldout20`` (13 cases, added before its first run, to judge a
reconstruction's handles closed: seeds 281-285 and 291-294), ``--set heldout21`` (13 cases, added before its first
run, to judge the change since d76c6ef at its review: seeds 301-305 and 311-314), ``--set heldout22`` (13 cases,
added before its first run, to judge a fan of inverted columns re-placed by its ring's affine map: seeds 321-325 and
331-334), ``--set heldout23`` (13 cases, added before its first run, to judge rim quads trimmed where a corner
alone bounds its cell under the least scaled Jacobian asked: seeds 341-345 and 351-354), ``--set heldout24`` (13 cases,
added before its first run, to judge the geometric offset's optimisers aimed at 0.6: seeds 361-365 and 371-374),
``--set heldout25`` (13 cases, added before its first run, to judge the isotropic remesh in passes that at most double
their edge: seeds 381-385 and 391-394), ``--set heldout26`` (13 cases, added before its first run, to judge a remesh
left with slivers done again in such passes: seeds 401-405 and 411-414), ``--set heldout27`` (13 cases, added before
its first run, to judge the code at its review of the change since f35134f: seeds 421-425 and 431-434), ``--set heldout28``
(13 cases, added before its first run, to judge the code with the harmonic field solved on one BLAS thread: seeds 441-445
and 451-454), ``--set heldout29`` (13 cases, added before its first run, to judge the code with its compiled kernels on
every core: seeds 461-465 and 471-474), ``--set heldout30`` (13 cases, added before its first run, to judge the code at
its review of the change since ea9e48e: seeds 481-485 and 491-494) and ``--set dev`` (6 cases: the README's commands). Run
``python benchmarks/heldout.py --list`` for the cases and their inputs.

Rerun::

    python benchmarks/heldout.py --set dev --method mss --json dev-mss.json      # development set
    python benchmarks/heldout.py --method geometric --json heldout-geometric.json  # the held-out run
    python benchmarks/heldout.py --set heldout --inputs-only                        # inputs only, no build
    python benchmarks/heldout.py --set dev --cases segment,bladder                  # a subset

It prints one line per case as it finishes, then a markdown table, the machine (``nproc``, the
load average at the start, the reference workload of ``benchmarks/e2e.py`` so that seconds can
be read as ratios) and writes every number to ``--json``. ``--judge-only`` judges the walls
of an earlier run again (from ``WORK/runs``) without building. Each held-out run is logged in
``WORK/heldout_runs.json``; a second one says so.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import platform
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

# ----------------------------------------------------------------------------- targets (fixed, issue 21)

MAX_INVERTED = 0
MAX_DEGENERATE = 0
MAX_OVERLAPPING = 0
DEGENERATE_SJ = 1e-3             # 0 < SJ < this is a degenerate cell
MIN_SJ = 0.2
GOOD_SJ = 0.5
MIN_SHARE_GOOD_SJ = 0.97         # share of cells with SJ >= GOOD_SJ
GAP_FRACTION = 0.2               # allowed thickness min(d, (w - GAP_FRACTION d) / 2)
ALLOWED_TOLERANCE = 0.10         # a column passes when |measured / allowed - 1| <= this
MIN_SHARE_ALLOWED = 0.95
MAX_OUTER_RMS = {"surface": 0.3, "cloud": 0.3, "volume": 0.6}   # mm, against the input (or its truth)
MAX_SECONDS = 60.0
MAX_GB = 2.0                     # GiB of peak RSS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
COLON = (0.8, 0.8, 1.0)          # GCA-Models surfaces are in CT voxel units
CLOUD_SEED = 11
MIN_CUT_AREA = 25.0              # mm^2: a mask cut by the image edge over at least this is open there (README)


# ----------------------------------------------------------------------------- geometry of the judge

def _dot(a, b):
    return np.einsum("...k,...k->...", a, b)


def boundary_edges(triangles: np.ndarray) -> np.ndarray:
    """Directed edges (a, b) used by one triangle only, as that triangle orders them."""
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return directed[counts[inverse.ravel()] == 1]


def edge_loops(edges: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Loop number of each boundary edge and the vertices of the loops (connected components)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(edges) == 0:
        return np.zeros(0, int), np.zeros(n, int)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    return label[edges[:, 0]], label


def fan_cap(points, triangles):
    """The surface with every boundary loop closed by a fan from the loop's centroid."""
    edges = boundary_edges(triangles)
    if len(edges) == 0:
        return points, triangles
    loop, _ = edge_loops(edges, len(points))
    ids, loop = np.unique(loop, return_inverse=True)
    centres = np.stack([points[np.unique(edges[loop == k])].mean(axis=0) for k in range(len(ids))])
    cap = np.column_stack([edges[:, 1], edges[:, 0], len(points) + loop])
    return np.concatenate([points, centres]), np.concatenate([triangles, cap])


def signed_volume(points, triangles) -> float:
    """Divergence-theorem volume of the surface with its boundary loops fan-capped (> 0: outward)."""
    p, t = fan_cap(points, triangles)
    p = p - p.mean(axis=0)
    a, b, c = (p[t[:, k]] for k in range(3))
    return float(_dot(a, np.cross(b, c)).sum() / 6.0)


def pieces(triangles: np.ndarray, n: int) -> np.ndarray:
    """Connected component of each triangle (through shared vertices)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]]])
    _, label = connected_components(coo_matrix((np.ones(len(edges)), tuple(edges.T)), shape=(n, n)), directed=False)
    return label[triangles[:, 0]]


def compact(points, triangles):
    used, inverse = np.unique(triangles, return_inverse=True)
    return points[used], inverse.reshape(-1, 3)


def outer_piece(points, triangles):
    """The piece enclosing the largest volume (the outer of two nested tubes)."""
    label = pieces(triangles, len(points))
    best = max(np.unique(label), key=lambda k: abs(signed_volume(*compact(points, triangles[label == k]))))
    return compact(points, triangles[label == best])


def closest_on_triangles(p, a, b, c):
    """Closest point of triangle (a, b, c) to p, row by row, and its barycentric weights (Ericson)."""
    ab, ac = b - a, c - a
    d1, d2 = _dot(ab, p - a), _dot(ac, p - a)
    d3, d4 = _dot(ab, p - b), _dot(ac, p - b)
    d5, d6 = _dot(ab, p - c), _dot(ac, p - c)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        u = 1.0 - v - w
        weights = np.stack([u, v, w], axis=1)
        regions = [  # lowest precedence first: each later one overrides
            (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
            (vb <= 0) & (d2 >= 0) & (d6 <= 0),
            (d6 >= 0) & (d5 <= d6),
            (vc <= 0) & (d1 >= 0) & (d3 <= 0),
            (d3 >= 0) & (d4 <= d3),
            (d1 <= 0) & (d2 <= 0)]
        s_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        s_ac = d2 / (d2 - d6)
        s_ab = d1 / (d1 - d3)
    one, zero = np.ones_like(d1), np.zeros_like(d1)
    values = [np.stack([zero, 1 - s_bc, s_bc], 1), np.stack([1 - s_ac, zero, s_ac], 1),
              np.stack([zero, zero, one], 1), np.stack([1 - s_ab, s_ab, zero], 1),
              np.stack([zero, one, zero], 1), np.stack([one, zero, zero], 1)]
    for region, value in zip(regions, values):
        weights = np.where(region[:, None], value, weights)
    bad = ~np.all(np.isfinite(weights), axis=1)       # a degenerate triangle: its nearest corner
    if np.any(bad):
        corner = np.argmin(np.stack([_dot(x[bad] - p[bad], x[bad] - p[bad]) for x in (a, b, c)], 1), axis=1)
        weights[bad] = np.eye(3)[corner]
    point = weights[:, :1] * a + weights[:, 1:2] * b + weights[:, 2:] * c
    return point, weights


class Reference:
    """The surface a wall is judged against: outward triangles, exact closest points, inward rays."""

    def __init__(self, points, triangles):
        from scipy.spatial import cKDTree

        self.points = np.asarray(points, dtype=np.float64)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        if signed_volume(self.points, self.triangles) < 0:
            self.triangles = self.triangles[:, [0, 2, 1]]
        a, b, c = (self.points[self.triangles[:, k]] for k in range(3))
        face = np.cross(b - a, c - a)
        normals = np.zeros_like(self.points)
        for k in range(3):
            np.add.at(normals, self.triangles[:, k], face)          # area-weighted vertex normals
        self.normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
        self.centres = (a + b + c) / 3.0
        radius = np.sqrt(np.max([_dot(x - self.centres, x - self.centres) for x in (a, b, c)], axis=0))
        self.vertex_tree = cKDTree(self.points)
        level = np.floor(np.log2(np.maximum(radius, 1e-9) / max(radius.min(), 1e-9))).astype(int)
        self.bins = []                                   # triangles by size: (tree of centres, ids, max radius)
        for k in np.unique(level):
            ids = np.flatnonzero(level == k)
            self.bins.append((cKDTree(self.centres[ids]), ids, float(radius[ids].max())))
        self.boundary_edges = len(boundary_edges(self.triangles))

    def closest(self, queries, chunk: int = 2000):
        """Distance, closest point and interpolated unit normal on the surface for each query point."""
        queries = np.asarray(queries, dtype=np.float64)
        dist = np.empty(len(queries))
        point = np.empty_like(queries)
        normal = np.empty_like(queries)
        for s in range(0, len(queries), chunk):
            q = queries[s:s + chunk]
            bound = self.vertex_tree.query(q)[0] * (1 + 1e-9) + 1e-9      # the nearest vertex: an upper bound
            owners, cands = [], []
            for tree, ids, rmax in self.bins:
                for i, hits in enumerate(tree.query_ball_point(q, bound + rmax, return_sorted=False)):
                    if hits:
                        owners.append(np.full(len(hits), i))
                        cands.append(ids[np.asarray(hits)])
            owner, tri = np.concatenate(owners), np.concatenate(cands)
            t = self.triangles[tri]
            near, weights = closest_on_triangles(q[owner], *(self.points[t[:, k]] for k in range(3)))
            d2 = _dot(near - q[owner], near - q[owner])
            order = np.lexsort((d2, owner))
            first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
            assert len(first) == len(q), "every query has a candidate (its nearest vertex's triangles)"
            dist[s:s + chunk] = np.sqrt(d2[first])
            point[s:s + chunk] = near[first]
            n = np.einsum("ij,ijk->ik", weights[first], self.normals[t[first]])
            normal[s:s + chunk] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        return dist, point, normal

    def inward_width(self, origins, normals):
        """Length of the ray from each origin along -normal to where it leaves the organ (inf: it never does)."""
        from thickwall.mesh.intersect import ray_hits

        span = float(np.linalg.norm(np.ptp(self.points, axis=0)))
        return ray_hits(origins, -normals, self.points, self.triangles, 4.0 * span + 1.0, ignore_within=1e-4,
                        exits_only=True)


#: Verdict's corner frames of a VTK hexahedron: corner, then its three neighbours (right-handed).
CORNERS = np.array([[0, 1, 3, 4], [1, 2, 0, 5], [2, 3, 1, 6], [3, 0, 2, 7],
                    [4, 7, 5, 0], [5, 4, 6, 1], [6, 5, 7, 2], [7, 6, 4, 3]])


def scaled_jacobian(points, hexahedra, centre: bool = False) -> np.ndarray:
    """Min over the 8 corners (and, with ``centre``, Verdict's principal axes at the centre) of the
    scaled Jacobian: the triple product of the three unit edge vectors."""
    p = points[hexahedra]
    e = p[:, CORNERS[:, 1:]] - p[:, CORNERS[:, :1]]                        # (m, 8, 3, 3)
    e = e / np.maximum(np.linalg.norm(e, axis=3, keepdims=True), 1e-300)
    sj = _dot(e[:, :, 0], np.cross(e[:, :, 1], e[:, :, 2])).min(axis=1)
    if centre:
        axes = [p[:, [1, 2, 6, 5]].sum(1) - p[:, [0, 3, 7, 4]].sum(1),
                p[:, [3, 2, 6, 7]].sum(1) - p[:, [0, 1, 5, 4]].sum(1),
                p[:, [4, 5, 6, 7]].sum(1) - p[:, [0, 1, 2, 3]].sum(1)]
        axes = [x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-300) for x in axes]
        sj = np.minimum(sj, _dot(axes[0], np.cross(axes[1], axes[2])))
    return sj


def judge(out: Path, reference: Reference, d: float, layers: int) -> dict:
    """The judge's numbers for one wall folder (``wall.vtu`` and ``report.json``)."""
    import meshio

    mesh = meshio.read(out / "wall.vtu")
    hexes = mesh.cells_dict["hexahedron"]
    points = np.asarray(mesh.points, dtype=np.float64)
    surface = np.asarray(mesh.point_data["surface"])
    layer = np.asarray(mesh.cell_data_dict["layer"]["hexahedron"])
    report = json.loads((out / "report.json").read_text())
    wall = report.get("wall", {})
    sj = scaled_jacobian(points, hexes)
    # columns: each cell's edges 4->0, 5->1, 6->2, 7->3 go one level down from the outer side
    down = np.full(len(points), -1)
    for k in range(4):
        down[hexes[:, 4 + k]] = hexes[:, k]
    outer = np.flatnonzero(surface == 1)
    inner = outer.copy()
    levels = int(layer.max()) + 1
    for _ in range(levels):
        inner = down[inner]
    paired = bool(np.all(inner >= 0) and np.all(surface[np.maximum(inner, 0)] == 2))
    n = len(outer)
    layer_major = bool(np.array_equal(outer, np.arange(n)) and np.array_equal(inner, levels * n + np.arange(n))
                       and len(points) == (levels + 1) * n)
    if not paired:
        raise RuntimeError("the columns of wall.vtu do not lead from every outer node to an inner node")
    outer_dist, foot, normal = reference.closest(points[outer])
    inner_dist, _, _ = reference.closest(points[inner])
    inward = _dot(points[inner] - foot, normal) < 0              # the wall grew into the organ
    width = reference.inward_width(foot, normal)
    allowed = np.minimum(d, (width - GAP_FRACTION * d) / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(allowed > 0, inner_dist / allowed, np.inf)
    within = np.abs(ratio - 1.0) <= ALLOWED_TOLERANCE
    tool_sj = wall.get("scaled_jacobian", {}).get("min")
    return {
        "cells": int(len(hexes)), "nodes": int(len(points)), "columns": int(n), "layers": levels,
        "layers_asked": layers, "columns_layer_major": layer_major,
        "inverted": int(np.sum(sj <= 0)), "degenerate": int(np.sum((sj > 0) & (sj < DEGENERATE_SJ))),
        "overlapping": wall.get("overlapping_cells"),
        "min_sj": float(sj.min()), "share_sj_ge_0.5": float(np.mean(sj >= GOOD_SJ)),
        "min_sj_with_centre": float(scaled_jacobian(points, hexes, centre=True).min()),
        "tool_min_sj": tool_sj,
        "sj_agrees_with_tool": None if tool_sj is None else bool(abs(tool_sj - sj.min()) <= 1e-6),
        "outer_rms": float(np.sqrt(np.mean(outer_dist ** 2))), "outer_p99": float(np.quantile(outer_dist, 0.99)),
        "outer_max": float(outer_dist.max()),
        "share_within_allowed": float(np.mean(within)),
        "share_within_d": float(np.mean(np.abs(inner_dist / d - 1.0) <= ALLOWED_TOLERANCE)),
        "share_allowed_below_d": float(np.mean(allowed < d)), "allowed_nonpositive": int(np.sum(allowed <= 0)),
        "rays_leaving_through_cut": int(np.sum(~np.isfinite(width))),
        "share_inner_inward": float(np.mean(inward)),
        "thickness_mean": float(inner_dist.mean()), "thickness_min": float(inner_dist.min()),
        "tool_valid": report.get("valid"), "tool_path": report.get("path", {}).get("used"),
        "tool_share_within_target": wall.get("thickness_vs_target", {}).get("share_within_10pct"),
        "tool_inverted": wall.get("inverted_cells"), "tool_degenerate": wall.get("degenerate_cells"),
        "reference_boundary_edges": reference.boundary_edges,
    }


# ----------------------------------------------------------------------------- inputs

def read_legacy_vtk(path: Path):
    """Points and (fan-triangulated) polygons of an ASCII legacy VTK POLYDATA file."""
    tokens = path.read_bytes().split()
    upper = [t.upper() for t in tokens[:200]]
    if b"ASCII" not in upper:
        raise ValueError(f"{path}: only ASCII legacy VTK is read here")
    i = tokens.index(b"POINTS")
    n = int(tokens[i + 1])
    points = np.array(tokens[i + 3:i + 3 + 3 * n], dtype=np.float64).reshape(n, 3)
    j = tokens.index(b"POLYGONS")
    m, size = int(tokens[j + 1]), int(tokens[j + 2])
    flat = np.array(tokens[j + 3:j + 3 + size], dtype=np.int64)
    triangles, k = [], 0
    for _ in range(m):
        count = flat[k]
        poly = flat[k + 1:k + 1 + count]
        triangles += [(poly[0], poly[q], poly[q + 1]) for q in range(1, count - 1)]
        k += count + 1
    return points, np.array(triangles, dtype=np.int64)


def write_surface(path: Path, points, triangles) -> None:
    """A triangle surface, byte for byte the same on every run: ASCII legacy VTK POLYDATA (as the GCA
    files), ASCII OBJ, binary little-endian PLY, or binary STL (meshio; float32 as STL stores them)."""
    points, triangles = np.asarray(points, np.float64), np.asarray(triangles, np.int64)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    if path.suffix == ".vtk":
        lines = ["# vtk DataFile Version 3.0", "thickwall heldout benchmark input", "ASCII", "DATASET POLYDATA",
                 f"POINTS {len(points)} double"]
        lines += [f"{x:.10g} {y:.10g} {z:.10g}" for x, y, z in points]
        lines += [f"POLYGONS {len(triangles)} {4 * len(triangles)}"] + [f"3 {a} {b} {c}" for a, b, c in triangles]
        tmp.write_text("\n".join(lines) + "\n", encoding="ascii")
    elif path.suffix == ".obj":
        lines = [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in points]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles]
        tmp.write_text("\n".join(lines) + "\n", encoding="ascii")
    elif path.suffix == ".ply":
        header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\nproperty double x\n"
                  f"property double y\nproperty double z\nelement face {len(triangles)}\n"
                  "property list uchar int vertex_indices\nend_header\n").encode("ascii")
        faces = np.zeros(len(triangles), dtype=[("n", "u1"), ("v", "<i4", (3,))])
        faces["n"], faces["v"] = 3, triangles
        tmp.write_bytes(header + points.astype("<f8").tobytes() + faces.tobytes())
    elif path.suffix == ".stl":
        import meshio

        meshio.write(tmp, meshio.Mesh(points, [("triangle", triangles)]), file_format="stl", binary=True)
    else:
        raise ValueError(f"no writer for {path.suffix}")
    os.replace(tmp, path)


def mask_surface(mask: np.ndarray, affine: np.ndarray):
    """The largest piece of a 0/1 mask as marching cubes (level 0.5, unsmoothed) meets it, in world mm;
    open where the mask is cut by the image's edge over at least MIN_CUT_AREA (as thickwall reads it)."""
    from scipy import ndimage
    from skimage.measure import marching_cubes

    label, count = ndimage.label(mask > 0)
    if count == 0:
        raise ValueError("empty mask")
    piece = label == (np.argmax(np.bincount(label.ravel())[1:]) + 1)
    spacing = np.linalg.norm(affine[:3, :3], axis=0)
    padded = np.zeros(np.array(piece.shape) + 2, dtype=np.float32)
    padded[1:-1, 1:-1, 1:-1] = piece
    cuts = []
    for axis in range(3):
        face = float(np.prod(np.delete(spacing, axis)))
        for side, index in ((0, 0), (1, piece.shape[axis] - 1)):
            edge = np.take(piece, index, axis=axis)
            if np.count_nonzero(edge) * face >= MIN_CUT_AREA:    # the organ runs on: extend it by one voxel
                where = [slice(1, -1)] * 3
                where[axis] = 0 if side == 0 else -1
                padded[tuple(where)] = edge
                cuts.append((axis, side))
    verts, faces, _, _ = marching_cubes(padded, 0.5, allow_degenerate=False)
    verts -= 1.0
    centre = verts[faces].mean(axis=1)
    keep = np.ones(len(faces), bool)
    for axis, side in cuts:                                        # then cut it on the edge plane
        keep &= centre[:, axis] > -0.5 if side == 0 else centre[:, axis] < piece.shape[axis] - 0.5
    verts, faces = compact(verts, faces[keep])
    return verts @ affine[:3, :3].T + affine[:3, 3], faces, cuts


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    files = sorted(path.glob("*.nii.gz")) if path.is_dir() else [path]
    for f in files:
        digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


@dataclass
class Case:
    name: str
    set: str
    kind: str                      # surface, cloud or volume: which outer-side target applies
    what: str
    input: str                     # a file under the inputs folder, or an absolute path
    options: list
    d: float
    layers: int
    make: Callable = field(repr=False)   # (case, inputs folder) -> truth description; writes input and truth

    def input_path(self, inputs: Path) -> Path:
        return Path(self.input) if os.path.isabs(self.input) else inputs / self.input

    def command(self, inputs: Path, method: str, out: Path) -> list:
        return [sys.executable, "-m", "thickwall", "build", str(self.input_path(inputs)), *self.options,
                "-t", f"{self.d:g}", "-l", str(self.layers), "--method", method, "--export", "vtu,inp",
                "--no-report", "-o", str(out), "--overwrite"]


def save_truth(inputs: Path, case: Case, points, triangles, note: str) -> str:
    (inputs / "truth").mkdir(parents=True, exist_ok=True)
    np.savez_compressed(inputs / "truth" / f"{case.name}.npz", points=np.asarray(points, np.float64),
                        triangles=np.asarray(triangles, np.int64), note=note)
    return note


def scaled(name: str, scale=COLON):
    points, triangles = read_legacy_vtk(DATA / name)
    return points * np.asarray(scale), triangles


def shared_file(name: str, scale=COLON, largest: bool = False):
    """The shared file itself as input; the judge's surface is its triangles, scaled (the outer piece)."""
    def make(case, inputs):
        points, triangles = scaled(name, scale)
        if largest:
            points, triangles = outer_piece(points, triangles)
        return save_truth(inputs, case, points, triangles, f"{name} x {scale}" + (", outer piece" if largest else ""))
    return make


def warped(source: Callable, seed: int):
    """``corpus.moved_and_warped(source(), seed)`` written to the case's file; the judge's surface is it."""
    def make(case, inputs):
        from thickwall.mesh import TriangleSurface
        from thickwall.phantoms import corpus

        points, triangles, note = source()
        surface = corpus.moved_and_warped(TriangleSurface(points, triangles), seed)
        write_surface(inputs / case.input, surface.points, surface.triangles)
        return save_truth(inputs, case, surface.points, surface.triangles, f"moved_and_warped({note}, {seed})")
    return make


def warped_cloud(source: Callable, seed: int):
    """40K points (0.3 mm noise, no outliers, seed ``seed``) on ``corpus.moved_and_warped(source(),
    seed)``; the judge's surface is the warped surface (open where the source is cut)."""
    def make(case, inputs):
        from thickwall import phantoms
        from thickwall.mesh import TriangleSurface
        from thickwall.phantoms import corpus

        points, triangles, note = source()
        surface = corpus.moved_and_warped(TriangleSurface(points, triangles), seed)
        cloud = phantoms.sample_cloud(surface, n_points=40_000, noise=0.3, outliers=0.0, seed=seed)
        tmp = inputs / f".{case.input}.tmp.xyz"
        np.savetxt(tmp, cloud.points, fmt="%.6f")
        os.replace(tmp, inputs / case.input)
        return save_truth(inputs, case, surface.points, surface.triangles, f"moved_and_warped({note}, {seed}), "
                          "as 40K points")
    return make


def shared_source(name):
    return lambda: (*scaled(name), f"{name} x {COLON}")


def corpus_source(name, cut_ends=None):
    def source():
        from thickwall.phantoms import corpus

        surface = corpus.CORPUS[name]().truth if cut_ends is None else corpus.cut(name, cut_ends)
        return surface.points, surface.triangles, (f"corpus.CORPUS[{name!r}]().truth" if cut_ends is None
                                                   else f"corpus.cut({name!r}, {cut_ends})")
    return source


def rectum_cloud(case, inputs):
    """40K points area-weighted on the scaled rectum, 0.3 mm Gaussian noise, no outliers, seed CLOUD_SEED."""
    from thickwall import phantoms
    from thickwall.mesh import TriangleSurface

    points, triangles = scaled("rectum_sigmoid_open.vtk")
    cloud = phantoms.sample_cloud(TriangleSurface(points, triangles), n_points=40_000, noise=0.3, outliers=0.0,
                                  seed=CLOUD_SEED)
    tmp = inputs / f".{case.input}.tmp.xyz"
    np.savetxt(tmp, cloud.points, fmt="%.6f")
    os.replace(tmp, inputs / case.input)
    return save_truth(inputs, case, points, triangles, "rectum_sigmoid_open.vtk x (0.8, 0.8, 1), open")


def capped_rectum():
    """The scaled rectum with its cut end (planar, one loop) closed by a flat fan: label_volume fills a
    column by the parity of its crossings, which an open surface breaks."""
    points, triangles = scaled("rectum_sigmoid_open.vtk")
    capped_points, capped = fan_cap(points, triangles)
    cap = capped[len(triangles):]
    loop = capped_points[np.unique(cap[:, :2])]
    plane = np.linalg.svd(loop - loop.mean(axis=0))[2][2]        # the loop's plane (planar to 0.02 mm)
    a, b, c = (capped_points[cap[:, k]] for k in range(3))
    side = np.cross(b - a, c - a) @ plane
    if not (np.all(side > 0) or np.all(side < 0)):
        raise RuntimeError("the rectum's cut loop is not star-shaped about its centroid: a fan cap would fold")
    return capped_points, capped


def rectum_volume(voxel: float):
    def make(case, inputs):
        import nibabel as nib

        from thickwall.mesh import TriangleSurface
        from thickwall.phantoms import corpus

        points, triangles = capped_rectum()
        volume, affine = corpus.label_volume(TriangleSurface(points, triangles), voxel)
        image = nib.Nifti1Image(volume, affine)
        image.header.set_xyzt_units("mm")
        nib.save(image, inputs / case.input)
        return save_truth(inputs, case, points, triangles,
                          f"rectum_sigmoid_open.vtk x (0.8, 0.8, 1), cut end fan-capped (closed); {voxel:g} mm voxels")
    return make


def mask_reference(path: Path, label=1):
    """A real mask has no truth: the judge's surface is the mask's own (see mask_surface)."""
    def make(case, inputs):
        import nibabel as nib

        image = nib.load(path)
        data = np.asarray(image.dataobj)
        points, triangles, cuts = mask_surface(data == label, np.asarray(image.affine, float))
        return save_truth(inputs, case, points, triangles,
                          f"marching cubes (0.5) of {path.name} == {label}, largest piece, open at edge cuts {cuts}")
    return make


def phantom_rectum(case, inputs):
    """``thickwall phantom rectum -o rectum.xyz`` as the README runs it, and its true surface."""
    import meshio

    truth = inputs / "truth" / f"{case.name}_truth.vtu"
    truth.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "thickwall", "phantom", "rectum", "-o", str(inputs / case.input),
                    "--truth", str(truth), "-q"], check=True, env=child_env())
    mesh = meshio.read(truth)
    return save_truth(inputs, case, mesh.points, mesh.cells_dict["triangle"], "phantoms.rectum().truth")


def warped_set(name: str, seed: int) -> list:
    """A held-out set of eight warps with seeds ``seed`` .. ``seed + 3``: the three colons, the
    rectum and four corpus shapes (the second set's sources, each with its seed's new warp)."""
    s = lambda k: seed + k  # noqa: E731
    return [
        Case(f"w{s(0)}_segment", name, "surface", f"colon segment, moved and warped (seed {s(0)})",
             f"colon_segment_w{s(0)}.vtk", [], 2.5, 2, warped(shared_source("colon_segment_open.vtk"), s(0))),
        Case(f"w{s(1)}_splenic", name, "surface", f"splenic flexure, moved and warped (seed {s(1)})",
             f"colon_splenic_w{s(1)}.vtk", [], 2.5, 2, warped(shared_source("colon_splenic_flexure_open.vtk"), s(1))),
        Case(f"w{s(2)}_descending", name, "surface", f"descending colon, moved and warped (seed {s(2)})",
             f"colon_descending_w{s(2)}.vtk", [], 2.5, 2, warped(shared_source("colon_descending_open.vtk"), s(2))),
        Case(f"w{s(0)}_rectum", name, "surface", f"the rectum, moved and warped (seed {s(0)})",
             f"rectum_w{s(0)}.stl", [], 4.0, 2, warped(shared_source("rectum_sigmoid_open.vtk"), s(0))),
        Case(f"w{s(0)}_s_rectum", name, "surface", f"corpus S-rectum (closed), moved and warped (seed {s(0)})",
             f"s_rectum_w{s(0)}.ply", [], 5.5, 3, warped(corpus_source("s_rectum"), s(0))),
        Case(f"w{s(1)}_haustral_cut", name, "surface", f"corpus haustral tube cut at both ends, warped (seed {s(1)})",
             f"haustral_cut2_w{s(1)}.obj", [], 2.5, 2, warped(corpus_source("haustral_tube", 2), s(1))),
        Case(f"w{s(2)}_winding", name, "surface", f"corpus winding tube (closed), moved and warped (seed {s(2)})",
             f"winding_w{s(2)}.ply", [], 2.5, 2, warped(corpus_source("winding_tube"), s(2))),
        Case(f"w{s(3)}_tapered_cut", name, "surface", f"corpus tapered tube cut at both ends, warped (seed {s(3)})",
             f"tapered_cut2_w{s(3)}.obj", [], 2.5, 2, warped(corpus_source("tapered_tube", 2), s(3))),
    ]


def cut_cloud_set(name: str, seed: int) -> list:
    """A held-out set of five clouds of cut organs with seeds ``seed`` .. ``seed + 4``: the fifth
    set's sources (two real colons, three corpus shapes cut at one or both ends), each with its
    seed's new warp, as 40K points with 0.3 mm noise."""
    s = lambda k: seed + k  # noqa: E731
    return [
        Case(f"w{s(0)}_segment_cloud", name, "cloud", f"colon segment (one cut end), warped (seed {s(0)}), 40K points",
             f"colon_segment_w{s(0)}.xyz", [], 2.5, 2, warped_cloud(shared_source("colon_segment_open.vtk"), s(0))),
        Case(f"w{s(1)}_descending_cloud", name, "cloud", f"descending colon (cut), warped (seed {s(1)}), 40K points",
             f"colon_descending_w{s(1)}.xyz", [], 2.5, 2,
             warped_cloud(shared_source("colon_descending_open.vtk"), s(1))),
        Case(f"w{s(2)}_haustral_cut_cloud", name, "cloud", f"corpus haustral tube cut at both ends, warped (seed "
             f"{s(2)}), 40K points", f"haustral_cut2_w{s(2)}.xyz", [], 2.5, 2,
             warped_cloud(corpus_source("haustral_tube", 2), s(2))),
        Case(f"w{s(3)}_tapered_cut1_cloud", name, "cloud", f"corpus tapered tube cut at one end, warped (seed "
             f"{s(3)}), 40K points", f"tapered_cut1_w{s(3)}.xyz", [], 2.5, 2,
             warped_cloud(corpus_source("tapered_tube", 1), s(3))),
        Case(f"w{s(4)}_s_rectum_cut1_cloud", name, "cloud", f"corpus S-rectum cut at one end, warped (seed {s(4)}), "
             "40K points", f"s_rectum_cut1_w{s(4)}.xyz", [], 5.5, 3, warped_cloud(corpus_source("s_rectum", 1), s(4))),
    ]


def cases() -> dict:
    """Every case of both sets, by name."""
    ts = DATA / "abdomen_totalsegmentator"
    listed = [
        # held out: never used in development
        Case("rectum", "heldout", "surface", "real CT rectum and sigmoid, closed at the anus, cut at one end",
             str(DATA / "rectum_sigmoid_open.vtk"), ["--scale", "0.8,0.8,1"], 5.5, 3,
             shared_file("rectum_sigmoid_open.vtk")),
        Case("rectum_cloud", "heldout", "cloud", "the rectum as 40K points (0.3 mm noise, seed 11)",
             "rectum_cloud.xyz", [], 5.5, 3, rectum_cloud),
        Case("rectum_vox08", "heldout", "volume", "the rectum (cut end capped) as a 0.8 mm label volume",
             "rectum_0.8mm.nii.gz", ["--label", "1"], 5.5, 3, rectum_volume(0.8)),
        Case("rectum_vox3", "heldout", "volume", "the rectum (cut end capped) as a 3 mm label volume",
             "rectum_3mm.nii.gz", ["--label", "1"], 5.5, 3, rectum_volume(3.0)),
        Case("w11_segment", "heldout", "surface", "colon segment, moved and warped (seed 11)",
             "colon_segment_w11.vtk", [], 2.5, 2, warped(shared_source("colon_segment_open.vtk"), 11)),
        Case("w12_splenic", "heldout", "surface", "splenic flexure, moved and warped (seed 12)",
             "colon_splenic_w12.vtk", [], 2.5, 2, warped(shared_source("colon_splenic_flexure_open.vtk"), 12)),
        Case("w13_descending", "heldout", "surface", "descending colon, moved and warped (seed 13)",
             "colon_descending_w13.vtk", [], 2.5, 2, warped(shared_source("colon_descending_open.vtk"), 13)),
        Case("w11_rectum", "heldout", "surface", "the rectum, moved and warped (seed 11)",
             "rectum_w11.stl", [], 4.0, 2, warped(shared_source("rectum_sigmoid_open.vtk"), 11)),
        Case("atlas_sigmoid", "heldout", "surface", "body-atlas sigmoid, outer of two nested tubes",
             str(DATA / "sigmoid_outer_and_lumen_atlas.vtk"), ["--largest"], 2.0, 2,
             shared_file("sigmoid_outer_and_lumen_atlas.vtk", (1.0, 1.0, 1.0), largest=True)),
        Case("atlas_descending", "heldout", "surface", "body-atlas descending colon, outer of two nested tubes",
             str(DATA / "descending_outer_and_lumen_atlas.vtk"), ["--largest"], 2.0, 2,
             shared_file("descending_outer_and_lumen_atlas.vtk", (1.0, 1.0, 1.0), largest=True)),
        Case("ts_colon", "heldout", "volume", "TotalSegmentator folder, colon (3 mm, cut by the image)",
             str(ts), ["--label", "colon", "--largest"], 2.5, 2, mask_reference(ts / "colon.nii.gz")),
        Case("ts_small_bowel", "heldout", "volume", "TotalSegmentator folder, small bowel (3 mm)",
             str(ts), ["--label", "small_bowel", "--largest"], 2.0, 2, mask_reference(ts / "small_bowel.nii.gz")),
        Case("w21_s_rectum", "heldout", "surface", "corpus S-rectum (closed), moved and warped (seed 21)",
             "s_rectum_w21.ply", [], 5.5, 3, warped(corpus_source("s_rectum"), 21)),
        Case("w21_haustral_cut", "heldout", "surface", "corpus haustral tube cut at both ends, warped (seed 21)",
             "haustral_cut2_w21.obj", [], 2.5, 2, warped(corpus_source("haustral_tube", 2), 21)),
        # held out, second set (2026-12-23): new warps with seeds 31-34, never built before its run
        *warped_set("heldout2", 31),
        # held out, third set (2026-12-23, written before any build of it): new warps with seeds 41-44
        *warped_set("heldout3", 41),
        # held out, fourth set (2026-12-24, written before any build of it, after the wall's
        # thinning where it folds): new warps with seeds 51-54
        *warped_set("heldout4", 51),
        # held out, fifth set (2026-12-24, written before any build of it, with the trimmed
        # reconstruction of a cloud's cut ends): clouds of cut organs, new warps with seeds 61-64
        Case("w61_segment_cloud", "heldout5", "cloud", "colon segment (one cut end), warped (seed 61), 40K points",
             "colon_segment_w61.xyz", [], 2.5, 2, warped_cloud(shared_source("colon_segment_open.vtk"), 61)),
        Case("w62_descending_cloud", "heldout5", "cloud", "descending colon (cut), warped (seed 62), 40K points",
             "colon_descending_w62.xyz", [], 2.5, 2, warped_cloud(shared_source("colon_descending_open.vtk"), 62)),
        Case("w63_haustral_cut_cloud", "heldout5", "cloud", "corpus haustral tube cut at both ends, warped (seed 63), "
             "40K points", "haustral_cut2_w63.xyz", [], 2.5, 2, warped_cloud(corpus_source("haustral_tube", 2), 63)),
        Case("w64_tapered_cut1_cloud", "heldout5", "cloud", "corpus tapered tube cut at one end, warped (seed 64), "
             "40K points", "tapered_cut1_w64.xyz", [], 2.5, 2, warped_cloud(corpus_source("tapered_tube", 1), 64)),
        Case("w61_s_rectum_cut1_cloud", "heldout5", "cloud", "corpus S-rectum cut at one end, warped (seed 61), "
             "40K points", "s_rectum_cut1_w61.xyz", [], 5.5, 3, warped_cloud(corpus_source("s_rectum", 1), 61)),
        # held out, sixth set (2026-12-24, written before any build of it, with the thinning judged
        # piece by piece): new warps with seeds 71-74
        *warped_set("heldout6", 71),
        # held out, seventh set (2026-12-24, written before any build of it, to judge build's
        # retries made cheapest first against the order before): new warps with seeds 81-84
        *warped_set("heldout7", 81),
        # held out, eighth set (2026-12-24, written before any build of it, to judge whether a
        # valid geometric wall on target is worth finer quads for a low cell alone): seeds 91-94
        *warped_set("heldout8", 91),
        # held out, ninth set (2026-12-24, written before any build of it, to judge the cut clouds'
        # normals oriented along the sheet): the fifth set's clouds of cut organs, seeds 101-105
        *cut_cloud_set("heldout9", 101),
        # held out, tenth set (2026-12-24, written before any build of it, to judge the cut
        # clouds' reconstruction decimated before it is remeshed): the same sources, seeds 111-115
        *cut_cloud_set("heldout10", 111),
        # held out, eleventh set (2026-12-25, written before any build of it, to judge the cut
        # clouds' reconstruction with its rims smoothed before it is remeshed): seeds 121-125
        *cut_cloud_set("heldout11", 121),
        # held out, twelfth set (2026-12-25, written before any build of it, to judge a closed
        # spline's cap over a cloud's cut end as a reason to remesh): seeds 131-135
        *cut_cloud_set("heldout12", 131),
        # held out, thirteenth set (2026-12-25, written before any build of it, to judge the
        # remesher's corner optimiser kept from shortening edges): the cut clouds' sources with
        # seeds 141-145 and the warped surfaces' sources with seeds 151-154
        *cut_cloud_set("heldout13", 141),
        *warped_set("heldout13", 151),
        # held out, fourteenth set (2026-12-25, written before any build of it, to judge the
        # change since 647bcfc as it stands, at the review): seeds 161-165 and 171-174
        *cut_cloud_set("heldout14", 161),
        *warped_set("heldout14", 171),
        # held out, fifteenth set (2026-12-25, written before any build of it, to judge a cut
        # cloud walled on the remesh path first, its closed spline's cap last): seeds 181-185 and 191-194
        *cut_cloud_set("heldout15", 181),
        *warped_set("heldout15", 191),
        # held out, sixteenth set (2026-12-25, written before any build of it, to judge the geometric
        # offset's optimisers aimed at a scaled Jacobian of 0.5, not 0.3): seeds 201-205 and 211-214
        *cut_cloud_set("heldout16", 201),
        *warped_set("heldout16", 211),
        # held out, seventeenth set (2026-12-25, written before any build of it, to judge the one-node
        # optimisers aimed at 0.5 with the patch untangler kept at 0.3): seeds 221-225 and 231-234
        *cut_cloud_set("heldout17", 221),
        *warped_set("heldout17", 231),
        # held out, eighteenth set (2026-12-25, written before any build of it, to judge the change
        # since 0fb29d2 as it stands, at the review): seeds 241-245 and 251-254
        *cut_cloud_set("heldout18", 241),
        *warped_set("heldout18", 251),
        # held out, nineteenth set (2026-12-25, written before any build of it, to judge the
        # optimisers run again after the patch untangler): seeds 261-265 and 271-274
        *cut_cloud_set("heldout19", 261),
        *warped_set("heldout19", 271),
        # held out, twentieth set (2026-12-25, written before any build of it, to judge a
        # reconstruction's handles closed by a second decimation): seeds 281-285 and 291-294
        *cut_cloud_set("heldout20", 281),
        *warped_set("heldout20", 291),
        # held out, twenty-first set (2026-12-25, written before any build of it, to judge the
        # change since d76c6ef as it stands, at the review): seeds 301-305 and 311-314
        *cut_cloud_set("heldout21", 301),
        *warped_set("heldout21", 311),
        # held out, twenty-second set (2026-12-25, written before any build of it, to judge a fan
        # of inverted columns re-placed by its ring's affine map): seeds 321-325 and 331-334
        *cut_cloud_set("heldout22", 321),
        *warped_set("heldout22", 331),
        # held out, twenty-third set (2026-12-25, written before any build of it, to judge rim
        # quads trimmed where a corner alone bounds its cell under 0.2): seeds 341-345 and 351-354
        *cut_cloud_set("heldout23", 341),
        *warped_set("heldout23", 351),
        # held out, twenty-fourth set (2026-12-25, written before any build of it, to judge the
        # geometric offset's optimisers aimed at 0.6): seeds 361-365 and 371-374
        *cut_cloud_set("heldout24", 361),
        *warped_set("heldout24", 371),
        # held out, twenty-fifth set (2026-12-25, written before any build of it, to judge the
        # isotropic remesh in passes that at most double their edge): seeds 381-385 and 391-394
        *cut_cloud_set("heldout25", 381),
        *warped_set("heldout25", 391),
        # held out, twenty-sixth set (2026-12-25, written before any build of it, to judge a remesh
        # left with slivers done again in passes that at most double their edge): seeds 401-405 and 411-414
        *cut_cloud_set("heldout26", 401),
        *warped_set("heldout26", 411),
        # held out, twenty-seventh set (2026-12-25, written before any build of it, to judge the code
        # at its review of the change since f35134f): seeds 421-425 and 431-434
        *cut_cloud_set("heldout27", 421),
        *warped_set("heldout27", 431),
        # held out, twenty-eighth set (2026-12-25, written before any build of it, to judge the code
        # with the harmonic field solved on one BLAS thread, the wall then the same whatever the threads):
        # seeds 441-445 and 451-454
        *cut_cloud_set("heldout28", 441),
        *warped_set("heldout28", 451),
        # held out, twenty-ninth set (2026-12-25, written before any build of it, to judge the code with its
        # compiled kernels on every core, the walls the same as on one): seeds 461-465 and 471-474
        *cut_cloud_set("heldout29", 461),
        *warped_set("heldout29", 471),
        # held out, thirtieth set (2026-12-25, written before any build of it, to judge the code at its review
        # of the change since ea9e48e): seeds 481-485 and 491-494
        *cut_cloud_set("heldout30", 481),
        *warped_set("heldout30", 491),
        # development: the README's commands
        Case("bladder", "dev", "volume", "real CT bladder mask (3 mm), README", str(DATA / "bladder_ct_mask.nii.gz"),
             ["--label", "1"], 3.5, 2, mask_reference(DATA / "bladder_ct_mask.nii.gz")),
        Case("splenic", "dev", "surface", "splenic flexure, README", str(DATA / "colon_splenic_flexure_open.vtk"),
             ["--scale", "0.8,0.8,1"], 2.5, 2, shared_file("colon_splenic_flexure_open.vtk")),
        Case("descending", "dev", "surface", "descending colon, README", str(DATA / "colon_descending_open.vtk"),
             ["--scale", "0.8,0.8,1"], 2.5, 2, shared_file("colon_descending_open.vtk")),
        Case("segment", "dev", "surface", "colon segment, README", str(DATA / "colon_segment_open.vtk"),
             ["--scale", "0.8,0.8,1"], 2.5, 2, shared_file("colon_segment_open.vtk")),
        Case("rectum_phantom", "dev", "cloud", "thickwall phantom rectum (40K points), README", "rectum.xyz",
             [], 5.5, 3, phantom_rectum),
        Case("w0_s_rectum", "dev", "surface", "corpus S-rectum (closed), moved and warped (seed 0)",
             "s_rectum_w0.stl", [], 5.5, 3, warped(corpus_source("s_rectum"), 0)),
        # development clouds of cut organs (seeds 5-7, never in a held-out set), for the trimmed
        # reconstruction's rim: what is tuned on them is then judged on the fifth held-out set
        Case("w5_haustral_cut_cloud", "dev", "cloud", "corpus haustral tube cut at both ends, warped (seed 5), "
             "40K points", "haustral_cut2_w5.xyz", [], 2.5, 2, warped_cloud(corpus_source("haustral_tube", 2), 5)),
        Case("w6_s_rectum_cut1_cloud", "dev", "cloud", "corpus S-rectum cut at one end, warped (seed 6), 40K points",
             "s_rectum_cut1_w6.xyz", [], 5.5, 3, warped_cloud(corpus_source("s_rectum", 1), 6)),
        Case("w7_tapered_cut2_cloud", "dev", "cloud", "corpus tapered tube cut at both ends, warped (seed 7), "
             "40K points", "tapered_cut2_w7.xyz", [], 2.5, 2, warped_cloud(corpus_source("tapered_tube", 2), 7)),
    ]
    return {case.name: case for case in listed}


# ----------------------------------------------------------------------------- running

SOURCE = ROOT / "src"


def child_env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in [str(SOURCE), os.environ.get("PYTHONPATH", "")] if p))


def run_child(command: list, log: Path, timeout: float) -> dict:
    """One process: exit code, wall and CPU seconds, peak RSS (os.wait4 of this pid)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    killed = threading.Event()
    with open(log, "w") as stream:
        start = time.perf_counter()
        process = subprocess.Popen(command, stdout=stream, stderr=subprocess.STDOUT, env=child_env())

        def kill():
            killed.set()
            process.kill()
        timer = threading.Timer(timeout, kill)
        timer.start()
        try:
            _, status, usage = os.wait4(process.pid, 0)
        finally:
            timer.cancel()
        seconds = time.perf_counter() - start
        process.returncode = os.waitstatus_to_exitcode(status)
    tail = log.read_text(errors="replace").strip().splitlines()[-3:]
    return {"exit": process.returncode, "seconds": seconds, "cpu_seconds": usage.ru_utime + usage.ru_stime,
            "peak_gb": usage.ru_maxrss / 1024 ** 2, "timed_out": killed.is_set(), "log": str(log), "log_tail": tail}


def misses(result: dict, kind: str) -> list:
    """The targets a case misses, named."""
    first, j = result["run"], result.get("judge")
    failed = []
    if first["exit"] != 0:
        failed.append(f"exit {first['exit']}" + (" (timed out)" if first.get("timed_out") else ""))
    if first["seconds"] > MAX_SECONDS:
        failed.append("seconds")
    if first["peak_gb"] > MAX_GB:
        failed.append("memory")
    if not j or "error" in j:
        return failed + ["judge failed" if j else "no wall judged"]
    checks = [("inverted", j["inverted"] > MAX_INVERTED), ("degenerate", j["degenerate"] > MAX_DEGENERATE),
              ("overlapping", j["overlapping"] is None or j["overlapping"] > MAX_OVERLAPPING),
              ("min SJ", j["min_sj"] < MIN_SJ), ("SJ>=0.5 share", j["share_sj_ge_0.5"] < MIN_SHARE_GOOD_SJ),
              ("thickness", j["share_within_allowed"] < MIN_SHARE_ALLOWED),
              ("outer RMS", j["outer_rms"] > MAX_OUTER_RMS[kind])]
    return failed + [name for name, bad in checks if bad]


def line(case: Case, result: dict) -> str:
    run, j = result["run"], result.get("judge") or {}
    again = result.get("rerun")
    code = f"{run['exit']}" + (f"->{again['exit']} (--allow-invalid)" if again else "")
    cost = f"{run['seconds']:.1f} s {run['peak_gb']:.2f} GB"
    verdict = "meets Y" if not result["misses"] else f"meets N ({', '.join(result['misses'])})"
    if not j or "error" in j:
        return f"{case.name:17s} {case.kind:7s} exit {code:22s} {j.get('error', 'no wall')}  {cost}  {verdict}"
    return (f"{case.name:17s} {case.kind:7s} exit {code:22s} cells {j['cells']:6d} inv/deg/ovl {j['inverted']}/"
            f"{j['degenerate']}/{j['overlapping']} minSJ {j['min_sj']:.3f} SJ>=.5 {100 * j['share_sj_ge_0.5']:.1f}% "
            f"allowed+-10% {100 * j['share_within_allowed']:.1f}% outer {j['outer_rms']:.3f}/{j['outer_p99']:.2f} mm "
            f"{cost}  {verdict}")


def table(rows: list, reference_s: float | None) -> str:
    head = ("| case | input | exit | cells | inv / deg / ovl | min SJ | SJ >= 0.5 | within 10 % of allowed | "
            "outer RMS / p99 (mm) | s (x ref) | GB | meets |")
    out = [head, "|" + "---|" * 12]
    for case, r in rows:
        run, j = r["run"], r.get("judge") or {}
        code = f"{run['exit']}" + (f" -> {r['rerun']['exit']}" if r.get("rerun") else "")
        reference = r.get("reference_workload_s", reference_s)    # the one timed in the run that built it
        ratio = f" ({run['seconds'] / reference:.1f}x)" if reference else ""
        verdict = "Y" if not r["misses"] else "N: " + ", ".join(r["misses"])
        if j and "error" not in j:
            cells = [f"{j['cells']:,}", f"{j['inverted']} / {j['degenerate']} / {j['overlapping']}",
                     f"{j['min_sj']:.3f}", f"{100 * j['share_sj_ge_0.5']:.1f} %",
                     f"{100 * j['share_within_allowed']:.1f} %", f"{j['outer_rms']:.3f} / {j['outer_p99']:.2f}"]
        else:
            cells = ["-"] * 6
        out.append(f"| {case.name} | {case.kind} | {code} | " + " | ".join(cells)
                   + f" | {run['seconds']:.1f}{ratio} | {run['peak_gb']:.2f} | {verdict} |")
    return "\n".join(out)


def machine(reference: bool) -> dict:
    info = {"utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
            "nproc": os.cpu_count(),
            "cpus_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
            "load_average_start": os.getloadavg(), "python": platform.python_version(), "numpy": np.__version__,
            "source": str(SOURCE)}
    try:
        model = [x for x in Path("/proc/cpuinfo").read_text().splitlines() if x.startswith("model name")]
        info["cpu"] = model[0].split(":", 1)[1].strip() if model else platform.processor()
    except OSError:
        info["cpu"] = platform.processor()
    def git(*words):
        return subprocess.run(["git", "-C", str(SOURCE), *words], capture_output=True, text=True).stdout.strip()
    try:
        info.update(commit=git("rev-parse", "--short", "HEAD"), branch=git("rev-parse", "--abbrev-ref", "HEAD"),
                    dirty=bool(git("status", "--porcelain", "--", ".")))
    except OSError:
        pass
    if reference:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from e2e import reference_workload

        info["reference_workload_s"] = reference_workload()
    return info


def make_inputs(selected: list, inputs: Path, regenerate: bool) -> dict:
    """Write each case's input and the judge's surface (once; again with ``regenerate``)."""
    inputs.mkdir(parents=True, exist_ok=True)
    manifest_path = inputs / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    for case in selected:
        path, truth = case.input_path(inputs), inputs / "truth" / f"{case.name}.npz"
        if regenerate or not truth.exists() or not path.exists() or case.name not in manifest:
            start = time.perf_counter()
            note = case.make(case, inputs)
            manifest[case.name] = {"input": str(path), "sha256_16": sha256(path), "truth": note,
                                   "seconds": round(time.perf_counter() - start, 1)}
            manifest_path.write_text(json.dumps(manifest, indent=1))
    return manifest


def check_inputs(selected: list, inputs: Path, manifest: dict) -> None:
    """Read every input as ``build`` will (thickwall.io.read with the case's label, scale, largest)."""
    from thickwall import io

    for case in selected:
        opts = case.options
        label = opts[opts.index("--label") + 1] if "--label" in opts else None
        scale = opts[opts.index("--scale") + 1] if "--scale" in opts else None
        data = io.read(case.input_path(inputs), label=label, largest=True, scale=scale)
        truth = np.load(inputs / "truth" / f"{case.name}.npz")
        points = getattr(data, "points")
        faces = len(getattr(data, "triangles", []))
        if case.kind == "surface":         # the file as read is the judge's surface (STL: to float32)
            from scipy.spatial import cKDTree

            gap = cKDTree(points).query(truth["points"])[0].max()
            faces = f"{faces:7d} triangles (the judge's vertices within {gap:.1e} mm of them)"
        else:
            faces = f"{faces:7d} triangles"
        print(f"{case.name:17s} {type(data).__name__:15s} {len(points):7d} points {faces}  "
              f"judge's surface {len(truth['points'])} points {len(truth['triangles'])} triangles, "
              f"{len(boundary_edges(truth['triangles']))} boundary edges  sha {manifest[case.name]['sha256_16']}  "
              f"{case.input_path(inputs)}", flush=True)


def parse(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=("heldout", "heldout2", "heldout3", "heldout4", "heldout5", "heldout6", "heldout7",
                                          "heldout8", "heldout9", "heldout10", "heldout11", "heldout12",
                                          "heldout13", "heldout14", "heldout15", "heldout16", "heldout17", "heldout18",
                                          "heldout19", "heldout20", "heldout21", "heldout22", "heldout23", "heldout24",
                                          "heldout25", "heldout26",
                                          "heldout27", "heldout28", "heldout29", "heldout30", "dev"),
                        default="heldout")
    parser.add_argument("--method", default="geometric",
                        help="offset method passed to build's --method (default geometric, build's default)")
    parser.add_argument("--cases", default=None, help="comma-separated case names of the set (default: all)")
    parser.add_argument("--work", default="/tmp/thickwall-heldout", help="inputs, walls and logs go here")
    parser.add_argument("--json", default=None, help="results file (default WORK/results-SET-METHOD.json)")
    parser.add_argument("--src", default=None, help="the thickwall source folder to run (default this checkout's src)")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    parser.add_argument("--inputs-only", action="store_true", help="write (and read back) the inputs, build nothing")
    parser.add_argument("--regenerate", action="store_true", help="write the inputs again even if present")
    parser.add_argument("--judge-only", action="store_true", help="judge the walls of an earlier run again")
    parser.add_argument("--no-warmup", action="store_true", help="skip the untimed warm-up builds (numba's cache)")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds before a build is killed")
    args = parser.parse_args(argv)
    every = cases()
    members = [c for c in every.values() if c.set == args.set]
    if args.cases:
        names = [n.strip() for n in args.cases.split(",") if n.strip()]
        unknown = [n for n in names if n not in {c.name for c in members}]
        if unknown:
            parser.error(f"no {args.set} case {', '.join(unknown)}; choose from {', '.join(c.name for c in members)}")
        members = [every[n] for n in names]
    return args, members


def log_heldout_run(work: Path, info: dict) -> None:
    """Append this run to WORK/heldout_runs.json; say so if the held-out set was run here before."""
    path = work / "heldout_runs.json"
    earlier = json.loads(path.read_text()) if path.exists() else []
    if earlier:
        runs = ", ".join(f"{e['utc']} {e.get('commit')} {e['method']}" for e in earlier)
        print(f"# NOTE: the held-out set was run {len(earlier)} time(s) before here ({runs}); "
              f"report this as run {len(earlier) + 1}", flush=True)
    earlier.append({k: info.get(k) for k in ("utc", "commit", "branch", "dirty", "method", "cases")})
    path.write_text(json.dumps(earlier, indent=1))


def run_case(case: Case, args, work: Path, info: dict, manifest: dict) -> dict:
    """Build one case (again with --allow-invalid after a refusal), judge its wall, keep the record."""
    inputs, logs = work / "inputs", work / "logs" / args.method
    out, record = work / "out" / args.method / case.name, work / "runs" / args.method / f"{case.name}.json"
    if args.judge_only:
        if not record.exists():
            raise SystemExit(f"--judge-only: no earlier run of {case.name} in {record.parent}")
        result = json.loads(record.read_text())
    else:
        result = {"case": case.name, "command": case.command(inputs, args.method, out),
                  "reference_workload_s": info["reference_workload_s"]}
        result["run"] = run_child(result["command"], logs / f"{case.name}.log", args.timeout)
        if result["run"]["exit"] == 3:
            result["rerun"] = run_child(result["command"] + ["--allow-invalid"],
                                        logs / f"{case.name}.allow-invalid.log", args.timeout)
    result["judge"] = None
    if (result.get("rerun") or result["run"])["exit"] == 0 and (out / "wall.vtu").exists():
        try:
            truth = np.load(inputs / "truth" / f"{case.name}.npz")
            result["judge"] = judge(out, Reference(truth["points"], truth["triangles"]), case.d, case.layers)
        except Exception as error:  # a judge failure is reported, not fatal
            result["judge"] = {"error": f"judge failed: {type(error).__name__}: {error}"}
    result.update(kind=case.kind, input=str(case.input_path(inputs)), d=case.d, layers=case.layers,
                  input_sha256_16=manifest[case.name]["sha256_16"], truth=manifest[case.name]["truth"])
    result["misses"] = misses(result, case.kind)
    record.parent.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(result, indent=1))
    return result


def main(argv=None) -> int:
    global SOURCE
    args, members = parse(argv)
    if args.src:
        SOURCE = Path(args.src).resolve()
    sys.path.insert(0, str(SOURCE))
    work = Path(args.work)
    inputs = work / "inputs"
    if args.list:
        for c in members:
            print(f"{c.name:17s} {c.set:7s} {c.kind:7s} -t {c.d:<3g} -l {c.layers} {' '.join(c.options):32s} "
                  f"{c.input_path(inputs)}  ({c.what})")
        return 0
    manifest = make_inputs(members, inputs, args.regenerate)
    if args.inputs_only:
        check_inputs(members, inputs, manifest)
        return 0

    info = machine(reference=True)
    info.update(set=args.set, method=args.method, cases=[c.name for c in members])
    load = info["load_average_start"]
    print(f"# thickwall {info.get('commit')} ({info.get('branch')}{', dirty' if info.get('dirty') else ''}) from "
          f"{SOURCE}; --method {args.method}; {info['utc']} UTC; nproc {info['nproc']}; load average "
          f"{load[0]:.2f}; reference workload {info['reference_workload_s']:.2f} s", flush=True)
    if args.set.startswith("heldout") and not args.judge_only:
        log_heldout_run(work, info)
    if not args.judge_only and not args.no_warmup:
        info["warmup"] = warmup(work, args.method, args.timeout)
        print(f"# warm-up builds (untimed, not judged): {info['warmup']}", flush=True)
    rows = []
    for case in members:
        result = run_case(case, args, work, info, manifest)
        j = result.get("judge") or {}
        if j.get("sj_agrees_with_tool") is False:
            print(f"# {case.name}: the judge's min SJ {j['min_sj']:.9f} is not report.json's {j['tool_min_sj']:.9f}")
        print(line(case, result), flush=True)
        rows.append((case, result))
    reference_s = info["reference_workload_s"]
    info["load_average_end"] = os.getloadavg()
    print("\n" + table(rows, reference_s))
    met = sum(not r["misses"] for _, r in rows)
    print(f"\n{met} of {len(rows)} cases meet every target; machine: {info.get('cpu')}, nproc {info['nproc']}, "
          f"load average at the start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}, at the end "
          f"{info['load_average_end'][0]:.2f}; reference workload {reference_s:.2f} s")
    targets = {k: v for k, v in globals().items()
               if k.isupper() and k.startswith(("MAX_", "MIN_", "GAP", "ALLOWED", "DEGENERATE", "GOOD"))}
    out_json = Path(args.json) if args.json else work / f"results-{args.set}-{args.method}.json"
    out_json.write_text(json.dumps({"machine": info, "targets": targets, "results": [r for _, r in rows]},
                                   indent=1, default=float))
    print(f"results: {out_json}")
    return 0


def warmup(work: Path, method: str, timeout: float) -> dict:
    """Untimed builds of a sphere (surface and cloud) so numba's kernels are compiled and cached first;
    with another ``method``, the cloud by the mass-spring offset too, as build falls back to it where a
    wall misses (its kernels' first compile took 25 s of the warped rectum's build in set 15's first run)."""
    from scipy.spatial import ConvexHull

    folder = work / "inputs" / "warmup"
    folder.mkdir(parents=True, exist_ok=True)
    k = np.arange(3000) + 0.5                                  # a Fibonacci sphere of radius 15 mm
    z, phi = 1 - 2 * k / 3000, np.pi * (1 + 5 ** 0.5) * k
    points = 15.0 * np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    triangles = ConvexHull(points).simplices
    a, b, c = (points[triangles[:, i]] for i in range(3))
    flip = _dot(np.cross(b - a, c - a), a + b + c) < 0
    triangles[flip] = triangles[flip][:, [0, 2, 1]]
    surface, cloud = folder / "sphere.stl", folder / "sphere.xyz"
    if not surface.exists():
        write_surface(surface, points, triangles)
    if not cloud.exists():
        np.savetxt(cloud, points, fmt="%.6f")
    seconds = {}
    builds = [(surface, method), (cloud, method)] + ([(cloud, "mss")] if method != "mss" else [])
    for path, by in builds:
        name = f"_warmup_{path.suffix[1:]}" + ("" if by == method else f"_{by}")
        out = work / "out" / method / name
        command = [sys.executable, "-m", "thickwall", "build", str(path), "-t", "2", "-l", "2", "--method", by,
                   "--no-report", "-o", str(out), "--overwrite"]
        done = run_child(command, work / "logs" / method / f"{name}.log", timeout)
        seconds[path.name if by == method else f"{path.name} ({by})"] = {"exit": done["exit"],
                                                                         "seconds": round(done["seconds"], 1)}
    return seconds


if __name__ == "__main__":
    sys.exit(main())
