"""When a built wall is the one asked for, and which of two walls is the better.

:func:`wall_problems` is the rule ``thickwall build`` refuses a wall by (exit 3): invalid
cells, or too thin for its own target. :func:`refine_reason` and :func:`rank` are the
rules of its retries (:func:`thickwall.api.build`, by :func:`better_wall`): a wall with a
problem, a cell under :data:`MIN_SCALED_JACOBIAN` or an outer surface farther from the
input than :data:`REMESH_ERROR` is worth building again, and the better wall is kept.

The retries (which :func:`thickwall.api.build` asks for on the geometric and mass-spring
offsets only: the normal and B-spline offsets fold where the organ is sharper than the wall, on
any surface), each at most once and only while the wall still misses:

1. **Another path.** An input that took the B-spline path by itself is built again on the
   remesh path, at the same spacing (:func:`thickwall.pipeline.stages.on_remesh_path`): a
   cut surface capped by ``topology="sphere"`` is remeshed as capped; a closed organ's
   point cloud is first reconstructed into a surface (screened Poisson). A B-spline fitted
   to a collapsed section folds over at its edges; the remeshed surface follows them. A
   closed spline that caps a cloud's cut end (:func:`thickwall.pipeline.stages.spline_cap`)
   is a reason too, whatever its wall: the reconstruction is trimmed open where the points
   stop, and of two walls on target the one that caps no cut ranks first. So
   :func:`thickwall.api.build` walls such a cloud on the remesh path first, and the capped
   spline last, only where no wall of the remesh path is valid and on target (:func:`cap_reason`).
2. **Finer quads.** A remeshed wall, when no spacing was given, is built again on quads half
   as wide (organs with edges far sharper than the quads).

:func:`thickwall.api.build` makes them by :func:`retried_wall`, cheapest first: a geometric
wall that misses is built again at the same spacing with the lumen gap kept open before either
is refined (refining costs four times the cells), and the better of the two decides whether to
refine; the mass-spring wall comes last, with both steps (:func:`better_wall`).

A wall to a segmented lumen (``report["lumen"]``) is not built again for a low cell alone
(only for a problem or an outer surface far from the input): its lowest cells are inner quads
that straddle a crease of the lumen, which finer quads straddle as well. On the four lumen
walls of ``benchmarks/lumen.py`` that were built again for it (the bent tube as surfaces and
as a label volume, the two body-atlas colons) the wall on quads of 1 mm was worse each time
(min scaled Jacobian 0.12 -> -0.19, 0.094 -> 0.005, 0.17 -> 0.052, 0.086 -> 0.079) and took
about twice as long. Nor is a valid geometric wall on target that was thinned where it folded
(``report["offset"]["thinned_nodes"]``) built on finer quads for a low cell alone: its low cells
are where the thinning stopped, and finer quads follow more of the organ's sharp detail. The
shared real rectum (5.5 mm) is such a wall at 2 mm (min scaled Jacobian 0.071); on 1 mm quads
it was worse twice (one inverted cell, then 0.043 after three thinning rounds) and took 15-18
minutes under load against about 2. (No hard shape was refined for a low cell alone: each of
their finer walls came from an invalid one.)
"""

from __future__ import annotations

import logging

from ..errors import FitError, GeometryError
from .stages import on_remesh_path

__all__ = ["MIN_SHARE_ON_TARGET", "MIN_SCALED_JACOBIAN", "REMESH_ERROR", "wall_problems", "refine_reason",
           "cap_reason", "method_reason", "rank", "better_wall", "retried_wall"]

log = logging.getLogger(__name__)

#: A wall with fewer inner nodes than this within 10 % of their target thickness is refused.
MIN_SHARE_ON_TARGET = 0.9
#: A remeshed wall at the default spacing with a cell below this (or a problem, or an outer
#: surface farther from the input than REMESH_ERROR) is built again once on quads half as
#: wide (organs with edges far sharper than the quads).
MIN_SCALED_JACOBIAN = 0.2
#: RMS and 99th percentile (mm) of the input's distance to a remeshed outer surface.
REMESH_ERROR = (0.3, 1.5)


def refine_reason(report: dict, stage_report: dict, finer: bool = False) -> str:
    """Why a wall is worth building again, on the remesh path or (``finer``) on finer quads ("" if it is not)."""
    reasons = wall_problems(report)
    cap = cap_reason(stage_report)
    if cap:
        # A closed spline over a cloud's cut end: the wall under the cap is where the organ is not.
        reasons.append(cap)
    # The remesh path's distances to the input surface; a B-spline fit's residuals hold
    # the cloud's noise, so they are no reason to build again.
    error = stage_report.get("data_to_surface_inliers", {})
    if "p99" in error and (error["rms"] > REMESH_ERROR[0] or error["p99"] > REMESH_ERROR[1]):
        reasons.append(f"an outer surface {error['rms']:.2f} mm RMS, {error['p99']:.2f} mm at the 99th percentile "
                       f"from the input (at most {REMESH_ERROR[0]:g} and {REMESH_ERROR[1]:g})")
    # A valid geometric wall on target that was thinned where it folded is not built on finer
    # quads for a low cell alone: its low cells are where thinning stopped, and finer quads
    # follow more of the organ's sharp detail (module docstring).
    thinned = finer and not reasons and report.get("offset", {}).get("thinned_nodes")
    if report["scaled_jacobian"]["min"] < MIN_SCALED_JACOBIAN and not report.get("lumen") and not thinned:
        reasons.append(f"a cell with a scaled Jacobian of {report['scaled_jacobian']['min']:.2f} "
                       f"(under {MIN_SCALED_JACOBIAN})")
    return "; ".join(reasons)


def cap_reason(stage_report: dict) -> str:
    """What a closed spline fitted to a cloud covers where no point lies (its ``"unsupported"``
    regions, :func:`thickwall.pipeline.stages.spline_cap`), as a reason phrase; "" where it caps none."""
    cap = stage_report.get("unsupported", {})
    if not cap.get("regions"):
        return ""
    return (f"an outer surface that caps {cap['regions']} region{'' if cap['regions'] == 1 else 's'} "
            f"where no point lies ({100 * cap['share']:.1f} % of it: a cut end)")


def rank(stage, wall) -> tuple:
    """Walls by merit: valid; of two invalid walls, fewer inverted or degenerate cells (a solver
    stops at the first), then fewer overlapping ones; on target; an outer surface that caps no
    cut end (``stage.report["unsupported"]``, a closed spline over a cloud's cut,
    :func:`thickwall.pipeline.stages.spline_cap`); worst cell over MIN_SCALED_JACOBIAN, outer
    surface within REMESH_ERROR of the input, then the worst cell's scaled Jacobian. (Without the counts, a wall of 1902 inverted cells outranked one of 51 whose
    worst cell was 0.01 lower: held-out set 5's tapered tube.)"""
    report, error = wall.report, stage.report.get("data_to_surface_inliers", {})
    close = error.get("rms", 0) <= REMESH_ERROR[0] and error.get("p99", 0) <= REMESH_ERROR[1]
    worst = report["scaled_jacobian"]["min"]
    broken = report["inverted_cells"] + report["degenerate_cells"]
    capped = bool(stage.report.get("unsupported", {}).get("regions"))
    return (report["valid"], -broken, -report["overlapping_cells"], not wall_problems(report), not capped,
            worst >= MIN_SCALED_JACOBIAN, close, worst)


def wall_problems(report: dict) -> list[str]:
    """What keeps a wall (its quality ``report``) from being the one asked for: one phrase each.

    Invalid cells (inverted, degenerate, overlapping), and a wall too thin for its own
    target: under :data:`MIN_SHARE_ON_TARGET` of the inner nodes within 10 % of the
    target thickness after capping (``report["thickness_vs_target"]``).
    """
    cells = [f"{report[key]} {name}" for key, name in (("inverted_cells", "inverted"),
                                                       ("degenerate_cells", "degenerate"),
                                                       ("overlapping_cells", "overlapping")) if report[key]]
    problems = [", ".join(cells) + " cells"] if cells else []
    share = report.get("thickness_vs_target", {}).get("share_within_10pct")
    if share is not None and share < MIN_SHARE_ON_TARGET:
        problems.append(f"only {100 * share:.1f} % of the inner nodes within 10 % of their target thickness "
                        f"(at least {100 * MIN_SHARE_ON_TARGET:.0f} % needed): too thin to be the wall asked for")
    return problems


def remesh_source(stage, remeshed) -> str:
    """What the remesh path walled in place of B-spline-path ``stage``: ``"input"`` (the input
    triangles), ``"screened Poisson"`` (a surface reconstructed through a closed organ's points)
    or ``"screened Poisson, trimmed open where the points stop"``; ``remeshed``: its Prepared."""
    if stage.prepared.surface is not None:
        return "input"
    return "screened Poisson" if remeshed.topology == "sphere" else "screened Poisson, trimmed open where the points stop"


def better_wall(first, attempt, switch_path: bool = True, refine: bool = True, remesh=None):
    """The better of a wall and its retries (see the module's docstring), and what was tried.

    Parameters
    ----------
    first : tuple (stage, wall, ...)
        The first wall: its :class:`~thickwall.pipeline.FitStage`, its
        :class:`~thickwall.pipeline.Wall`, then anything the caller keeps with them.
    attempt : callable(prepared, spacing) -> tuple like ``first``
        Builds the wall again from a :class:`~thickwall.pipeline.Prepared` at a spacing (mm);
        may raise GeometryError or FitError (that retry is then dropped, with a warning).
    switch_path : bool
        Whether a wall on the B-spline path may be retried on the remesh path (false where
        the user chose the path).
    refine : bool
        Whether a remeshed wall may be retried on finer quads (false where the user chose
        the spacing).
    remesh : callable(stage) -> Prepared, optional
        The input of a B-spline-path stage made ready for the remesh path (a caller's cache
        of :func:`~thickwall.pipeline.stages.on_remesh_path`, the default).

    Returns
    -------
    chosen : tuple like ``first``
    record : dict
        ``path``: ``{"used", "switched_from", "because", "surface"}`` (``surface``: ``"input"``,
        ``"screened Poisson"`` or, cut open where a cloud stops, ``"screened Poisson, trimmed open
        where the points stop"``) or ``{"used", "tried"}``;
        ``spacing``: ``{"mm", "refined_from_mm", "because"}`` or ``{"mm", "refinement_tried_mm"}``
        (only the keys of what happened).
    """
    best = first
    stage = best[0]
    path = {"used": stage.path}
    spacing = {"mm": stage.spacing}
    if switch_path and stage.path == "bspline":
        why = refine_reason(best[1].report, stage.report)
        if why:
            surface = "input" if stage.prepared.surface is not None else "screened Poisson"
            how = "on the remesh path (" + ("the input triangles remeshed)" if surface == "input" else
                                            "a surface reconstructed through the points, remeshed)")
            best, won = _retry(best, attempt, lambda: (remesh or on_remesh_path)(stage), stage.spacing,
                               f"the B-spline wall has {why}", how)
            path = ({"used": "remesh", "switched_from": "bspline", "because": why,
                     "surface": remesh_source(stage, best[0].prepared)} if won
                    else {"used": "bspline", "tried": ["remesh"]})
    stage = best[0]
    if refine and stage.path == "remesh":
        why = refine_reason(best[1].report, stage.report, finer=True)
        if why:
            finer = stage.spacing / 2
            best, won = _retry(best, attempt, lambda: stage.prepared, finer,
                               f"the wall at {stage.spacing:g} mm spacing has {why}", f"on quads of {finer:g} mm")
            spacing = ({"mm": finer, "refined_from_mm": stage.spacing, "because": why} if won
                       else {"mm": stage.spacing, "refinement_tried_mm": finer})
    return best, {"path": path, "spacing": spacing}


def retried_wall(first, attempt, opened=None, switch_path: bool = True, refine: bool = True, remesh=None):
    """The better of a wall and all its retries at one offset method, cheapest first.

    :func:`better_wall`'s two steps, with a third between them for a geometric wall
    (``opened``): where the better wall of the first step still misses (:func:`method_reason`),
    the wall again with the lumen gap kept open at two voxels of its field's grid, at the
    same spacing and with the same change of path. Only then finer quads, which cost four
    times the cells (for a geometric wall four to eight times the time and memory), and only
    if the better of the two still has a :func:`refine_reason`: the wall as asked first, then
    the one with the gap kept open while the better still misses. Of equals, the wall as
    asked.

    Parameters
    ----------
    first, attempt, switch_path, refine, remesh
        As :func:`better_wall`'s.
    opened : callable(prepared, spacing) -> tuple like ``first``, optional
        Builds the wall with the gap kept open; may raise GeometryError or FitError (where it
        would be the same wall, say), and that retry is then dropped with a warning.

    Returns
    -------
    chosen : tuple like ``first``
    record : dict
        :func:`better_wall`'s record of the chosen wall, and ``gap``: ``None`` where the gap
        kept open was not tried, else ``{"because": why, "kept": bool}``.
    """
    best, record = better_wall(first, attempt, switch_path=switch_path, refine=False, remesh=remesh)
    variants = [[best, attempt, record]]
    why = method_reason(best[1].report) if opened is not None else ""
    gap = None
    if why:
        log.warning("the geometric wall has %s; building it again with the lumen gap kept open at two voxels", why)
        try:
            chosen, other = better_wall(opened(first[0].prepared, first[0].spacing), opened,
                                        switch_path=switch_path, refine=False, remesh=remesh)
            variants.append([chosen, opened, other])
            gap = {"because": why}
        except (GeometryError, FitError) as error:
            log.warning("no geometric wall with the gap kept open (%s)", error)

    def ranked(variant):
        return rank(variant[0][0], variant[0][1])

    leader = max(variants, key=ranked)           # the first of equals: the wall as asked
    if refine and refine_reason(leader[0][1].report, leader[0][0].report, finer=True):
        for k, variant in enumerate(variants):
            if k and not method_reason(max(variants, key=ranked)[0][1].report):
                break                            # the wall as asked, refined, is the one asked for
            chosen, other = better_wall(variant[0], variant[1], switch_path=False, refine=True)
            variant[0], variant[2] = chosen, {**variant[2], "spacing": other["spacing"]}
    leader = max(variants, key=ranked)
    if gap is not None:
        gap["kept"] = leader is variants[1]
    return leader[0], {**leader[2], "gap": gap}


def method_reason(report: dict) -> str:
    """Why a wall is worth building by another offset on the same outer surface ("" if it is not):
    its problems, or a cell under :data:`MIN_SCALED_JACOBIAN`."""
    reasons = wall_problems(report)
    if report["scaled_jacobian"]["min"] < MIN_SCALED_JACOBIAN:
        reasons.append(f"a cell with a scaled Jacobian of {report['scaled_jacobian']['min']:.2f} "
                       f"(under {MIN_SCALED_JACOBIAN})")
    return "; ".join(reasons)


def _retry(best, attempt, prepared, spacing, what, how):
    """``best`` or the wall ``attempt(prepared(), spacing)`` gives, whichever ranks higher; and whether it won."""
    log.warning("%s; building it again %s", what, how)
    try:
        other = attempt(prepared(), spacing)
    except (GeometryError, FitError) as error:       # e.g. too many samples at the finer spacing
        log.warning("no wall %s (%s); the first wall is kept", how, error)
        return best, False
    if rank(other[0], other[1]) > rank(best[0], best[1]):
        return other, True
    log.warning("the wall %s did no better; the first wall is kept", how)
    return best, False
