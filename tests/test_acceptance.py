"""The rules a built wall is judged by: refused, worth building again (on the remesh path, on finer quads), the better of two."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from thickwall.errors import GeometryError
from thickwall.pipeline import Prepared
from thickwall.pipeline.acceptance import better_wall, rank, refine_reason, retried_wall, wall_problems


def wall_report(inverted=0, overlapping=0, worst=0.4, share=0.97):
    return {"inverted_cells": inverted, "degenerate_cells": 0, "overlapping_cells": overlapping,
            "valid": inverted == overlapping == 0, "scaled_jacobian": {"min": worst},
            "thickness_vs_target": {"share_within_10pct": share}}


def fitted(rms=0.1, p99=0.4):
    return {"data_to_surface_inliers": {"rms": rms, "p99": p99}}


def test_a_good_wall_has_no_problem_and_no_reason_to_refine():
    assert wall_problems(wall_report()) == [] and refine_reason(wall_report(), fitted()) == ""


def test_each_reason_to_refine_is_named():
    assert "4 overlapping cells" in refine_reason(wall_report(overlapping=4), fitted())
    assert "scaled Jacobian of 0.12" in refine_reason(wall_report(worst=0.12), fitted())
    assert "too thin" in refine_reason(wall_report(share=0.8), fitted())
    assert "0.31 mm RMS, 1.72 mm" in refine_reason(wall_report(), fitted(0.31, 1.72))
    assert "1.60 mm at the 99th" in refine_reason(wall_report(), fitted(0.2, 1.6))
    # A fit report without the remesh path's distances (the B-spline path) is no reason.
    assert refine_reason(wall_report(), {}) == ""
    assert refine_reason(wall_report(), {"data_to_surface_inliers": {"rms": 0.32, "max": 3.0}}) == ""


def test_a_lumen_wall_is_refined_for_a_problem_but_not_for_a_low_cell_alone():
    lumen = lambda **kw: {**wall_report(**kw), "lumen": True}
    assert refine_reason(lumen(worst=0.09), fitted()) == ""
    assert "2 inverted" in refine_reason(lumen(inverted=2, worst=-0.1), fitted())
    assert "0.31 mm RMS" in refine_reason(lumen(worst=0.09), fitted(0.31, 1.72))


def test_a_thinned_wall_is_not_made_finer_for_a_low_cell_alone():
    thinned = lambda **kw: {**wall_report(**kw), "offset": {"thinned_nodes": 424}}
    assert refine_reason(thinned(worst=0.07), fitted(), finer=True) == ""
    # still a reason to try the remesh path, and finer quads where it has a problem as well
    assert "scaled Jacobian of 0.07" in refine_reason(thinned(worst=0.07), fitted())
    assert "scaled Jacobian of 0.07" in refine_reason(thinned(worst=0.07, overlapping=3), fitted(), finer=True)
    assert "too thin" in refine_reason(thinned(worst=0.07, share=0.8), fitted(), finer=True)
    # a wall that was not thinned is made finer for it
    assert "scaled Jacobian of 0.07" in refine_reason(wall_report(worst=0.07), fitted(), finer=True)


def test_walls_rank_validity_first_then_the_criteria_then_the_worst_cell():
    def ranked(report, stage=None):
        return rank(SimpleNamespace(report=stage or fitted()), SimpleNamespace(report=report))
    assert ranked(wall_report(worst=0.21)) > ranked(wall_report(overlapping=1, worst=0.5))
    assert ranked(wall_report(worst=0.21, share=0.95)) > ranked(wall_report(worst=0.6, share=0.85))
    assert ranked(wall_report(worst=0.21)) > ranked(wall_report(worst=0.19))
    assert ranked(wall_report(worst=0.25)) > ranked(wall_report(worst=0.4), fitted(0.35, 1.0))
    assert ranked(wall_report(worst=0.3)) > ranked(wall_report(worst=0.25))
    # of two invalid walls, the one with fewer invalid cells, whatever its worst cell
    assert ranked(wall_report(inverted=51, overlapping=110, worst=-0.69)) \
        > ranked(wall_report(inverted=1902, overlapping=4488, worst=-0.68))
    assert ranked(wall_report(inverted=3, worst=-0.2)) > ranked(wall_report(inverted=3, worst=-0.3))
    assert ranked(wall_report(overlapping=10, worst=0.4)) > ranked(wall_report(inverted=2, worst=-0.3))


def test_a_spline_capping_a_cut_is_a_reason_to_remesh_and_ranks_below_an_open_wall():
    """A closed spline over a cloud's cut end (the fit stage's ``unsupported`` record) is a reason
    to build the wall on the remesh path, and an uncapped wall on target outranks it whatever
    their worst cells; of two capped or two uncapped walls the old order holds."""
    capped = {**fitted(), "unsupported": {"regions": 1, "share": 0.046, "radius_mm": 1.9}}
    assert "caps 1 region where no point lies (4.6 % of it" in refine_reason(wall_report(), capped)
    assert refine_reason(wall_report(), {**fitted(), "unsupported": {"regions": 0, "share": 0.0}}) == ""

    def ranked(report, stage_report):
        return rank(SimpleNamespace(report=stage_report), SimpleNamespace(report=report))
    assert ranked(wall_report(worst=0.21), fitted()) > ranked(wall_report(worst=0.5), capped)
    assert ranked(wall_report(worst=0.5), capped) > ranked(wall_report(worst=0.21, share=0.8), fitted())
    assert ranked(wall_report(worst=0.5), capped) > ranked(wall_report(worst=0.3), capped)


def stage(path="bspline", spacing=2.0, surface=True, rms=0.1):
    prepared = Prepared(np.zeros((1, 3)), "sphere", path=path, surface=object() if surface else None)
    return SimpleNamespace(path=path, spacing=spacing, prepared=prepared, report=fitted(rms))


def walls(*outcomes):
    """An ``attempt`` that builds the walls ``outcomes`` in turn (a wall report, or an error to raise),
    and the list of (path, spacing) it was asked for."""
    asked, pending = [], list(outcomes)

    def attempt(prepared, spacing):
        asked.append((prepared.path, spacing))
        outcome = pending.pop(0)
        if isinstance(outcome, Exception):
            raise outcome
        return stage(prepared.path, spacing), SimpleNamespace(report=outcome), "again"
    return attempt, asked


def test_a_good_wall_is_not_built_again():
    attempt, asked = walls()
    first = (stage(), SimpleNamespace(report=wall_report()), "first")
    assert better_wall(first, attempt) == (first, {"path": {"used": "bspline"}, "spacing": {"mm": 2.0}})
    assert asked == []


def test_a_missed_bspline_wall_of_a_surface_is_remeshed_then_refined():
    attempt, asked = walls(wall_report(overlapping=10), wall_report(worst=0.28))
    first = (stage(), SimpleNamespace(report=wall_report(inverted=2, worst=-0.3)), "first")
    chosen, record = better_wall(first, attempt)
    assert asked == [("remesh", 2.0), ("remesh", 1.0)]
    assert chosen[0].path == "remesh" and chosen[0].spacing == 1.0
    assert record["path"]["switched_from"] == "bspline" and "2 inverted" in record["path"]["because"]
    assert record["spacing"]["refined_from_mm"] == 2.0 and "10 overlapping" in record["spacing"]["because"]


def test_retries_the_user_ruled_out_are_not_made():
    bad = SimpleNamespace(report=wall_report(inverted=2, worst=-0.3))
    attempt, asked = walls()
    assert better_wall((stage(), bad, "first"), attempt, switch_path=False)[0][2] == "first"
    assert better_wall((stage("remesh"), bad, "first"), attempt, refine=False)[0][2] == "first"
    assert asked == []


def test_a_retry_that_fails_or_does_worse_keeps_the_first_wall(caplog):
    first = (stage("remesh"), SimpleNamespace(report=wall_report(worst=0.15)), "first")
    attempt, asked = walls(GeometryError("too many samples"))
    with caplog.at_level("WARNING"):
        chosen, record = better_wall(first, attempt)
    assert chosen is first and record["spacing"] == {"mm": 2.0, "refinement_tried_mm": 1.0}
    assert "too many samples" in caplog.text
    attempt, asked = walls(wall_report(overlapping=3))
    chosen, record = better_wall(first, attempt)
    assert chosen is first and asked == [("remesh", 1.0)]
    first = (stage(), SimpleNamespace(report=wall_report(worst=0.15)), "first")
    attempt, asked = walls(wall_report(overlapping=3))
    chosen, record = better_wall(first, attempt)
    assert chosen is first and record["path"] == {"used": "bspline", "tried": ["remesh"]}
    assert asked == [("remesh", 2.0)]      # the kept B-spline wall is not refined


def test_a_missed_cloud_wall_is_remeshed_on_a_reconstructed_surface(monkeypatch, caplog):
    """A point cloud has no triangles: the remesh path gets the surface that on_remesh_path
    reconstructs; a cloud it cannot reconstruct (GeometryError) keeps the first wall."""
    from thickwall.pipeline import acceptance
    reconstructed = []

    def reconstruct(stage):
        if stage.prepared.topology != "sphere":
            raise GeometryError("not a closed organ")
        reconstructed.append(stage)
        return Prepared(stage.prepared.points, "sphere", path="remesh", surface=object())
    monkeypatch.setattr(acceptance, "on_remesh_path", reconstruct)
    first = (stage(surface=False), SimpleNamespace(report=wall_report(inverted=2, worst=-0.3)), "first")
    attempt, asked = walls(wall_report(worst=0.3))
    with caplog.at_level("WARNING"):
        chosen, record = better_wall(first, attempt)
    assert "a surface reconstructed through the points" in caplog.text
    assert reconstructed == [first[0]] and asked == [("remesh", 2.0)]
    assert record["path"]["surface"] == "screened Poisson" and chosen[0].path == "remesh"
    cut = first[0]
    cut.prepared = Prepared(cut.prepared.points, "cylinder")
    attempt, asked = walls()
    assert better_wall(first, attempt)[0] is first and asked == []


def test_the_gap_kept_open_is_tried_at_the_same_spacing_before_finer_quads():
    """retried_wall, a geometric wall's retries cheapest first: where the remeshed wall misses,
    the wall with the gap kept open at the same spacing; it meets, so no finer quads are built."""
    first = (stage("remesh"), SimpleNamespace(report=wall_report(overlapping=6, worst=0.0)), "first")
    attempt, asked = walls()
    opened, asked_open = walls(wall_report(worst=0.3))
    chosen, record = retried_wall(first, attempt, opened)
    assert asked == [] and asked_open == [("remesh", 2.0)]
    assert chosen[0].spacing == 2.0 and record["gap"] == {"because": "6 overlapping cells; a cell with a scaled "
                                                          "Jacobian of 0.00 (under 0.2)", "kept": True}
    assert record["spacing"] == {"mm": 2.0}


def test_finer_quads_for_the_wall_as_asked_first_then_for_the_gap_kept_open_while_it_misses():
    first = (stage("remesh"), SimpleNamespace(report=wall_report(overlapping=6, worst=0.0)), "first")
    # both walls at 2 mm miss; the wall as asked meets at 1 mm: the gap's is not refined
    attempt, asked = walls(wall_report(worst=0.3))
    opened, asked_open = walls(wall_report(overlapping=2, worst=0.05))
    chosen, record = retried_wall(first, attempt, opened)
    assert asked == [("remesh", 1.0)] and asked_open == [("remesh", 2.0)]
    assert chosen[0].spacing == 1.0 and record["gap"]["kept"] is False and record["spacing"]["refined_from_mm"] == 2.0
    # the wall as asked still misses at 1 mm: the gap kept open is refined too, and wins
    attempt, asked = walls(wall_report(overlapping=1, worst=0.02))
    opened, asked_open = walls(wall_report(overlapping=2, worst=0.05), wall_report(worst=0.25))
    chosen, record = retried_wall(first, attempt, opened)
    assert asked == [("remesh", 1.0)] and asked_open == [("remesh", 2.0), ("remesh", 1.0)]
    assert chosen[0].spacing == 1.0 and record["gap"]["kept"] is True
    # a valid wall on target thinned where it folded is not refined for a low cell alone
    thinned = {**wall_report(worst=0.05), "offset": {"thinned_nodes": 300}}
    attempt, asked = walls()
    opened, asked_open = walls(thinned)
    chosen, record = retried_wall(first, attempt, opened)
    assert asked == [] and asked_open == [("remesh", 2.0)] and record["gap"]["kept"] is True


def test_a_gap_retry_that_cannot_be_built_is_dropped(caplog):
    first = (stage("remesh"), SimpleNamespace(report=wall_report(overlapping=6, worst=0.0)), "first")
    attempt, asked = walls(wall_report(worst=0.3))
    opened, asked_open = walls(GeometryError("it would be the same wall"))
    with caplog.at_level("WARNING"):
        chosen, record = retried_wall(first, attempt, opened)
    assert "it would be the same wall" in caplog.text and record["gap"] is None
    assert asked == [("remesh", 1.0)] and chosen[0].spacing == 1.0
    # no gap retry at all (not a geometric wall): better_wall's two steps
    attempt, asked = walls(wall_report(worst=0.3))
    chosen, record = retried_wall(first, attempt)
    assert asked == [("remesh", 1.0)] and record["gap"] is None
