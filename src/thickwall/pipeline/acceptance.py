"""When a built wall is the one asked for, and which of two walls is the better.

:func:`wall_problems` is the rule ``thickwall build`` refuses a wall by (exit 3): invalid
cells, or too thin for its own target. :func:`refine_reason` and :func:`rank` are the
rules of its one retry on finer quads (:func:`thickwall.api.build`): a remeshed wall with a
problem, a cell under :data:`MIN_SCALED_JACOBIAN` or an outer surface farther from the
input than :data:`REMESH_ERROR` is worth building again, and the better wall is kept.
"""

from __future__ import annotations

__all__ = ["MIN_SHARE_ON_TARGET", "MIN_SCALED_JACOBIAN", "REMESH_ERROR", "wall_problems", "refine_reason", "rank"]

#: A wall with fewer inner nodes than this within 10 % of their target thickness is refused.
MIN_SHARE_ON_TARGET = 0.9
#: A remeshed wall at the default spacing with a cell below this (or a problem, or an outer
#: surface farther from the input than REMESH_ERROR) is built again once on quads half as
#: wide (organs with edges far sharper than the quads).
MIN_SCALED_JACOBIAN = 0.2
#: RMS and 99th percentile (mm) of the input's distance to a remeshed outer surface.
REMESH_ERROR = (0.3, 1.5)


def refine_reason(report: dict, stage_report: dict) -> str:
    """Why a wall is worth building again on finer quads ('' if it is not)."""
    reasons = wall_problems(report)
    error = {"rms": 0.0, "p99": 0.0, **stage_report.get("data_to_surface_inliers", {})}
    if error["rms"] > REMESH_ERROR[0] or error["p99"] > REMESH_ERROR[1]:
        reasons.append(f"an outer surface {error['rms']:.2f} mm RMS, {error['p99']:.2f} mm at the 99th percentile "
                       f"from the input (at most {REMESH_ERROR[0]:g} and {REMESH_ERROR[1]:g})")
    if report["scaled_jacobian"]["min"] < MIN_SCALED_JACOBIAN:
        reasons.append(f"a cell with a scaled Jacobian of {report['scaled_jacobian']['min']:.2f} "
                       f"(under {MIN_SCALED_JACOBIAN})")
    return "; ".join(reasons)


def rank(stage, wall) -> tuple:
    """Walls by merit: valid, on target, worst cell over MIN_SCALED_JACOBIAN, outer surface
    within REMESH_ERROR of the input, then the worst cell's scaled Jacobian."""
    report, error = wall.report, stage.report.get("data_to_surface_inliers", {})
    close = error.get("rms", 0) <= REMESH_ERROR[0] and error.get("p99", 0) <= REMESH_ERROR[1]
    worst = report["scaled_jacobian"]["min"]
    return (report["valid"], not wall_problems(report), worst >= MIN_SCALED_JACOBIAN, close, worst)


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
