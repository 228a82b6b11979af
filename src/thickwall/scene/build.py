"""A scene: the organs of one segmentation walled together, apart, and what lies between them.

:func:`build_scene` reads each organ of one segmentation piece by piece (:func:`organ_pieces`:
every piece over a minimum size, specks dropped with a warning, each meshed as ``thickwall
build`` meshes a label: smoothed, left open where the image cuts it) and each obstacle as
``thickwall build --largest`` reads it, moves the organs' surfaces apart (:mod:`.separate`), then walls each organ by
the single-organ pipeline (:func:`thickwall.api.build`, its retries and checks included) and
measures the walls against each other (:func:`measure_walls`): the least gap between two
walls' outer sides, the wall nodes of one organ inside another organ's outer side or inside an
obstacle, and the **contact pairs**: the pairs whose outer sides come within the contact
distance, with the area of each side's faces that do.
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, InvalidWallError
from ..mesh import TriangleSurface
from ..mesh.geometry import signed_distance_finder, triangle_areas
from .separate import boxes_near, separate_surfaces

__all__ = ["Scene", "build_scene", "measure_walls", "organ_pieces", "parse_organs", "wall_folders", "DEFAULT_GAP",
           "CONTACT_MARGIN", "PIECE_SHARE", "MIN_PIECE_VOXELS"]

log = logging.getLogger(__name__)

#: Default distance kept between two organs' outer sides, and between an organ and an obstacle (mm).
DEFAULT_GAP = 1.0
#: Two outer sides closer than the gap plus this (mm) are a contact pair, by default.
CONTACT_MARGIN = 2.0
#: A piece of an organ with less than this share of its largest piece's voxels is a speck, dropped.
PIECE_SHARE = 0.05
#: ... as is one of fewer voxels than this (4 x 4 x 4: too small for a wall of layers).
MIN_PIECE_VOXELS = 64
#: An organ's or obstacle's name, which names its folder or file: letters, digits, '.', '_', '-', no leading '.'.
_FILE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
#: Names an organ may not have: the scene's own files and folders beside the organs' folders.
RESERVED_NAMES = ("obstacles", "scene.vtu", "scene.json", "scene.inp", "scene.feb", "scene.msh", "report.html")


@dataclass(frozen=True)
class Scene:
    """Walled organs, obstacles and what was measured between them.

    Attributes
    ----------
    organs : dict of str to thickwall.api.Build
        Each organ's wall, as :func:`thickwall.build` returns it.
    obstacles : dict of str to TriangleSurface
    report : dict
        ``separation`` (:func:`~thickwall.scene.separate.separate_surfaces`' report),
        ``pairs`` (:func:`measure_walls`), ``contact_pairs``, ``problems`` per organ.
    """

    organs: dict
    obstacles: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)


def parse_organs(items) -> dict[str, float]:
    """``["urinary_bladder=3.5", "rectum=5.5"]`` -> ``{"urinary_bladder": 3.5, "rectum": 5.5}``."""
    organs = {}
    for item in items or []:
        name, sep, value = str(item).partition("=")
        name = name.strip()
        try:
            thickness = float(value)
        except ValueError:
            thickness = float("nan")
        if not sep or not name or not (np.isfinite(thickness) and thickness > 0):
            raise InputError(f"--organ takes NAME=THICKNESS (a label name or number and a wall thickness in mm), "
                             f"got {item!r}")
        if not _FILE_NAME.fullmatch(name) or name.lower() in RESERVED_NAMES:
            raise InputError(f"an organ's name is its output folder: letters, digits, '.', '_' and '-', not starting "
                             f"with '.' and not {', '.join(RESERVED_NAMES)}; got {name!r}")
        if name in organs:
            raise InputError(f"the organ {name!r} is given twice")
        organs[name] = thickness
    if not organs:
        raise InputError("give at least one organ: --organ NAME=THICKNESS")
    return organs


def wall_folders(pieces: dict) -> dict[str, str]:
    """Each wall's folder in a scene's output, by its piece name: ``<organ>`` for an organ of one
    piece, ``<organ>/piece_<k>`` (largest first) for one of several, whose ``<organ>/wall.vtu``
    then holds them all. ``pieces``: organ -> its piece names, as ``Scene.report["pieces"]``."""
    return {piece: (organ if len(names) == 1 else f"{organ}/piece_{k}")
            for organ, names in pieces.items() for k, piece in enumerate(names, start=1)}


def organ_pieces(path: Path, labels: list, scale=None) -> dict[str, dict[str, TriangleSurface]]:
    """Each organ's pieces (6-connected components of its mask) as surfaces, largest first.

    A piece is kept when it has at least :data:`PIECE_SHARE` of the organ's largest piece's
    voxels and at least :data:`MIN_PIECE_VOXELS`; smaller ones (specks) are dropped with a
    warning. The largest piece keeps the organ's name, the others are ``<organ>_2``,
    ``<organ>_3`` ... Each is meshed as ``thickwall build`` meshes a label
    (:func:`thickwall.io.volumes.label_surface`: smoothed, left open where the image cuts it).
    """
    import scipy.ndimage as ndi
    from ..io.masks import read_masks
    from ..io.scale import parse_scale, scale_affine
    from ..io.volumes import label_surface
    masks, affine, names = read_masks(path, labels, "organ")
    affine = scale_affine(affine, parse_scale(scale))
    found = {}
    for label, mask, name in zip(labels, masks, names):
        if not mask.any():
            raise InputError(f"{path}: the organ {name!r} is empty (no voxel)")
        components, count = ndi.label(mask)
        sizes = np.bincount(components.ravel())[1:]
        order = np.argsort(sizes)[::-1]
        keep = [int(k) for k in order if sizes[k] >= max(PIECE_SHARE * sizes[order[0]], MIN_PIECE_VOXELS)]
        keep = keep or [int(order[0])]
        dropped = sizes[[k for k in order if k not in keep]]
        if len(dropped):
            log.warning("%s: organ %s: %d speck%s of %s voxels dropped (under %g %% of its largest piece or "
                        "%d voxels)", path, label, len(dropped), "" if len(dropped) == 1 else "s",
                        ", ".join(str(int(v)) for v in dropped[:10]), 100 * PIECE_SHARE, MIN_PIECE_VOXELS)
        if len(keep) > 1:
            log.info("%s: organ %s has %d pieces (%s voxels): each is walled", path, label, len(keep),
                     ", ".join(str(int(sizes[k])) for k in keep))
        found[str(label)] = {
            (str(label) if i == 0 else f"{label}_{i + 1}"): label_surface(
                (components == k + 1).astype(np.uint8), affine, name=f"{path} ({name}, piece {i + 1})")
            for i, k in enumerate(keep)}
    return found


def _outer_triangles(build) -> TriangleSurface:
    outer = build.fit.stage.outer
    return TriangleSurface(outer.points, outer.triangles())


def _contact_area(side: TriangleSurface, other_find, reach: float) -> float:
    """Area (mm^2) of the triangles of ``side`` whose centroids lie within ``reach`` of the surface
    whose :func:`~thickwall.mesh.geometry.signed_distance_finder` is ``other_find``."""
    centroids = side.points[side.triangles].mean(axis=1)
    close = other_find(centroids)[0] < reach
    return float(triangle_areas(side.points, side.triangles)[close].sum())


def measure_walls(organs: dict, obstacles: dict, contact: float) -> dict:
    """Every pair of walls (and wall and obstacle) within ``contact`` of each other.

    Per pair ``A/B``: ``gap_mm``, the least signed distance of one outer side's nodes to the
    other outer side (negative: they cross); ``nodes_inside``, the nodes of ``A``'s wall (every
    layer) inside ``B``'s outer side and of ``B``'s inside ``A``'s (for an obstacle: ``A``'s nodes
    more than 1 mm inside it); ``contact`` (the gap under ``contact``) and the area of each
    side's outer faces within ``contact`` of the other (mm^2).
    """
    sides = {name: _outer_triangles(build) for name, build in organs.items()}
    nodes = {name: np.asarray(build.mesh.points) for name, build in organs.items()}
    finders = {}

    def finder(name):
        if name not in finders:
            surface = sides.get(name, obstacles.get(name))
            finders[name] = signed_distance_finder(surface.points, surface.triangles)
        return finders[name]

    pairs = {}
    names = list(organs)
    for i, a in enumerate(names):
        for b in [*names[i + 1:], *obstacles]:
            other = sides.get(b, obstacles.get(b))
            if not boxes_near(sides[a].points, other.points, contact):
                continue
            rigid = b in obstacles
            # a's wall nodes, layer by layer from the outer side (its first nodes, one per outer node)
            to_b = finder(b)(nodes[a])[0]
            gap = to_b[:len(sides[a].points)].min()
            inside = int(np.sum(to_b < (-1.0 if rigid else 0.0)))
            entry = {"obstacle": rigid}
            if not rigid:
                to_a = finder(a)(nodes[b])[0]
                gap = min(gap, to_a[:len(other.points)].min())
                inside += int(np.sum(to_a < 0))
            entry.update(gap_mm=float(gap), nodes_inside=inside, contact=bool(gap < contact))
            if entry["contact"]:
                entry["area_mm2"] = {a: _contact_area(sides[a], finder(b), contact)}
                if not rigid:
                    entry["area_mm2"][b] = _contact_area(other, finder(a), contact)
            pairs[f"{a}/{b}"] = entry
    return pairs


def build_scene(source, organs: dict[str, float], obstacles=(), layers=2, gap: float = DEFAULT_GAP,
                contact: float | None = None, progress=None, allow_invalid: bool = False, **options) -> Scene:
    """Wall every organ of one segmentation, apart from each other and from the obstacles.

    Parameters
    ----------
    source : str or Path
        A TotalSegmentator folder, a label volume, a ``.seg.nrrd`` or a DICOM SEG (as
        ``thickwall build`` reads them).
    organs : dict of str to float
        Organ label (name or number) -> its wall thickness (mm).
    obstacles : sequence of str
        Labels of rigid neighbours (bones, muscles) no wall may enter.
    layers : int or LayerSpec
        As :func:`thickwall.build` takes it (every organ the same).
    gap : float
        Distance kept between organs and from obstacles (mm).
    contact : float, optional
        Outer sides closer than this are a contact pair (mm); default ``gap + CONTACT_MARGIN``.
    allow_invalid : bool
        Keep a scene in which some organ's wall has a problem (else InvalidWallError).
    **options
        Further keywords of :func:`thickwall.build` (``spacing``, ``method``, ``layer_fractions``,
        ``order`` ...), for every organ.

    Returns
    -------
    Scene
    """
    from .. import io
    from ..api import build
    t0 = time.perf_counter()
    if isinstance(organs, (list, tuple)):
        organs = parse_organs(organs)
    if not organs:
        raise InputError("give at least one organ and its wall thickness")
    obstacles = list(dict.fromkeys(str(o).strip() for o in obstacles or ()))
    for name in obstacles:
        if not _FILE_NAME.fullmatch(name):
            raise InputError(f"an obstacle's name is its file name: letters, digits, '.', '_' and '-', not starting "
                             f"with '.'; got {name!r}")
    if not (isinstance(gap, (int, float)) and np.isfinite(gap) and gap > 0):
        raise InputError(f"the gap between organs must be a positive length in mm, got {gap!r}")
    contact = gap + CONTACT_MARGIN if contact is None else float(contact)
    if not (np.isfinite(contact) and contact >= gap):
        raise InputError(f"the contact distance must be at least the gap ({gap:g} mm), got {contact!r}")
    path = Path(source)
    scale = options.pop("scale", None)
    pieces = organ_pieces(path, list(organs), scale)
    thickness_of = {piece: organs[organ] for organ, names in pieces.items() for piece in names}
    surfaces = {piece: surface for names in pieces.values() for piece, surface in names.items()}
    rigid = {name: io.read(path, label=name, largest=True, **({"scale": scale} if scale is not None else {}))
             for name in obstacles}
    t1 = time.perf_counter()
    separated, separation = separate_surfaces(surfaces, rigid, gap)
    t2 = time.perf_counter()
    builds = {}
    for k, (name, thickness) in enumerate(thickness_of.items(), start=1):
        log.info("organ %d of %d: %s, wall of %g mm", k, len(thickness_of), name, thickness)
        builds[name] = build(separated[name], thickness, layers, progress=progress, allow_invalid=True, **options)
    t3 = time.perf_counter()
    pairs = measure_walls(builds, rigid, contact)
    problems = {name: b.problems for name, b in builds.items() if b.problems}
    for pair, entry in pairs.items():
        if entry["nodes_inside"]:
            what = "inside the obstacle" if entry["obstacle"] else "inside each other"
            problems.setdefault(pair, []).append(f"{entry['nodes_inside']} wall nodes {what}")
    report = {"gap_mm": float(gap), "contact_mm": float(contact), "pieces": {o: list(p) for o, p in pieces.items()},
              "separation": separation, "pairs": pairs,
              "contact_pairs": [p for p, e in pairs.items() if e["contact"]], "problems": problems,
              "seconds": {"read": t1 - t0, "separate": t2 - t1, "walls": t3 - t2,
                          "measure": time.perf_counter() - t3}}
    if problems and not allow_invalid:
        said = "; ".join(f"{k}: {', '.join(v)}" for k, v in problems.items())
        raise InvalidWallError(f"{said}; no scene written (allow_invalid / --allow-invalid writes it anyway)")
    for pair in report["contact_pairs"]:
        log.info("contact pair %s: gap %.2f mm", pair, pairs[pair]["gap_mm"])
    return Scene(builds, rigid, report)
